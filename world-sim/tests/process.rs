//! The real `world-sim` binary, driven from this process over iceoryx2.

mod common;

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use caging_runtime::samples::{Control, WorldState};
use caging_runtime::scenario::{Kinematics, Scenario};
use caging_runtime::{Limits, Publisher, RunNamespace, Subscriber, Topic, create_node, liveliness};
use common::{PARKED, control};

const WATCHDOG: Duration = Duration::from_secs(10);

/// Kills and reaps the child if the test fails before it could stop it properly, and removes
/// the run's shared memory and temp files whatever happens.
struct RunGuard {
    child: Option<Child>,
    namespace: RunNamespace,
    dir: PathBuf,
}

impl Drop for RunGuard {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
        let _ = liveliness::remove_run(&self.namespace);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn temp_dir(run_id: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("world-sim-test-{run_id}"));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Polls `f` until it returns Some, failing the test after the watchdog.
fn poll<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + WATCHDOG;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn wait_for_exit(child: &mut Child) -> ExitStatus {
    poll("world-sim to exit after SIGTERM", || {
        child.try_wait().expect("try_wait")
    })
}

#[test]
fn the_binary_drives_robot_0_marks_dead_agents_and_leaves_no_shared_memory() {
    let run_id = RunNamespace::generate_run_id();
    let namespace = RunNamespace::new(&run_id).unwrap();
    let dir = temp_dir(&run_id);
    let mut guard = RunGuard {
        child: None,
        namespace: namespace.clone(),
        dir: dir.clone(),
    };

    let mut s = Scenario::builtin_default();
    s.robots.start = caging_runtime::scenario::StartSpec::Poses {
        poses: vec![[-1.0, -1.5, 0.0], PARKED[0], PARKED[1]],
    };
    s.world.rate_hz = 500.0;
    let scenario_path = dir.join("scenario.toml");
    std::fs::write(&scenario_path, s.to_toml()).unwrap();
    let stats_path = dir.join("stats.json");

    // A stand-in for robot 1's agent: alive before world-sim starts, dropped later.
    let fake_agent = create_node(&namespace, "robot-1").unwrap();

    let child = Command::new(env!("CARGO_BIN_EXE_world-sim"))
        .arg("--scenario")
        .arg(&scenario_path)
        .arg("--run-id")
        .arg(&run_id)
        .arg("--stats-out")
        .arg(&stats_path)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn world-sim");
    let pid = child.id() as libc::pid_t;
    guard.child = Some(child);

    {
        let node = create_node(&namespace, "test-driver").unwrap();
        let mut states = Subscriber::<WorldState>::create(
            &node,
            &namespace,
            Topic::WorldState,
            Limits::for_robots(3),
        )
        .unwrap();
        let commands = Publisher::<Control>::create(&node, &namespace, Topic::Control(0)).unwrap();

        let first = poll("the first WorldState", || states.latest().unwrap());
        assert_eq!(first.robot_count, 3);
        let x0 = first.robots[0].pose.x;

        // One corrupt command (NaN): world-sim must reject and count it, not use it.
        let mut bad = control(0, Kinematics::Holonomic, f64::NAN, 0.0, 0.0);
        bad.sequence = 0;
        commands.publish(&bad).unwrap();

        let mut sequence = 1;
        let moving = poll("robot 0 to move as commanded", || {
            let mut cmd = control(0, Kinematics::Holonomic, 0.2, 0.0, 0.0);
            cmd.sequence = sequence;
            sequence += 1;
            commands.publish(&cmd).unwrap();
            states
                .latest()
                .unwrap()
                .filter(|s| s.robots[0].pose.x - x0 > 0.05 && s.robots[0].twist.vx > 0.15)
        });
        assert!(moving.robots[0].twist.vx <= 0.2 + 1e-6);
        assert!(moving.robots[0].twist.vy.abs() < 1e-6);
        assert!(moving.sim_time_ns == moving.tick * 2_000_000);
        assert!(moving.truth_stamp_ns > 0);
        assert_eq!(moving.robots[1].alive, 1, "robot 1's agent is still alive");

        // Robot 1's agent goes away: world-sim notices through the node scan.
        drop(fake_agent);
        let after = poll("robot 1 to be marked dead", || {
            states.latest().unwrap().filter(|s| s.robots[1].alive == 0)
        });
        assert_eq!(after.robots[1].present, 1, "passive policy keeps the body");
        assert_eq!(after.robots[2].alive, 1, "robot 2 never had a node to lose");
        assert_eq!(after.robots[0].alive, 1);

        // SIGTERM by PID, then reap.
        // SAFETY: kill(2) with our own child's pid and a valid signal number.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
        let status = wait_for_exit(guard.child.as_mut().unwrap());
        guard.child = None;
        assert!(status.success(), "world-sim exited with {status}");
    }

    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats_path).unwrap()).unwrap();
    assert!(stats["rejected"][0].as_u64().unwrap() >= 1, "{stats}");
    assert!(
        stats["accepted_commands"][0].as_u64().unwrap() >= 1,
        "{stats}"
    );
    assert_eq!(stats["dead_robots"], serde_json::json!([1]), "{stats}");
    assert!(stats["loop"]["cycles"].as_u64().unwrap() > 0, "{stats}");

    liveliness::remove_run(&namespace).unwrap();
    let left = liveliness::shm_entries(&namespace);
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
    assert!(!namespace.root_dir().exists());
}

#[test]
fn a_bad_scenario_exits_with_status_2_naming_the_field() {
    let run_id = RunNamespace::generate_run_id();
    let namespace = RunNamespace::new(&run_id).unwrap();
    let dir = temp_dir(&run_id);
    let _guard = RunGuard {
        child: None,
        namespace: namespace.clone(),
        dir: dir.clone(),
    };

    let mut s = Scenario::builtin_default();
    s.world.control_timeout_ms = -5.0;
    let bad_field = dir.join("bad.toml");
    std::fs::write(&bad_field, s.to_toml()).unwrap();

    let mut s = Scenario::builtin_default();
    s.robots.start = caging_runtime::scenario::StartSpec::Poses {
        poses: vec![[0.0, 0.0, 0.0], PARKED[0], PARKED[1]],
    };
    let overlapping = dir.join("overlap.toml");
    std::fs::write(&overlapping, s.to_toml()).unwrap();

    for (path, expected) in [
        (&bad_field, "world.control_timeout_ms"),
        (&overlapping, "overlap"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_world-sim"))
            .arg("--scenario")
            .arg(path)
            .arg("--run-id")
            .arg(&run_id)
            .stdin(Stdio::null())
            .output()
            .expect("run world-sim");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
        assert!(stderr.contains(expected), "stderr: {stderr}");
    }
    assert!(
        liveliness::shm_entries(&namespace).is_empty(),
        "nothing started"
    );
}
