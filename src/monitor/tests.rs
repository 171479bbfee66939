use super::*;
use crate::observation::Look;
use caging_runtime::{Pose2, Scenario};

/// The built-in scenario (a triangle, 1 kHz world: truth checked every 10th tick) with
/// `robots` robots.
fn scenario(robots: usize) -> ResolvedScenario {
    let mut s = Scenario::builtin_default();
    s.robots.count = robots;
    s.resolve().expect("the built-in scenario resolves")
}

/// Robots 0..3 facing the triangle's edge midpoints from outside, touching them: caged.
/// Any further robot stands far off.
fn world(resolved: &ResolvedScenario, tick: u64, caged: bool) -> WorldState {
    // An uncaged world: robot 0 steps 1 m back from its edge.
    let backs = [if caged { 0.0 } else { 1.0 }, 0.0, 0.0];
    world_backed_off(resolved, tick, backs)
}

/// As [`world`], robot i of the first three standing `backs[i]` metres back from its edge.
fn world_backed_off(resolved: &ResolvedScenario, tick: u64, backs: [f64; 3]) -> WorldState {
    let v: Vec<DVec2> = resolved
        .object_vertices
        .iter()
        .map(|p| DVec2::new(p[0], p[1]))
        .collect();
    let half_length = resolved
        .robot_footprint_vertices
        .iter()
        .map(|p| p[0])
        .fold(0.0, f64::max);
    let mut w = WorldState::ZERO;
    w.tick = tick;
    w.sim_time_ns = tick * 1_000_000;
    w.robot_count = resolved.robot_count() as u32;
    for (i, r) in w.robots.iter_mut().take(resolved.robot_count()).enumerate() {
        let position = if i < 3 {
            let mid = (v[i] + v[(i + 1) % v.len()]) / 2.0;
            mid + mid.normalize() * (half_length + backs[i])
        } else {
            DVec2::new(5.0 + i as f64, 5.0)
        };
        let facing = (-position).to_angle();
        r.pose = Pose2::new(position.x, position.y, facing);
        r.alive = 1;
        r.present = 1;
    }
    w
}

/// Robot `i`'s status at `stamp_ns`, claiming closure or not; its ring neighbours are
/// i ± 1 among `n`, and it counts every teammate alive.
fn status(i: usize, n: usize, stamp_ns: u64, claims: bool) -> AgentStatus {
    let mut s = AgentStatus::ZERO;
    s.robot_id = i as u32;
    s.stamp_ns = stamp_ns;
    s.mode = Mode::MaintainClosure as u8;
    s.closure_claimed = u8::from(claims);
    s.inputs_valid = 1;
    s.left_neighbour = ((i + n - 1) % n) as i32;
    s.right_neighbour = ((i + 1) % n) as i32;
    s.alive_view[..n].fill(1);
    s
}

/// A monitored tick's look: the world, then the statuses, then the end.
fn look(monitor: &mut Monitor, world: WorldState, statuses: &[AgentStatus], running: &[bool]) {
    let now_ns = world.sim_time_ns;
    monitor.observe(&Observation::Look {
        now_ns,
        look: Look::Begin { now_ns },
    });
    monitor.observe(&Observation::World(Box::new(world)));
    for s in statuses {
        monitor.observe(&Observation::Status(*s));
    }
    monitor.observe(&Observation::Look {
        now_ns,
        look: Look::End {
            running: running.to_vec(),
        },
    });
}

fn end(mode: RunMode) -> RunEnd {
    RunEnd {
        outcome: Outcome::Timeout,
        reason: "time limit reached".to_string(),
        run_id: "test".to_string(),
        mode,
        wall_time_s: 1.0,
        processes: Vec::new(),
        leftover_shm: Vec::new(),
    }
}

fn report(monitor: &Monitor, resolved: &ResolvedScenario) -> Report {
    monitor
        .report(resolved, &end(RunMode::Lockstep), &[], None)
        .expect("report")
}

#[test]
fn robots_on_every_edge_cage_the_object_and_the_verdicts_are_counted() {
    let resolved = scenario(3);
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
    let all = [true; 3];
    look(&mut monitor, world(&resolved, 0, true), &[], &all);
    look(&mut monitor, world(&resolved, 10, false), &[], &all);
    look(&mut monitor, world(&resolved, 20, true), &[], &all);
    // Not a monitored tick: the trace skips it.
    look(&mut monitor, world(&resolved, 25, true), &[], &all);
    let caged: Vec<bool> = monitor.trace().iter().map(|r| r.caged).collect();
    assert_eq!(caged, [true, false, true]);
    let r = report(&monitor, &resolved);
    assert_eq!(r.closure.monitored_ticks, 3);
    assert_eq!(r.closure.true_fraction, 2.0 / 3.0);
    assert_eq!(r.closure.claimed_fraction, 0.0);
    assert_eq!(r.closure.first_established_s, None);
    assert_eq!(r.closure.soundness_violations, 0);
}

#[test]
fn a_team_claiming_closure_while_the_object_is_free_is_a_soundness_violation() {
    let resolved = scenario(3);
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
    let all = [true; 3];
    let claims = |stamp| {
        (0..3)
            .map(|i| status(i, 3, stamp, true))
            .collect::<Vec<_>>()
    };
    look(
        &mut monitor,
        world(&resolved, 100, true),
        &claims(100),
        &all,
    );
    look(
        &mut monitor,
        world(&resolved, 110, false),
        &claims(110),
        &all,
    );
    look(
        &mut monitor,
        world(&resolved, 120, false),
        &claims(120),
        &all,
    );
    let r = report(&monitor, &resolved);
    assert_eq!(r.closure.first_established_s, Some(0.1));
    assert_eq!(r.closure.soundness_violations, 2);
    assert_eq!(r.closure.violation_times_s, [0.11, 0.12]);
    assert_eq!(r.closure.claimed_fraction, 1.0);
    // Uncaged since the first free tick after closure.
    assert_eq!(monitor.uncaged_since_s(), Some(0.11));
    // A robot that does not run does not count in the team's claim.
    let mut later = Monitor::new(&resolved, &[], RunMode::Lockstep);
    look(
        &mut later,
        world(&resolved, 100, false),
        &claims(100),
        &[true, true, false],
    );
    assert_eq!(report(&later, &resolved).closure.soundness_violations, 0);
}

#[test]
fn the_goal_is_reached_at_the_first_monitored_tick_at_the_goal() {
    let resolved = scenario(3);
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
    let all = [true; 3];
    look(&mut monitor, world(&resolved, 40, true), &[], &all);
    assert_eq!(monitor.goal_reached(), None);
    let mut at_goal = world(&resolved, 50, true);
    at_goal.object_at_goal = 1;
    look(&mut monitor, at_goal, &[], &all);
    let mut later = at_goal;
    later.tick = 60;
    later.sim_time_ns = 60_000_000;
    look(&mut monitor, later, &[], &all);
    assert_eq!(monitor.goal_reached(), Some(0.05));
    assert_eq!(report(&monitor, &resolved).time_to_goal_s, Some(0.05));
}

/// Four robots: 0, 1 and 2 cage the object, robot 3 stands off; it is to be killed at
/// 1 s.
fn robot_3_killed_at_1_s() -> (ResolvedScenario, Monitor) {
    let resolved = scenario(4);
    let kill = FaultSpec {
        kind: FaultKind::Kill,
        target: "robot-3".to_string(),
        at_s: 1.0,
        duration_s: None,
    };
    let monitor = Monitor::new(&resolved, &[kill], RunMode::Lockstep);
    (resolved, monitor)
}

#[test]
fn a_killed_agent_is_detected_when_its_neighbours_statuses_drop_it_and_recaged_later() {
    let (resolved, mut monitor) = robot_3_killed_at_1_s();
    let all = [true; 4];
    let before: Vec<AgentStatus> = (0..4).map(|i| status(i, 4, 990_000_000, false)).collect();
    look(&mut monitor, world(&resolved, 990, true), &before, &all);

    let survivors = [true, true, true, false];
    let now_ns = 1_000_000_000;
    monitor.observe(&Observation::Look {
        now_ns,
        look: Look::Begin { now_ns },
    });
    monitor.observe(&Observation::Look {
        now_ns,
        look: Look::FaultInjected {
            fault: 0,
            target: "robot-3".to_string(),
            running: survivors.to_vec(),
        },
    });
    monitor.observe(&Observation::Look {
        now_ns,
        look: Look::End {
            running: survivors.to_vec(),
        },
    });
    assert!(!monitor.all_detected("robot-3"));

    // Robot 0 (robot 3's right neighbour) drops it after 30 ms, robot 2 (its left) after
    // 70 ms; robot 1 is no observer.
    let dropped = |i: usize, stamp_ns: u64| {
        let mut s = status(i, 4, stamp_ns, false);
        s.alive_view[3] = 0;
        s
    };
    look(
        &mut monitor,
        world(&resolved, 1030, true),
        &[dropped(0, 1_030_000_000)],
        &survivors,
    );
    assert!(!monitor.all_detected("robot-3"));
    look(
        &mut monitor,
        world(&resolved, 1070, true),
        &[dropped(2, 1_070_000_000)],
        &survivors,
    );
    assert!(monitor.all_detected("robot-3"));

    // The three survivors claim closure again at 1.5 s.
    let mut claims: Vec<AgentStatus> = (0..3)
        .map(|i| {
            let mut s = dropped(i, 1_500_000_000);
            s.closure_claimed = 1;
            s
        })
        .collect();
    claims[1].alive_view[3] = 0;
    look(
        &mut monitor,
        world(&resolved, 1500, true),
        &claims,
        &survivors,
    );

    let r = report(&monitor, &resolved);
    let f = &r.faults[0];
    assert_eq!(f.detected_after_ms, Some(70.0));
    assert_eq!(f.recaged_after_s, Some(0.5));
    assert!(f.caged_throughout);
    assert_eq!(f.object_moved_before_recaged_m, Some(0.0));
}

#[test]
fn a_fault_never_shown_by_every_observer_has_no_detection_time() {
    let (resolved, mut monitor) = robot_3_killed_at_1_s();
    let before: Vec<AgentStatus> = (0..4).map(|i| status(i, 4, 990_000_000, false)).collect();
    look(
        &mut monitor,
        world(&resolved, 990, true),
        &before,
        &[true; 4],
    );
    let survivors = [true, true, true, false];
    monitor.observe(&Observation::Look {
        now_ns: 1_000_000_000,
        look: Look::FaultInjected {
            fault: 0,
            target: "robot-3".to_string(),
            running: survivors.to_vec(),
        },
    });
    // A status stamped before the injection does not count as showing it.
    let mut early = status(0, 4, 999_000_000, false);
    early.alive_view[3] = 0;
    look(
        &mut monitor,
        world(&resolved, 1000, true),
        &[early],
        &survivors,
    );
    let r = report(&monitor, &resolved);
    assert_eq!(r.faults[0].detected_after_ms, None);
    assert_eq!(r.faults[0].recaged_after_s, None);
}

#[test]
fn control_latency_is_measured_in_realtime_only() {
    let resolved = scenario(3);
    let mut control = Control::ZERO;
    control.truth_stamp_ns = 1_000_000;
    control.mode = Mode::MaintainClosure as u8;
    for (mode, samples) in [(RunMode::Realtime, 1), (RunMode::Lockstep, 0)] {
        let mut monitor = Monitor::new(&resolved, &[], mode);
        monitor.observe(&Observation::Look {
            now_ns: 1_500_000,
            look: Look::Begin { now_ns: 1_500_000 },
        });
        monitor.observe(&Observation::Control(control));
        let r = monitor.report(&resolved, &end(mode), &[], None).unwrap();
        assert_eq!(r.latency.samples, samples, "{mode:?}");
    }
}

/// `robots` robots evenly on a circle about the triangle, each 2 cm beyond the object's
/// circumcircle and facing it: the object could spin in place but not leave. With `gap`, robots
/// 0 and 1 step 1 m back.
fn ring_world(resolved: &ResolvedScenario, tick: u64, gap: bool) -> WorldState {
    let object_radius = resolved.object_polygon().circumradius();
    let half_length = resolved
        .robot_footprint_vertices
        .iter()
        .map(|p| p[0])
        .fold(0.0, f64::max);
    let n = resolved.robot_count();
    let mut w = WorldState::ZERO;
    w.tick = tick;
    w.sim_time_ns = tick * 1_000_000;
    w.robot_count = n as u32;
    for (i, r) in w.robots.iter_mut().take(n).enumerate() {
        let dir = DVec2::from_angle(i as f64 * std::f64::consts::TAU / n as f64);
        let back = if gap && i < 2 { 1.0 } else { 0.0 };
        let position = dir * (object_radius + half_length + 0.02 + back);
        r.pose = Pose2::new(position.x, position.y, (-dir).to_angle());
        r.alive = 1;
        r.present = 1;
    }
    w
}

#[test]
fn a_ring_the_object_can_spin_in_is_caged_in_se2_and_an_open_ring_is_not() {
    let resolved = scenario(8);
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep).with_se2_every(1);
    let all = [true; 8];
    look(&mut monitor, ring_world(&resolved, 0, false), &[], &all);
    look(&mut monitor, ring_world(&resolved, 10, true), &[], &all);
    look(&mut monitor, ring_world(&resolved, 20, false), &[], &all);
    let se2: Vec<Option<bool>> = monitor.trace().iter().map(|r| r.se2_caged).collect();
    assert_eq!(se2, [Some(true), Some(false), Some(true)]);
    let r = report(&monitor, &resolved);
    assert_eq!(r.closure.se2_true_fraction, 2.0 / 3.0);
    assert_eq!(r.closure.se2_resolution.slices, SE2_SLICES);
    assert!(r.closure.se2_resolution.margin_m > 0.0);
    // SE(2)-caged is never claimed where the fixed-orientation check finds no cage.
    assert!(
        monitor
            .trace()
            .iter()
            .all(|row| row.caged || row.se2_caged != Some(true))
    );
}

#[test]
fn se2_fractions_count_from_first_closure() {
    let resolved = scenario(8);
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep).with_se2_every(1);
    let all = [true; 8];
    let claims = |stamp: u64, c: bool| -> Vec<AgentStatus> {
        (0..8).map(|i| status(i, 8, stamp, c)).collect()
    };
    // Before first closure: caged in SE(2), not counted since first.
    look(
        &mut monitor,
        ring_world(&resolved, 0, false),
        &claims(0, false),
        &all,
    );
    look(
        &mut monitor,
        ring_world(&resolved, 10, false),
        &claims(10_000_000, true),
        &all,
    );
    look(
        &mut monitor,
        ring_world(&resolved, 20, true),
        &claims(20_000_000, true),
        &all,
    );
    let r = report(&monitor, &resolved);
    assert_eq!(r.closure.first_established_s, Some(0.01));
    assert_eq!(r.closure.se2_true_fraction, 2.0 / 3.0);
    assert_eq!(r.closure.se2_true_fraction_since_first, 0.5);
}

#[test]
fn a_realtime_monitor_checking_se2_on_its_worker_reports_what_an_inline_one_does() {
    let resolved = scenario(8);
    let all = [true; 8];
    let claims = |stamp: u64, c: bool| -> Vec<AgentStatus> {
        (0..8).map(|i| status(i, 8, stamp, c)).collect()
    };
    // Deep enough that no check is skipped, so the two must agree tick for tick.
    let mut worker = Monitor::new(&resolved, &[], RunMode::Realtime)
        .with_se2_every(1)
        .with_se2_worker_queue(16);
    assert!(worker.se2_worker.is_some());
    let mut inline = Monitor::new(&resolved, &[], RunMode::Lockstep).with_se2_every(1);
    for m in [&mut worker, &mut inline] {
        for (k, open, claim) in [
            (0, false, false),
            (1, true, true),
            (2, false, true),
            (3, true, true),
        ] {
            let tick = 10 * k;
            look(
                m,
                ring_world(&resolved, tick, open),
                &claims(tick * 1_000_000, claim),
                &all,
            );
        }
        m.observe(&Observation::End {
            now_ns: 40_000_000,
            end: end(RunMode::Realtime),
        });
    }
    assert!(worker.se2_worker.is_none(), "the end stops the worker");
    let column = |m: &Monitor| m.trace().iter().map(|r| r.se2_caged).collect::<Vec<_>>();
    assert_eq!(
        column(&worker),
        [Some(true), Some(false), Some(true), Some(false)]
    );
    assert_eq!(column(&worker), column(&inline));
    let (a, b) = (
        report(&worker, &resolved).closure,
        report(&inline, &resolved).closure,
    );
    assert_eq!(a.se2_checked_ticks, 4);
    assert_eq!(a.se2_skipped_ticks, 0);
    assert_eq!(
        (
            a.se2_checked_ticks_since_first,
            a.se2_escapes_while_claimed,
            a.se2_escape_times_s
        ),
        (
            b.se2_checked_ticks_since_first,
            b.se2_escapes_while_claimed,
            b.se2_escape_times_s
        )
    );
    assert_eq!(
        a.se2_true_fraction_since_first,
        b.se2_true_fraction_since_first
    );
    assert_eq!(a.se2_escapes_while_claimed, 2);
}

#[test]
fn a_lockstep_monitor_keeps_its_se2_checks_inline() {
    let resolved = scenario(3);
    let monitor = Monitor::new(&resolved, &[], RunMode::Lockstep).with_se2_worker();
    assert!(monitor.se2_worker.is_none());
}

#[test]
fn the_se2_check_runs_on_every_kth_monitored_tick_and_its_fractions_count_only_those() {
    let resolved = scenario(8);
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep).with_se2_every(2);
    let all = [true; 8];
    // Ticks 0 and 2 are checked (caged, open); tick 1 is not.
    look(&mut monitor, ring_world(&resolved, 0, false), &[], &all);
    look(&mut monitor, ring_world(&resolved, 10, true), &[], &all);
    look(&mut monitor, ring_world(&resolved, 20, true), &[], &all);
    let se2: Vec<Option<bool>> = monitor.trace().iter().map(|r| r.se2_caged).collect();
    assert_eq!(se2, [Some(true), None, Some(false)]);
    let r = report(&monitor, &resolved);
    assert_eq!(r.closure.se2_checked_ticks, 2);
    assert_eq!(r.closure.se2_true_fraction, 0.5);
    assert_eq!(r.closure.se2_resolution.every_monitored_ticks, 2);
}

#[test]
fn every_tick_the_object_turns_faster_than_the_bound_is_an_assumption_breach() {
    let resolved = scenario(3);
    let bound = resolved.scenario.controller.object_omega_max_rps;
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
    let all = [true; 3];
    // Ticks 3 and 7 are not monitored, yet a breach on them counts; tick 7 arrives twice.
    for (tick, omega) in [
        (0, 0.0),
        (3, -2.0 * bound),
        (5, 0.5 * bound),
        (7, 1.5 * bound),
        (7, 1.5 * bound),
        (10, bound),
    ] {
        let mut w = world(&resolved, tick, true);
        w.object_twist.omega = omega;
        look(&mut monitor, w, &[], &all);
    }
    let r = report(&monitor, &resolved);
    let b = &r.assumption_breaches;
    assert_eq!(b.omega_max_rps, bound);
    assert_eq!(b.ticks, 2, "|ω| = bound is no breach; a tick counts once");
    assert_eq!(b.first_times_s, [0.003, 0.007]);
    assert_eq!(b.max_abs_omega_rps, 2.0 * bound);
}

/// Moves robot `i` `by` metres towards the object's reference point (into it, when touching).
fn press_in(w: &mut WorldState, i: usize, by: f64) {
    let p = w.robots[i].pose.position();
    let inward = -p.normalize();
    w.robots[i].pose = Pose2::new(
        p.x + inward.x * by,
        p.y + inward.y * by,
        w.robots[i].pose.theta,
    );
}

/// How far robots push into the object in the tests below (5 mm seen in a campaign trial).
const PRESS_M: f64 = 0.006;

#[test]
fn a_team_pressed_into_its_object_still_cages_it() {
    let resolved = scenario(3);
    let monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
    let mut w = world(&resolved, 0, true);
    // Heavy robots pushing a light object press in a few millimetres.
    press_in(&mut w, 0, PRESS_M);
    let pose = Pose::new(w.object_pose.position(), w.object_pose.theta);
    let bodies = footprints(&w, &monitor.outline);
    assert!(
        !caging_core::truth::object_caged_footprints(&monitor.object, pose, &bodies),
        "without the depth the object lies inside robot 0's C-obstacle and reads uncaged"
    );
    let bodies = in_contact(bodies, &monitor.object, pose);
    assert!(caging_core::truth::object_caged_footprints(
        &monitor.object,
        pose,
        &bodies
    ));
}

#[test]
fn a_pressed_robot_does_not_close_a_gap_elsewhere() {
    let resolved = scenario(3);
    let monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
    // Robot 0 stands 1 m back: the object escapes past it however hard 1 and 2 press.
    let mut w = world(&resolved, 0, false);
    press_in(&mut w, 1, PRESS_M);
    press_in(&mut w, 2, 1.5 * PRESS_M);
    let pose = Pose::new(w.object_pose.position(), w.object_pose.theta);
    let bodies = in_contact(footprints(&w, &monitor.outline), &monitor.object, pose);
    assert!(!caging_core::truth::object_caged_footprints(
        &monitor.object,
        pose,
        &bodies
    ));
}

/// The monitor judges the bodies as they stand, not shrunk: robots 1 mm inside the widest
/// stance that still cages (found on the exact footprints) cage the object, 1 mm outside they
/// do not. A blanket 3 mm erosion read the first as open, counting a held cage as lost.
#[test]
fn a_cage_a_millimetre_from_opening_reads_caged_and_a_millimetre_past_it_open() {
    let resolved = scenario(3);
    let (object, shape) = (resolved.object_polygon(), resolved.robot_shape());
    // Robots 1 and 2 stand 1 mm clear of their edges; robot 0 backs off until the object slips
    // past it.
    let at = |back: f64| world_backed_off(&resolved, 0, [back, 0.001, 0.001]);
    let exact = |w: &WorldState| {
        let pose = Pose::new(w.object_pose.position(), w.object_pose.theta);
        let robots: Vec<_> = w
            .robots()
            .iter()
            .map(|r| (shape.clone(), Pose::new(r.pose.position(), r.pose.theta)))
            .collect();
        caging_core::truth::object_caged(&object, pose, &robots)
    };
    // The verdict a run's monitor traces for one look at that world.
    let monitor_says = |w: WorldState| {
        let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
        look(&mut monitor, w, &[], &[true; 3]);
        monitor.trace().last().expect("a monitored tick").caged
    };
    assert!(exact(&at(0.001)) && !exact(&at(1.0)));
    let (mut caged, mut open) = (0.001, 1.0);
    while open - caged > 1e-5 {
        let mid = 0.5 * (caged + open);
        if exact(&at(mid)) {
            caged = mid
        } else {
            open = mid
        }
    }
    assert!(caged > 0.01, "the stance has room to back off: {caged} m");
    assert!(
        monitor_says(at(caged - 0.001)),
        "1 mm inside the opening at {caged:.4} m"
    );
    assert!(
        !monitor_says(at(open + 0.001)),
        "1 mm past the opening at {open:.4} m"
    );
}

/// The report says when the object first came uncaged after closure and what the agents read
/// then: who had stopped claiming and which pair read widest; a later stretch is the last.
#[test]
fn an_uncaged_stretch_after_closure_is_reported_with_who_stopped_claiming_and_the_widest_pair() {
    let resolved = scenario(3);
    let mut monitor = Monitor::new(&resolved, &[], RunMode::Lockstep);
    let all = [true; 3];
    // Robot `open` reads its right pair at G = -0.001 m and does not claim; the others claim
    // with every pair at G = -0.05 m.
    let statuses = |stamp, open: Option<usize>| {
        (0..3)
            .map(|i| {
                let mut s = status(i, 3, stamp, open != Some(i));
                s.margin_left = 0.05;
                s.margin_right = if open == Some(i) { 0.001 } else { 0.05 };
                s
            })
            .collect::<Vec<_>>()
    };
    // Caged, then open at 0.11-0.12 s with robot 1 not claiming, caged, open at 0.14 s.
    for (tick, caged, open) in [
        (100, true, None),
        (110, false, Some(1)),
        (120, false, Some(1)),
        (130, true, None),
        (140, false, Some(2)),
    ] {
        look(
            &mut monitor,
            world(&resolved, tick, caged),
            &statuses(tick, open),
            &all,
        );
    }
    let r = report(&monitor, &resolved);
    assert_eq!(r.closure.soundness_violations, 0);
    let first = r.closure.first_opening.clone().expect("the first stretch");
    assert_eq!(
        (first.t_s, &first.not_claiming, first.widest_pair.as_deref()),
        (0.11, &vec!["robot-1".to_string()], Some("robot-1/robot-2"))
    );
    assert_eq!(first.widest_g_m, Some(-0.001));
    // At the true poses the gap is robot 0's, a metre back: its pair with a neighbour is open
    // by most of that metre, whatever the agents read.
    let true_pair = first
        .true_widest_pair
        .as_deref()
        .expect("a true widest pair");
    assert!(true_pair.contains("robot-0"), "{true_pair}");
    let true_g = first.true_widest_g_m.expect("its true G");
    assert!(true_g > 0.5, "robot 0 stands 1 m back: G = {true_g}");
    let last = r.closure.last_opening.expect("the second stretch");
    assert_eq!(
        (last.t_s, last.not_claiming),
        (0.14, vec!["robot-2".to_string()])
    );
    assert_eq!(last.widest_pair.as_deref(), Some("robot-2/robot-0"));
    // A run that reaches the goal so names the first opening in its reason.
    let goal = RunEnd {
        outcome: Outcome::GoalReached,
        reason: "object reached the goal at t=0.20s".to_string(),
        ..end(RunMode::Lockstep)
    };
    let r = monitor.report(&resolved, &goal, &[], None).unwrap();
    let delta1 = resolved.controller_config().delta1;
    assert_eq!(
        r.reason,
        format!(
            "object reached the goal at t=0.20s, but closure was not held throughout (3 \
             uncaged ticks, 0 soundness violations); first uncaged {}",
            first.describe(delta1)
        )
    );
    assert!(
        r.reason.contains(
            "at 0.11 s, robot-1 not claiming, the widest pair robot-1/robot-2 reading G = -0.001 m"
        ),
        "{}",
        r.reason
    );
}
