//! The agent's task driven one cycle at a time on a mock clock (see `common`): heartbeats,
//! stale and rejected estimates, the safe-stop overrun policy, stalls, and lost teammates.

mod common;

use caging_runtime::OverrunAction;
use common::*;

#[test]
fn a_silent_teammate_leaves_the_ring_after_the_heartbeat_bound_and_not_before() {
    let resolved = shipped("pentagon-5");
    let heartbeat_ns = (resolved.scenario.agents.heartbeat_stale_ms * 1e6) as u64;
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(10);
    assert_eq!(rig.out.status.alive_view[2], 1);

    let last = rig.status_of(2).stamp_ns;
    rig.talking[2] = false;
    loop {
        let out = rig.cycle();
        let silent_for = rig.now_ns - last;
        if silent_for <= heartbeat_ns {
            assert_eq!(
                out.status.alive_view[2], 1,
                "dropped early, {silent_for} ns silent"
            );
        } else {
            assert_eq!(out.status.alive_view[2], 0, "kept, {silent_for} ns silent");
            // The first cycle past the bound, not a later one.
            assert!(silent_for <= heartbeat_ns + rig.period_ns);
            break;
        }
    }
    // The others stay.
    assert_eq!(rig.out.status.alive_view[1], 1);
    assert_eq!(rig.out.status.alive_view[3], 1);
}

#[test]
fn a_stale_estimate_stops_the_robot_and_a_fresh_one_resumes() {
    let resolved = shipped("pentagon-5");
    let stale_ns = (resolved.scenario.agents.estimate_stale_ms * 1e6) as u64;
    let mut rig = Rig::new(&resolved, 1.0);
    let out = rig.run(5);
    assert!(!is_safe_stop(&out), "fresh inputs act: {:?}", out.mode);

    rig.estimate_age_ns = stale_ns;
    assert!(
        !is_safe_stop(&rig.cycle()),
        "exactly at the bound is still fresh"
    );
    rig.estimate_age_ns = stale_ns + 1;
    for _ in 0..3 {
        assert!(is_safe_stop(&rig.cycle()));
    }
    rig.estimate_age_ns = 10 * MS;
    let out = rig.cycle();
    assert!(!is_safe_stop(&out), "fresh again: {:?}", out.mode);
    assert_eq!(out.status.inputs_valid, 1);
}

#[test]
fn the_safe_stop_overrun_policy_holds_two_cycles_then_resumes() {
    let resolved = shipped("pentagon-5");
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(5);
    assert!(is_safe_stop(
        &rig.cycle_with(overrun(OverrunAction::SafeStop))
    ));
    assert!(is_safe_stop(&rig.cycle()), "held a second cycle");
    assert!(!is_safe_stop(&rig.cycle()), "then resumes");

    // A warning changes nothing.
    assert!(!is_safe_stop(&rig.cycle_with(overrun(OverrunAction::Warn))));
}

#[test]
fn a_stall_beyond_the_heartbeat_bound_is_noticed_and_costs_one_safe_cycle() {
    let resolved = shipped("pentagon-5");
    let heartbeat_ns = (resolved.scenario.agents.heartbeat_stale_ms * 1e6) as u64;
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(5);
    assert!(!is_safe_stop(
        &rig.cycle_with(|cx| cx.wake_late_ns = heartbeat_ns)
    ));
    assert_eq!(
        rig.agent.gaps_noticed(),
        0,
        "a wake-up at the bound is no stall"
    );

    let out = rig.cycle_with(|cx| cx.wake_late_ns = heartbeat_ns + 1);
    assert!(is_safe_stop(&out));
    assert_eq!(rig.agent.gaps_noticed(), 1);
    assert!(!is_safe_stop(&rig.cycle()), "one safe cycle only");
    assert_eq!(rig.agent.gaps_noticed(), 1);
}

#[test]
fn a_rejected_estimate_stops_the_robot_for_that_cycle() {
    let resolved = shipped("pentagon-5");
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(5);
    rig.now_ns += rig.period_ns;
    rig.take_in();
    rig.input.rejected_estimate = true;
    let cx = caging_runtime::CycleContext::simulated(rig.now_ns);
    caging_runtime::Task::process(&mut rig.agent, &cx, &rig.input, &mut rig.out);
    assert!(is_safe_stop(&rig.out));
    assert!(!is_safe_stop(&rig.cycle()), "the next cycle acts again");
}

#[test]
fn a_dead_teammate_keeps_its_body_in_the_cage_until_the_timeout() {
    let resolved = shipped("pentagon-5");
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(10);
    assert!(!rig.agent.holds_lost_body(3));

    // Teammate 3's node died: it is out of the ring, its body held.
    rig.talking[3] = false;
    let out = rig.cycle_with(|cx| cx.lost_mask = 1 << 3);
    let lost_at = rig.now_ns;
    assert_eq!(out.status.alive_view[3], 0);
    assert!(rig.agent.holds_lost_body(3));
    assert!(!out.mode.claims_closure(), "this ring never closes");

    // The ring never re-closes here, so the body is released at the timeout, not before.
    let timeout_ns = robot_agent::LOST_TIMEOUT_NS;
    while rig.now_ns + rig.period_ns - lost_at <= timeout_ns {
        rig.cycle();
        assert!(
            rig.agent.holds_lost_body(3),
            "released early at {} ns",
            rig.now_ns - lost_at
        );
    }
    rig.cycle();
    assert!(!rig.agent.holds_lost_body(3), "held past the timeout");
    assert_eq!(rig.out.status.alive_view[3], 0, "a dead node stays dead");
}

#[test]
fn a_teammate_back_alive_is_a_member_again() {
    let resolved = shipped("pentagon-5");
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(10);
    rig.talking[1] = false;
    rig.run(20); // 100 ms: past the 50 ms heartbeat bound
    assert_eq!(rig.out.status.alive_view[1], 0);
    assert!(rig.agent.holds_lost_body(1));

    rig.talking[1] = true;
    let out = rig.cycle();
    assert_eq!(out.status.alive_view[1], 1);
    assert!(
        !rig.agent.holds_lost_body(1),
        "a member again, not a lost body"
    );
}

#[test]
fn a_lost_body_is_released_once_the_living_robots_have_re_closed_for_the_hold_time() {
    let resolved = shipped("pentagon-5");
    let mut rig = Rig::new(&resolved, 0.44);
    rig.claiming = vec![true; rig.robots];
    // Closed: in MaintainClosure, or in GoToGoal once every teammate claims too (this tight
    // ring is packed below δ2, which no longer holds a closed robot in eq. 4).
    while !rig.cycle().mode.claims_closure() {
        assert!(rig.now_ns < 10_000 * MS, "the tight ring never closed");
    }
    rig.run(10);
    assert!(rig.out.mode.claims_closure());

    rig.talking[3] = false;
    rig.cycle_with(|cx| cx.lost_mask = 1 << 3);
    let lost_at = rig.now_ns;
    assert!(rig.agent.holds_lost_body(3));
    // Closure claims older than the loss say nothing: held for the minimum hold...
    while rig.now_ns + rig.period_ns - lost_at <= robot_agent::LOST_MIN_HOLD_NS {
        let out = rig.cycle();
        assert!(
            rig.agent.holds_lost_body(3),
            "released early at {} ns",
            rig.now_ns - lost_at
        );
        assert!(
            out.mode.claims_closure(),
            "the cage holds with the lost body in it"
        );
    }
    // ...then released on the first cycle the living team is closed.
    rig.cycle();
    assert!(!rig.agent.holds_lost_body(3), "held past the re-closure");
    assert_eq!(rig.out.status.alive_view[3], 0);
}

#[test]
fn an_object_dropout_keeps_the_last_sighting_with_a_growing_interval_until_the_pose_bound() {
    let resolved = shipped("pentagon-5");
    let s = &resolved.scenario;
    let bound_ns = (s.agents.heartbeat_stale_ms.max(s.agents.estimate_stale_ms) * 1e6) as u64;
    let omega = s.controller.object_omega_max_rps;
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(20);
    let seen = rig.agent.last_input().object;
    let last_sighting_ns = rig.now_ns;

    rig.object_seen = false;
    let mut before = seen.delta;
    loop {
        let out = rig.cycle();
        let unseen_ns = rig.now_ns - last_sighting_ns;
        if unseen_ns > bound_ns {
            assert!(is_safe_stop(&out), "acted on a sighting {unseen_ns} ns old");
            break;
        }
        assert!(
            !is_safe_stop(&out),
            "stopped after {unseen_ns} ns without the object"
        );
        let held = rig.agent.last_input().object;
        assert_eq!(held.position, seen.position);
        // The same sightings, a period older: wider by ω·T (the average may pick fewer).
        let grown = held.delta - before;
        assert!(
            grown > 0.0 && grown <= omega * rig.period_ns as f64 / 1e9 + 1e-12,
            "Δ grew by {grown}"
        );
        before = held.delta;
    }
    rig.object_seen = true;
    assert!(!is_safe_stop(&rig.cycle()), "a new sighting resumes");
}

#[test]
fn the_interval_holds_the_sightings_bound_plus_the_turn_since_their_truth() {
    let resolved = shipped("pentagon-5");
    let omega = resolved.scenario.controller.object_omega_max_rps;
    let mut rig = Rig::new(&resolved, 1.0);
    rig.run(1);
    let one = rig.agent.last_input().object;
    // One sighting of bound 0.01 rad, 10 ms old, held for one period.
    let horizon_s = (rig.estimate_age_ns + rig.period_ns) as f64 / 1e9;
    assert!(
        (one.delta - (0.01 + omega * horizon_s)).abs() < 1e-12,
        "{one:?}"
    );
    rig.run(40);
    let many = rig.agent.last_input().object;
    assert!(many.delta <= one.delta, "{} > {}", many.delta, one.delta);
    assert!((many.theta - rig.object.theta).abs() < 1e-12);
}

#[test]
fn an_object_seen_turning_at_nine_tenths_of_the_assumed_bound_widens_the_interval() {
    let resolved = shipped("pentagon-5");
    let assumed = resolved.scenario.controller.object_omega_max_rps;
    let mut still = Rig::new(&resolved, 1.0);
    let mut turning = Rig::new(&resolved, 1.0);
    for _ in 0..64 {
        still.cycle();
        turning.object.theta += 0.9 * assumed * turning.period_ns as f64 / 1e9;
        turning.cycle();
    }
    assert_eq!(still.agent.object_omega_bound(), assumed);
    // Twice what the sightings surely show: 0.9 less three standard errors (~0.04 rad/s).
    let widened = turning.agent.object_omega_bound();
    assert!(
        widened > 1.6 * assumed && widened <= 1.8 * assumed,
        "{widened}"
    );
    let (d_still, d_turning) = (
        still.agent.last_input().object.delta,
        turning.agent.last_input().object.delta,
    );
    assert!(d_turning > 1.3 * d_still, "{d_turning} vs {d_still}");
}
