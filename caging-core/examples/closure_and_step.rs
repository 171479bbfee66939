//! caging-core as a library: an object, three robots around it, one object-closure test and
//! one controller step.
//!
//! `cargo run -p caging-core --example closure_and_step`. The test
//! caging-core/tests/example.rs runs the same [`run`] and checks what it prints.

use caging_core::{
    CageGeometry, ClosureInput, ClosureReport, ControlInput, ControlOutput, Controller,
    ControllerConfig, ConvexPolygon, Kinematics, ObjectEstimate, Pose, RobotShape, closure_test,
};
use glam::DVec2;

/// What the example computes.
pub struct Outcome {
    /// Robot 0's closure test against its ring neighbours (robots 2 and 1).
    pub closure: ClosureReport,
    /// Robot 0's first controller step.
    pub step: ControlOutput,
}

/// The paper's experiment in miniature: a triangular box (circumradius 0.3 m) and three
/// rectangular robots (0.2 m × 0.14 m) facing its edges.
pub fn run() -> Result<Outcome, Box<dyn std::error::Error>> {
    let object = ConvexPolygon::regular(3, 0.3)?;
    let robot = RobotShape::Polygon(ConvexPolygon::rectangle(0.2, 0.14)?);
    let estimate = ObjectEstimate {
        position: DVec2::ZERO,
        theta: 0.0,
        // The true orientation lies within ±0.02 rad of the estimate (section 3.3).
        delta: 0.02,
    };
    // Each robot faces the object from just outside one of its edges (edge distance 0.15 m,
    // robot half-length 0.1 m), heading towards the object's centre.
    let poses: Vec<Pose> = [60.0f64, 180.0, 300.0]
        .iter()
        .map(|deg| {
            let a = deg.to_radians();
            Pose::new(DVec2::from_angle(a) * 0.27, a + std::f64::consts::PI)
        })
        .collect();

    let config = ControllerConfig::default();
    let geometry = CageGeometry::new(&object, robot.clone())?;
    // Counter-clockwise about the object, robot 0's left neighbour is robot 2, its right
    // robot 1.
    let closure = closure_test(&ClosureInput {
        geometry: &geometry,
        object: estimate,
        own: poses[0],
        left: poses[2],
        right: poses[1],
        overlap_threshold: config.delta1,
        angle_margin: config.angle_margin,
        contact_tolerance: config.contact_tolerance,
    });

    let mut controller = Controller::new(config, &object, robot, Kinematics::Holonomic)?;
    let mut input = ControlInput {
        own_index: 0,
        own: poses[0],
        object: estimate,
        inputs_valid: true,
        ..ControlInput::default()
    };
    for (k, pose) in poses.iter().enumerate() {
        input.teammates[k] = *pose;
        input.valid[k] = true;
    }
    let step = controller.step(&input);
    Ok(Outcome { closure, step })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Outcome { closure, step } = run()?;
    println!(
        "closure test of robot 0: closed = {}, margins left {:.4} m / right {:.4} m, \
         winding margin {:.3} rad, object clearance {:.4} m",
        closure.closed,
        closure.margin_left,
        closure.margin_right,
        closure.winding_margin,
        closure.object_clearance
    );
    println!(
        "controller step of robot 0: mode {}, neighbours {:?}, G left {:.4} / right {:.4}, \
         band coefficients b = {} / a = {}, command {:?}",
        step.mode,
        step.neighbours,
        step.g_left,
        step.g_right,
        step.coeff_left,
        step.coeff_right,
        step.command
    );
    Ok(())
}
