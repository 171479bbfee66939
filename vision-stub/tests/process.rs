//! The real binary, cross-process: WorldState published from this test process, Estimates
//! received back over iceoryx2, then SIGTERM, reaping and a clean namespace.

mod common;

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use caging_runtime::clock::monotonic_ns;
use caging_runtime::lockstep::{self, Waker};
use caging_runtime::scenario::PerceptionMode;
use caging_runtime::{
    Estimate, Limits, Publisher, RunNamespace, Subscriber, Topic, WorldState, create_node,
    liveliness,
};
use common::*;

const BIN: &str = env!("CARGO_BIN_EXE_vision-stub");

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("vision-stub-{tag}"));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Kills the child if the test panics before reaping it.
struct Reaper(Option<Child>);

impl Drop for Reaper {
    fn drop(&mut self) {
        if let Some(child) = &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn wait_with_deadline(child: &mut Child, deadline: Duration) -> Option<ExitStatus> {
    let until = Instant::now() + deadline;
    while Instant::now() < until {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

fn sigterm(child: &Child) {
    let status = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success());
}

#[test]
fn estimates_cross_processes_with_the_configured_latency_and_the_run_leaves_nothing() {
    let n = 3;
    let mut scenario = noise_free(n, PerceptionMode::Bearings);
    scenario.perception.rate_hz = 100.0;
    scenario.perception.latency_ms = 10.0;
    let resolved = resolve(&scenario);
    let latency = resolved.latency_ticks;
    assert_eq!(latency, 10);

    let run_id = RunNamespace::generate_run_id();
    let ns = RunNamespace::new(&run_id).unwrap();
    let dir = TempDir::new(&run_id);
    let scenario_path = dir.0.join("scenario.toml");
    std::fs::write(&scenario_path, scenario.to_toml()).unwrap();
    let log_path = dir.0.join("stderr.log");

    let child = Command::new(BIN)
        .arg("--scenario")
        .arg(&scenario_path)
        .arg("--run-id")
        .arg(&run_id)
        // Robot 1's estimates are corrupted for the whole test.
        .args(["--corrupt", "1@0:1000"])
        // The "running" line below says its ports are open.
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .unwrap();
    let mut reaper = Reaper(Some(child));
    let log = || std::fs::read_to_string(&log_path).unwrap_or_default();
    let start = Instant::now();
    let watchdog = Duration::from_secs(60);
    let mut alive = |what: &str, count: usize| {
        assert!(
            start.elapsed() < watchdog,
            "watchdog: {what} ({count} estimates) after {:?}; stub log:\n{}",
            start.elapsed(),
            log()
        );
        if let Some(status) = reaper.0.as_mut().unwrap().try_wait().unwrap() {
            panic!("vision-stub exited early ({status}); log:\n{}", log());
        }
    };
    // Its WorldState subscriber exists once it says it runs, so it misses no tick from the
    // first on.
    while !log().contains("vision-stub running") {
        alive("waiting for the stub to start", 0);
        std::thread::sleep(Duration::from_millis(10));
    }

    {
        let node = create_node(&ns, "test-world").unwrap();
        let world = Publisher::<WorldState>::create(&node, &ns, Topic::WorldState).unwrap();
        let wake_stub = Waker::open(&node, &ns, lockstep::VISION_PARTICIPANT).unwrap();
        let limits = Limits::for_robots(n as u32);
        let mut est0 =
            Subscriber::<Estimate>::create(&node, &ns, Topic::Estimate(0), limits).unwrap();
        let mut est1 =
            Subscriber::<Estimate>::create(&node, &ns, Topic::Estimate(1), limits).unwrap();

        // Publish truth at 500 Hz and wake the stub after each tick, as world-sim does. The
        // stub buffers 4 WorldStates, so a loaded machine that stalls it for longer would drop
        // ticks a frame needs: after each frame's due tick (every 10th), nothing more is
        // published until that frame's estimate is back. Every frame's truth is then the
        // previous due tick, which the stub has taken in. Frame 1's truth is tick 0, the one
        // tick no estimate confirms: should the stub have lost it, frame 1 never comes, and
        // tick 10 waits only so long before the run goes on.
        let first_frame_wait = Duration::from_secs(5);
        let mut stamps: Vec<u64> = Vec::new();
        let mut received: Vec<Estimate> = Vec::new();
        let mut next = Instant::now();
        while received.len() < 30 {
            alive("publishing truth", received.len());
            let tick = stamps.len() as u64;
            let mut w = truth_at(tick, n);
            w.truth_stamp_ns = monotonic_ns();
            stamps.push(w.truth_stamp_ns);
            world.publish(&w).unwrap();
            wake_stub.wake();
            let due = tick >= latency && tick.is_multiple_of(10);
            let before = received.len();
            let waited_from = Instant::now();
            loop {
                est0.for_each(|e| received.push(*e)).unwrap();
                est1.for_each(|_| {}).unwrap();
                let back = received.len() > before;
                let gave_up = received.is_empty() && waited_from.elapsed() > first_frame_wait;
                if !due || back || gave_up {
                    break;
                }
                alive(&format!("waiting for the frame due at tick {tick}"), before);
                std::thread::sleep(Duration::from_millis(1));
            }
            next += Duration::from_millis(2);
            next = next.max(Instant::now());
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }

        let mut previous: Option<Estimate> = None;
        for e in &received {
            let t = e.truth_tick;
            // Frame k is due at tick 10k; its truth is exactly `latency` ticks older.
            assert_eq!((t + latency) % 10, 0, "truth tick {t}");
            let w = truth_at(t, n);
            assert_eq!(e.truth_stamp_ns, stamps[t as usize], "stamp of tick {t}");
            // Causality: published only after the due tick had been published here.
            assert!(e.publish_stamp_ns >= stamps[(t + latency) as usize]);
            assert_eq!((e.robot_id, e.robot_count), (0, n as u32));
            assert_eq!(e.own_pose, w.robots[0].pose);
            assert_eq!(e.teammates[2], w.robots[2].pose);
            assert_eq!(e.object_valid, 1);
            assert!((e.object_pose.x - w.object_pose.x).abs() < 1e-9);
            assert!((e.object_pose.y - w.object_pose.y).abs() < 1e-9);
            assert!(angle_diff(e.object_pose.theta, w.object_pose.theta).abs() < 1e-9);
            if let Some(p) = previous {
                assert_eq!(e.sequence, p.sequence + 1, "no frame lost or reordered");
                assert_eq!(e.truth_tick, p.truth_tick + 10);
            }
            previous = Some(*e);
        }
        let latencies_ms: Vec<f64> = received
            .iter()
            .map(|e| (e.publish_stamp_ns - e.truth_stamp_ns) as f64 * 1e-6)
            .collect();
        eprintln!(
            "{} estimates for robot 0; truth→publish latency min {:.2} ms, max {:.2} ms \
             (10 ticks published at 2 ms/tick ≈ 20 ms); robot 1: {} accepted, {} rejected",
            received.len(),
            latencies_ms.iter().cloned().fold(f64::MAX, f64::min),
            latencies_ms.iter().cloned().fold(0.0, f64::max),
            est1.accepted(),
            est1.rejected(),
        );
        // The corrupted robot's estimates travel the real path and are all rejected on receipt.
        assert_eq!(est1.accepted(), 0);
        assert!(est1.rejected() >= 20, "{}", est1.rejected());
        assert_eq!(est0.rejected(), 0);
    }

    let mut child = reaper.0.take().unwrap();
    sigterm(&child);
    let status = wait_with_deadline(&mut child, Duration::from_secs(10));
    let status = match status {
        Some(s) => s,
        None => {
            let _ = child.kill();
            let _ = child.wait();
            panic!("vision-stub ignored SIGTERM for 10 s; log:\n{}", log());
        }
    };
    assert!(status.success(), "exit {status}; log:\n{}", log());
    let leftover = liveliness::shm_entries(&ns);
    liveliness::remove_run(&ns).unwrap();
    assert!(liveliness::shm_entries(&ns).is_empty());
    assert!(!ns.root_dir().exists());
    eprintln!(
        "before remove_run: {} shm entries left after both sides closed: {leftover:?}",
        leftover.len()
    );
}

#[test]
fn help_documents_the_options() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for option in ["--scenario", "--run-id", "--corrupt", "I@T:D"] {
        assert!(text.contains(option), "{option} missing from:\n{text}");
    }
}

#[test]
fn bad_input_exits_with_status_2_and_a_message() {
    let run_id = RunNamespace::generate_run_id();
    let dir = TempDir::new(&format!("bad-{run_id}"));
    let bad = dir.0.join("bad.toml");
    let mut s = caging_runtime::Scenario::builtin_default();
    s.perception.dropout_probability = 1.5;
    std::fs::write(&bad, s.to_toml()).unwrap();
    let good = dir.0.join("good.toml");
    std::fs::write(&good, caging_runtime::Scenario::builtin_default().to_toml()).unwrap();

    let cases: [(&[&str], &str); 4] = [
        (
            &["--scenario", bad.to_str().unwrap()],
            "perception.dropout_probability",
        ),
        (
            &["--scenario", "/nonexistent/x.toml"],
            "cannot read scenario",
        ),
        (
            &["--scenario", good.to_str().unwrap(), "--corrupt", "7@1:1"],
            "robot 7",
        ),
        (
            &["--scenario", good.to_str().unwrap(), "--corrupt", "1@x"],
            "corrupt",
        ),
    ];
    for (args, expected) in cases {
        let out = Command::new(BIN)
            .args(args)
            .args(["--run-id", &run_id])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
    assert!(liveliness::shm_entries(&RunNamespace::new(&run_id).unwrap()).is_empty());
}
