//! `Controller::step` on any finite input an agent can be handed (validated estimates, any
//! mix of alive, lost and claiming teammates, coincident bodies): it never panics, and its
//! command is finite and within the speed and turn-rate limits. An agent that panics drops out
//! of the cage; a 64-robot run once lost one to a rounding in the re-form target.

use caging_core::*;
use glam::DVec2;
use proptest::prelude::*;

fn shape(kind: u8, size: f64) -> RobotShape {
    match kind {
        0 => RobotShape::Point,
        1 => RobotShape::Disc { radius: size },
        _ => RobotShape::Polygon(ConvexPolygon::rectangle(2.0 * size, size).unwrap()),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn step_never_panics_and_commands_stay_finite_and_within_the_limits(
        sides in 3usize..9,
        object_radius in 0.2f64..2.0,
        kind in 0u8..3,
        robot_size in 0.03f64..0.3,
        differential in any::<bool>(),
        n in 3usize..16,
        me in 0usize..16,
        // Each teammate: position, heading, and what its entry says (bit 0 valid, bit 1 lost,
        // bit 2 claims closure, bit 3 stands where the previous teammate stands).
        mates in prop::collection::vec((-4.0f64..4.0, -4.0f64..4.0, -7.0f64..7.0, 0u8..16), 16),
        object in (-1.0f64..1.0, -1.0f64..1.0, -7.0f64..7.0, 0.0f64..3.2),
        uncertainty in prop::collection::vec(0.0f64..1.0, 16),
        flags in (any::<bool>(), any::<bool>(), any::<bool>()),
    ) {
        let polygon = ConvexPolygon::regular(sides, object_radius).unwrap();
        let kinematics = if differential {
            Kinematics::DifferentialDrive
        } else {
            Kinematics::Holonomic
        };
        let config = ControllerConfig {
            goal: DVec2::new(3.0, 1.0),
            ..Default::default()
        };
        let mut ctl = Controller::new(config, &polygon, shape(kind, robot_size), kinematics)
            .unwrap();
        let me = me % n;
        let mut input = ControlInput {
            own_index: me,
            object: ObjectEstimate {
                position: DVec2::new(object.0, object.1),
                theta: object.2,
                delta: object.3,
            },
            inputs_valid: flags.0,
            team_closed: flags.1,
            object_at_goal: flags.2,
            ..Default::default()
        };
        for (k, &(x, y, theta, bits)) in mates.iter().enumerate().take(n) {
            let position = if bits & 8 != 0 && k > 0 {
                input.teammates[k - 1].position
            } else {
                DVec2::new(x, y)
            };
            input.teammates[k] = Pose::new(position, theta);
            input.valid[k] = bits & 1 != 0;
            input.lost[k] = bits & 2 != 0 && k != me;
            input.claims[k] = bits & 4 != 0;
            input.pose_uncertainty[k] = uncertainty[k];
        }
        input.own = input.teammates[me];
        input.valid[me] = true;
        // Several steps, the robot moving as commanded, so mode changes are exercised too.
        for step in 0..25 {
            let out = ctl.step(&input);
            let (vx, vy, omega) = match out.command {
                Command::Velocity(v) => (v.x, v.y, 0.0),
                Command::Unicycle { v, omega } => (v, 0.0, omega),
            };
            prop_assert!(
                vx.is_finite() && vy.is_finite() && omega.is_finite(),
                "step {step}: {:?}",
                out.command
            );
            let speed = DVec2::new(vx, vy).length();
            prop_assert!(speed <= config.max_speed * (1.0 + 1e-9), "step {step}: speed {speed}");
            prop_assert!(
                omega.abs() <= config.max_turn_rate * (1.0 + 1e-9),
                "step {step}: turn rate {omega}"
            );
            let dt = 0.05;
            match out.command {
                Command::Velocity(v) => input.own.position += v * dt,
                Command::Unicycle { v, omega } => {
                    input.own.position += DVec2::from_angle(input.own.theta) * v * dt;
                    input.own.theta += omega * dt;
                }
            }
            input.teammates[me] = input.own;
        }
    }
}
