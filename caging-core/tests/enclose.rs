//! The controllers of a big team on their own (holonomic, q̇ = u, no bodies): how the team comes
//! to close, from a clustered arrival and around a robot whose closure test fails while its
//! claimed neighbours wait for it.

use caging_core::*;
use glam::DVec2;

const TEAM: usize = 52;
const PERIOD_S: f64 = 0.01;

/// The configuration the launcher derives for `robots` robots of `shape` about `object` with
/// pose errors of `position_std` (the campaign's speeds and gains).
fn team_config(
    object: &ConvexPolygon,
    shape: &RobotShape,
    robots: usize,
    position_std: f64,
    goal: DVec2,
) -> ControllerConfig {
    let mut config = ControllerConfig {
        k1: 0.12,
        k2: 0.15,
        max_speed: 0.4,
        goal,
        ..Default::default()
    };
    let inputs = MarginInputs {
        robots,
        position_std,
        bound_sigma: 3.0,
        pose_age_s: 0.03,
        period_s: PERIOD_S,
        max_speed: config.max_speed,
        k1: config.k1,
    };
    Margins::derive(object, shape, &inputs)
        .unwrap()
        .apply(&mut config);
    config
}

/// A team as campaign seed 2028 trial 17 draws it: 52 rectangular robots about an 11-gon of
/// circumradius 2.31 m, with the margins the launcher derives for its perception settings.
fn big_team() -> (ControllerConfig, ConvexPolygon, RobotShape) {
    let object = ConvexPolygon::regular(11, 2.3121).unwrap();
    let shape = RobotShape::Polygon(ConvexPolygon::rectangle(0.182, 0.129).unwrap());
    let config = team_config(&object, &shape, TEAM, 0.00367, DVec2::new(-1.18, 1.308));
    (config, object, shape)
}

/// Steps every robot's controller once (holonomic, q̇ = u over one period) with exact poses, the
/// object where the estimate says and each teammate's claim as of the previous step (`claims`,
/// updated). `team_closed` is passed to every robot. Returns whether every robot claims now.
fn step_team(
    controllers: &mut [Controller],
    poses: &mut [Pose],
    claims: &mut [bool; MAX_ROBOTS],
    team_closed: bool,
) -> bool {
    let mut input = ControlInput {
        object: ObjectEstimate {
            position: DVec2::ZERO,
            theta: -0.0017,
            delta: 0.05,
        },
        inputs_valid: true,
        team_closed,
        claims: *claims,
        ..Default::default()
    };
    input.teammates[..poses.len()].copy_from_slice(poses);
    input.valid[..poses.len()].fill(true);
    for (k, controller) in controllers.iter_mut().enumerate() {
        input.own_index = k;
        input.own = poses[k];
        let out = controller.step(&input);
        claims[k] = out.mode.claims_closure();
        poses[k].position += out.desired_velocity * PERIOD_S;
    }
    claims[..poses.len()].iter().all(|&c| c)
}

/// Where campaign seed 2028 trial 17 stood when it was stuck (the launcher's trace.csv at
/// 154 s, positions relative to the object, which stood at θ = −0.0017 rad): 51 robots claimed
/// and waited; robot 35, 2.81 m out between robots 34 and 36 at 2.37 and 2.31 m, each only
/// 0.035 rad away from it against a mean spacing of 0.12 rad, had two short, balanced winding
/// steps and could not claim.
const STUCK_TRIAL_17: [[f64; 3]; TEAM] = [
    [2.3807, 0.1539, 2.072],
    [2.8218, 0.3796, -0.519],
    [2.4645, 0.6934, 2.295],
    [2.1463, 1.0325, -2.776],
    [2.3488, 1.5172, 0.315],
    [1.8317, 1.4922, -1.865],
    [1.8914, 1.9732, 0.265],
    [1.4356, 2.1236, 2.957],
    [1.1938, 2.5370, 1.844],
    [0.7563, 2.4455, 3.082],
    [0.7322, 2.9017, 2.018],
    [0.3815, 2.4430, 2.847],
    [0.2115, 2.9864, 1.509],
    [-0.1078, 2.5793, -2.992],
    [-0.3377, 3.1056, 0.932],
    [-0.6249, 2.7304, 0.079],
    [-1.0584, 2.5255, -3.020],
    [-1.4950, 2.3563, -2.889],
    [-1.6220, 1.9094, -2.004],
    [-1.9621, 2.3509, 1.533],
    [-2.2958, 1.9277, 2.677],
    [-2.0212, 1.5593, 0.923],
    [-2.4125, 1.2638, -3.001],
    [-2.8340, 1.0118, -3.079],
    [-2.3714, 0.6295, 2.047],
    [-2.9156, 0.4633, 2.418],
    [-2.4833, 0.2523, 1.640],
    [-3.2839, 0.2288, 2.309],
    [-2.9537, -0.1031, 2.066],
    [-2.7362, -0.5230, 2.485],
    [-2.4806, -0.9185, 2.220],
    [-2.2213, -1.3018, 2.073],
    [-1.9903, -1.6988, -1.159],
    [-1.6841, -2.0741, -1.497],
    [-1.2419, -2.0234, -0.259],
    [-1.3759, -2.4516, -3.003],
    [-1.0606, -2.0486, 2.883],
    [-0.8762, -2.4675, -3.066],
    [-0.5275, -2.8151, -1.436],
    [-0.3193, -2.3855, 3.080],
    [0.0714, -2.6101, -2.157],
    [0.4115, -2.2944, 2.813],
    [0.7008, -2.6516, -2.201],
    [0.9701, -2.2604, -2.863],
    [1.3147, -1.9405, 1.883],
    [1.8064, -2.0393, 2.438],
    [1.7696, -1.5472, 2.062],
    [2.2528, -1.5418, -0.087],
    [2.2483, -1.1040, 1.344],
    [2.3518, -0.6452, 1.039],
    [2.3716, -0.1679, 1.343],
    [2.8474, -0.1564, 0.855],
];

/// From trial 17's stuck poses the team must close within a minute of simulated time (the
/// object held still: no transport before the team closes). Before, nothing moved: spreading
/// evens robot 35's two balanced steps to nothing, eq. 3 is zero in the band, and its
/// neighbours, claimed, waited for it.
#[test]
fn a_team_stuck_around_a_robot_squeezed_out_of_the_ring_closes() {
    let (config, object, shape) = big_team();
    let mut controllers: Vec<Controller> = (0..TEAM)
        .map(|_| Controller::new(config, &object, shape.clone(), Kinematics::Holonomic).unwrap())
        .collect();
    let slot = controllers[0].slot_radius(TEAM);
    let stuck: Vec<Pose> = STUCK_TRIAL_17
        .iter()
        .map(|&[x, y, theta]| Pose::new(DVec2::new(x, y), theta))
        .collect();
    // Each robot starts at its slot (on the slot ring at its own bearing), where Approach hands
    // over and the ring claims, then stands where the trial left it.
    let mut poses: Vec<Pose> = stuck
        .iter()
        .map(|p| Pose::new(p.position.normalize() * slot, p.theta))
        .collect();
    let mut claims = [false; MAX_ROBOTS];
    step_team(&mut controllers, &mut poses, &mut claims, false);
    step_team(&mut controllers, &mut poses, &mut claims, false);
    poses.copy_from_slice(&stuck);
    let mut closed = step_team(&mut controllers, &mut poses, &mut claims, false);
    let waiting: Vec<usize> = (0..TEAM).filter(|&k| !claims[k]).collect();
    // The trial's agents saw noisy poses; from exact ones a few more robots wait as well.
    assert!(
        waiting.contains(&35) && waiting.len() <= 4,
        "robot 35 waits, nearly every other robot claims: {waiting:?}"
    );
    let mut seconds = PERIOD_S;
    while !closed && seconds < 60.0 {
        closed = step_team(&mut controllers, &mut poses, &mut claims, false);
        seconds += PERIOD_S;
    }
    let p = poses[35].position;
    assert!(
        closed,
        "the team did not close in 60 s: robot 35 stands {:.3} m out (ring {slot:.3} m)",
        p.length()
    );
    println!("closed after {seconds:.2} s");
}

/// Campaign seed 2028 trial 15: 41 robots of 0.22 × 0.15 m start on an arc of 82° 10 m from an
/// 11-gon of circumradius 3.04 m. When the team first closes, ring neighbours must stand further
/// apart than two bounding radii (bodies clear of each other). Before, each robot's slot was the
/// angular midpoint of its neighbours, which leaves the middle of a cluster where it is: the arc
/// came in along its own bearings, 0.036 rad apart (0.12 m at the 3.3 m slot ring), where in the
/// trial the bodies jammed and pushed each other out of the ring, stuck; here, without bodies,
/// the team did not close in 300 s.
#[test]
fn a_team_arriving_clustered_spreads_around_the_object_before_it_closes() {
    const ROBOTS: usize = 41;
    let object = ConvexPolygon::regular(11, 3.0399).unwrap();
    let shape = RobotShape::Polygon(ConvexPolygon::rectangle(0.218, 0.146).unwrap());
    let config = team_config(&object, &shape, ROBOTS, 0.00796, DVec2::new(1.132, 0.858));
    let mut controllers: Vec<Controller> = (0..ROBOTS)
        .map(|_| Controller::new(config, &object, shape.clone(), Kinematics::Holonomic).unwrap())
        .collect();
    let (from, to) = (94.3f64.to_radians(), 176.1f64.to_radians());
    let mut poses: Vec<Pose> = (0..ROBOTS)
        .map(|k| {
            let bearing = from + (to - from) * k as f64 / (ROBOTS - 1) as f64;
            Pose::new(DVec2::from_angle(bearing) * 10.148, 0.0)
        })
        .collect();
    let mut claims = [false; MAX_ROBOTS];
    let mut seconds = 0.0;
    let mut closed = false;
    while !closed && seconds < 300.0 {
        closed = step_team(&mut controllers, &mut poses, &mut claims, false);
        seconds += PERIOD_S;
    }
    assert!(closed, "the team did not close in 300 s");
    let mut by_bearing = poses.clone();
    by_bearing.sort_by(|a, b| a.position.to_angle().total_cmp(&b.position.to_angle()));
    let closest = (0..ROBOTS)
        .map(|k| (by_bearing[k].position - by_bearing[(k + 1) % ROBOTS].position).length())
        .fold(f64::INFINITY, f64::min);
    let bodies = 2.0 * controllers[0].geometry().robot_bounding_radius();
    assert!(
        closest > bodies,
        "closed after {seconds:.2} s with ring neighbours {closest:.3} m apart, bodies {bodies:.3} m"
    );
    println!("closed after {seconds:.2} s, ring neighbours at least {closest:.3} m apart");
}
