//! The estimator against truth: exactness without noise, latency, noise and dropout
//! statistics, triangulation, the orientation bound, corruption, presence and liveness.

mod common;

use caging_runtime::scenario::PerceptionMode;
use caging_runtime::{Estimate, Limits, MAX_ROBOTS, Validate};
use common::*;
use vision_stub::{CorruptionWindow, Estimator, apply_corruption};

fn outputs() -> Vec<Estimate> {
    vec![Estimate::ZERO; MAX_ROBOTS]
}

#[test]
fn noise_free_estimates_equal_truth_and_latency_is_exact() {
    // (camera rate, latency): integer and non-integer frame ratios, with and without latency.
    for mode in [PerceptionMode::Bearings, PerceptionMode::Pose] {
        for (rate_hz, latency_ms) in [(100.0, 10.0), (30.0, 37.0), (1000.0, 0.0)] {
            let n = 5;
            let mut s = noise_free(n, mode);
            s.perception.rate_hz = rate_hz;
            s.perception.latency_ms = latency_ms;
            let r = resolve(&s);
            let latency = r.latency_ticks;
            assert_eq!(latency, latency_ms as u64);
            let mut est = Estimator::new(&r);
            let mut out = outputs();
            let mut frames = 0u64;
            for t in 0..2000 {
                est.push_truth(&truth_at(t, n));
                let Some(info) = est.poll_frame(&mut out) else {
                    continue;
                };
                // Published at the tick it is due, from the truth exactly `latency` before.
                assert_eq!(info.due_tick, t, "{mode:?} {rate_hz}");
                assert!(t as f64 >= info.frame as f64 * 1000.0 / rate_hz - 1e-9);
                assert!(t == 0 || ((t - 1) as f64) < info.frame as f64 * 1000.0 / rate_hz);
                assert!(info.exact);
                assert_eq!(info.truth_tick, t - latency);
                let w = truth_at(t - latency, n);
                for (i, e) in out[..n].iter().enumerate() {
                    assert_eq!(e.truth_tick, t - latency);
                    assert_eq!(e.truth_stamp_ns, w.truth_stamp_ns);
                    assert_eq!(e.sequence, frames);
                    assert_eq!((e.robot_id, e.robot_count), (i as u32, n as u32));
                    assert_eq!(e.own_valid, 1);
                    assert_eq!(e.own_pose, w.robots[i].pose);
                    for j in 0..n {
                        assert_eq!(e.teammate_valid[j], 1);
                        assert_eq!(e.teammates[j], w.robots[j].pose);
                    }
                    assert_eq!(e.object_valid, 1);
                    let o = w.object_pose;
                    match mode {
                        PerceptionMode::Pose => assert_eq!(e.object_pose, o),
                        PerceptionMode::Bearings => {
                            assert!((e.object_pose.x - o.x).abs() < 1e-9, "{e:?}");
                            assert!((e.object_pose.y - o.y).abs() < 1e-9, "{e:?}");
                            assert!(angle_diff(e.object_pose.theta, o.theta).abs() < 1e-9);
                        }
                    }
                    assert!(e.object_theta_bound < 1e-5);
                    assert_eq!(e.validate(&Limits::for_robots(n as u32)), Ok(()));
                }
                frames += 1;
            }
            // Every due frame with enough history was produced, none skipped.
            let expected = (0..)
                .map(|k| est.due_tick(k))
                .take_while(|d| *d < 2000)
                .filter(|d| *d >= latency)
                .count() as u64;
            assert_eq!(frames, expected, "{mode:?} {rate_hz}");
            assert_eq!(est.stats().frames_skipped, 0);
        }
    }
}

#[test]
fn a_late_cycle_skips_to_the_newest_due_frame_and_still_uses_exact_truth() {
    let n = 3;
    let r = resolve(&noise_free(n, PerceptionMode::Pose));
    let mut est = Estimator::new(&r);
    let mut out = outputs();
    for t in 0..=50 {
        est.push_truth(&truth_at(t, n));
        est.poll_frame(&mut out);
    }
    // The loop stalls for 35 ticks, then drains them all at once.
    for t in 51..=85 {
        est.push_truth(&truth_at(t, n));
    }
    let info = est.poll_frame(&mut out).unwrap();
    assert_eq!((info.due_tick, info.truth_tick, info.exact), (80, 70, true));
    assert_eq!(est.stats().frames_skipped, 2);
    assert_eq!(out[0].own_pose, truth_at(70, n).robots[0].pose);
    // A tick that never arrived: the newest one before it, flagged.
    for t in (86..=99).chain(101..=110) {
        est.push_truth(&truth_at(t, n));
        est.poll_frame(&mut out);
    }
    est.push_truth(&truth_at(101, n)); // restart detection must not trigger on a duplicate
    assert_eq!(
        est.stats().frames_inexact,
        1,
        "frame at 110 wanted tick 100"
    );
}

#[test]
fn pose_mode_noise_and_dropout_match_the_configuration() {
    let n = 4;
    let mut s = Scenario::builtin_default();
    s.robots.count = n;
    s.seed = 20_240_601;
    s.perception.mode = PerceptionMode::Pose;
    s.perception.position_std_m = 0.01;
    s.perception.orientation_std_rad = 0.02;
    s.perception.dropout_probability = 0.2;
    let r = resolve(&s);
    let mut est = Estimator::new(&r);
    let mut out = outputs();
    let frames = 20_000;
    let (mut own_x, mut own_th) = (Moments::new(), Moments::new());
    let (mut obj_y, mut obj_th) = (Moments::new(), Moments::new());
    let mut mate_x = Moments::new();
    let (mut mate_seen, mut mate_total, mut obj_seen) = (0u64, 0u64, 0u64);
    let mut bound_ok = true;
    for k in 0..frames {
        let w = truth_at(k, n);
        est.estimate_frame(&w, &mut out);
        for (i, e) in out[..n].iter().enumerate() {
            assert_eq!(e.own_valid, 1);
            own_x.add(e.own_pose.x - w.robots[i].pose.x);
            own_th.add(e.own_pose.theta - w.robots[i].pose.theta);
            if e.object_valid == 1 {
                obj_seen += 1;
                obj_y.add(e.object_pose.y - w.object_pose.y);
                obj_th.add(e.object_pose.theta - w.object_pose.theta);
                bound_ok &= (e.object_theta_bound - 3.0 * 0.02).abs() < 1e-15;
            }
            for j in (0..n).filter(|j| *j != i) {
                mate_total += 1;
                if e.teammate_valid[j] == 1 {
                    mate_seen += 1;
                    mate_x.add(e.teammates[j].x - w.robots[j].pose.x);
                }
            }
        }
    }
    let samples = (frames * n as u64) as f64;
    let mate_drop = 1.0 - mate_seen as f64 / mate_total as f64;
    let obj_drop = 1.0 - obj_seen as f64 / samples;
    eprintln!(
        "pose mode, {frames} frames x {n} robots: own x std {:.5} (0.01), own θ std {:.5} (0.02), \
         object y std {:.5} (0.01), object θ std {:.5} (0.02), teammate x std {:.5} (0.01); \
         dropout teammates {:.4}, object {:.4} (0.2)",
        own_x.std(),
        own_th.std(),
        obj_y.std(),
        obj_th.std(),
        mate_x.std(),
        mate_drop,
        obj_drop
    );
    // Relative standard error of a sample std over ≥ 64k samples is < 0.3%: 3% is > 10σ.
    for (got, want) in [
        (own_x.std(), 0.01),
        (own_th.std(), 0.02),
        (obj_y.std(), 0.01),
        (obj_th.std(), 0.02),
        (mate_x.std(), 0.01),
    ] {
        assert!((got / want - 1.0).abs() < 0.03, "std {got} vs {want}");
    }
    for mean in [own_x.mean(), obj_th.mean(), mate_x.mean()] {
        assert!(mean.abs() < 5e-4, "biased: {mean}");
    }
    // Binomial standard error: sqrt(0.2·0.8/N) ≈ 0.0014 (objects), 0.0008 (teammates); 4σ.
    assert!((mate_drop - 0.2).abs() < 4.0 * (0.16 / mate_total as f64).sqrt());
    assert!((obj_drop - 0.2).abs() < 4.0 * (0.16 / samples).sqrt());
    assert!(bound_ok, "pose-mode bound is bound_sigma · orientation_std");
}

#[test]
fn the_same_seed_gives_the_same_estimates_and_another_seed_does_not() {
    let n = 4;
    let mut s = Scenario::builtin_default();
    s.robots.count = n;
    s.perception.dropout_probability = 0.1;
    let run = |seed: u64| {
        let mut s = s.clone();
        s.seed = seed;
        let mut est = Estimator::new(&resolve(&s));
        let mut out = outputs();
        let mut all = Vec::new();
        for k in 0..200 {
            est.estimate_frame(&truth_at(k * 10, n), &mut out);
            all.extend_from_slice(&out[..n]);
        }
        all
    };
    let a = run(7);
    assert_eq!(a, run(7));
    assert_ne!(a, run(8));
}

/// RMS position error, orientation-bound coverage (within Δ and within Δ/3) and mean bound of
/// the bearings estimate over `frames` frames with `n` robots on a 1 m ring.
fn bearings_statistics(n: usize, frames: u64, seed: u64) -> (f64, f64, f64, f64, u64) {
    let mut s = Scenario::builtin_default();
    s.robots.count = n;
    s.seed = seed;
    s.perception.mode = PerceptionMode::Bearings;
    s.perception.bearing_std_rad = 0.002;
    s.perception.position_std_m = 0.003;
    s.perception.bound_sigma = 3.0;
    let r = resolve(&s);
    let mut est = Estimator::new(&r);
    let mut out = outputs();
    let mut pos = Moments::new();
    let mut bound = Moments::new();
    let (mut within, mut within_sigma, mut valid) = (0u64, 0u64, 0u64);
    for k in 0..frames {
        let w = truth_at(k * 10, n);
        est.estimate_frame(&w, &mut out);
        let e = &out[0];
        if e.object_valid == 0 {
            continue;
        }
        valid += 1;
        // Every robot gets the team's estimate.
        assert!(out[1..n].iter().all(|o| o.object_pose == e.object_pose));
        let o = w.object_pose;
        pos.add((e.object_pose.x - o.x).hypot(e.object_pose.y - o.y));
        let err = angle_diff(e.object_pose.theta, o.theta).abs();
        within += u64::from(err <= e.object_theta_bound);
        within_sigma += u64::from(err <= e.object_theta_bound / 3.0);
        bound.add(e.object_theta_bound);
    }
    let v = valid as f64;
    (
        pos.rms(),
        within as f64 / v,
        within_sigma as f64 / v,
        bound.mean(),
        frames - valid,
    )
}

#[test]
fn triangulation_improves_with_more_robots_and_the_bound_is_honest() {
    let frames = 20_000;
    let (rms3, cover3, sigma3, bound3, invalid3) = bearings_statistics(3, frames, 11);
    let (rms8, cover8, sigma8, bound8, invalid8) = bearings_statistics(8, frames, 12);
    eprintln!(
        "bearings σ_b = 0.002 rad, σ_p = 0.003 m, {frames} frames: \
         3 robots RMS position error {:.5} m, mean Δ {:.5} rad, coverage Δ {:.4} Δ/3 {:.4}, invalid {invalid3}; \
         8 robots RMS {:.5} m, mean Δ {:.5} rad, coverage Δ {:.4} Δ/3 {:.4}, invalid {invalid8}",
        rms3, bound3, cover3, sigma3, rms8, bound8, cover8, sigma8
    );
    assert_eq!((invalid3, invalid8), (0, 0));
    // Independent views: about sqrt(3/8) ≈ 0.61 of the error; demand at least 25% better.
    assert!(rms8 < 0.75 * rms3, "3: {rms3}, 8: {rms8}");
    assert!(bound8 < bound3);
    // 3σ promises 99.73%; allow 0.5% for linearisation and sampling (σ of the share ≈ 0.04%).
    for cover in [cover3, cover8] {
        assert!(cover >= 0.99 - 0.005, "coverage {cover}");
    }
    // Honest, not merely loose: the 1σ share is near 68.3% (a bound inflated 2× would give 95%).
    for share in [sigma3, sigma8] {
        assert!((0.64..0.73).contains(&share), "1σ share {share}");
    }
}

#[test]
fn corrupted_estimates_fail_validation_and_the_others_pass() {
    let n = 3;
    let r = resolve(&Scenario::builtin_default());
    let windows: Vec<CorruptionWindow> = vec!["1@0.5:0.3".parse().unwrap()];
    let limits = Limits::for_robots(n as u32);
    let mut est = Estimator::new(&r);
    let mut out = outputs();
    let (mut rejected, mut in_window) = (0, 0);
    for t in 0..1500u64 {
        est.push_truth(&truth_at(t, n));
        if est.poll_frame(&mut out).is_none() {
            continue;
        }
        let elapsed_s = t as f64 * 1e-3;
        for e in &mut out[..n] {
            let corrupted = apply_corruption(&windows, elapsed_s, e);
            let should = e.robot_id == 1 && (0.5..0.8).contains(&elapsed_s);
            assert_eq!(corrupted, should);
            if should {
                in_window += 1;
                assert!(e.validate(&limits).is_err(), "{e:?}");
                rejected += 1;
            } else {
                assert_eq!(e.validate(&limits), Ok(()), "robot {}", e.robot_id);
            }
        }
    }
    assert_eq!((in_window, rejected), (30, 30));
}

#[test]
fn absent_robots_are_invalid_dead_ones_are_still_seen() {
    let n = 4;
    let r = resolve(&noise_free(n, PerceptionMode::Bearings));
    let mut est = Estimator::new(&r);
    let mut out = outputs();
    let mut w = truth_at(100, n);
    w.robots[1].alive = 0; // dead but its body is there
    w.robots[2].present = 0; // removed from the arena
    w.robots[2].alive = 0;
    est.estimate_frame(&w, &mut out);
    for e in &out[..n] {
        assert_eq!(e.teammate_valid[1], 1, "a dead robot's body is still seen");
        assert_eq!(e.teammates[1], w.robots[1].pose);
        assert_eq!(e.teammate_valid[2], 0, "a removed robot is not seen");
        assert_eq!(
            e.teammates[2],
            caging_runtime::Pose2::ZERO,
            "not zero-filled truth"
        );
        // Two live observers remain: the object is still estimated, except by the robot
        // that is gone.
        if e.robot_id == 2 {
            assert_eq!(e.object_valid, 0);
        } else {
            assert_eq!(e.object_valid, 1);
            assert!((e.object_pose.x - w.object_pose.x).abs() < 1e-9);
        }
    }
    assert_eq!(out[2].own_valid, 0);
    assert_eq!(out[1].own_valid, 1);
    // One live observer cannot triangulate: the object becomes invalid, not guessed.
    w.robots[3].alive = 0;
    est.estimate_frame(&w, &mut out);
    assert!(out[..n].iter().all(|e| e.object_valid == 0));
    assert!(
        out[..n]
            .iter()
            .all(|e| e.validate(&Limits::for_robots(4)).is_ok())
    );
}

use caging_runtime::Scenario;
