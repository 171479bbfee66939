//! Cross-process transport, isolation between runs, and crash cleanup, with real processes.
//!
//! The child process is this same test binary re-run on one test (`child_publisher`) with the
//! role given in environment variables, so the test needs no extra binary.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use caging_runtime::liveliness;
use caging_runtime::{Limits, Publisher, RunNamespace, Subscriber, Topic, WorldState, create_node};

const ROLE_VAR: &str = "CAGING_TEST_CHILD_ROLE";
const RUN_VAR: &str = "CAGING_TEST_RUN_ID";
const SAMPLES: u64 = 300;
const ROBOTS: u32 = 64;

/// A WorldState whose every field is a function of its tick, so the receiver can check all of
/// them arrived intact.
fn patterned_state(tick: u64) -> WorldState {
    let mut s = WorldState::ZERO;
    s.tick = tick;
    s.sim_time_ns = tick * 1_000_000;
    s.truth_stamp_ns = 7 + tick;
    s.object_pose.x = tick as f64 * 0.5;
    s.object_pose.y = -(tick as f64);
    s.object_pose.theta = 0.25;
    s.object_twist.omega = 0.125;
    s.robot_count = ROBOTS;
    for (k, r) in s.robots.iter_mut().enumerate() {
        r.pose.x = tick as f64 + k as f64;
        r.pose.y = k as f64 * 0.5;
        r.twist.vx = (k % 7) as f64 * 0.1;
        r.alive = (k % 2) as u8;
        r.present = 1;
    }
    s
}

/// Runs only as a child (the role variable set); as part of the normal suite it returns.
#[test]
fn child_publisher() {
    let Ok(role) = std::env::var(ROLE_VAR) else {
        return;
    };
    let run_id = std::env::var(RUN_VAR).expect("run id for the child");
    let namespace = RunNamespace::new(&run_id).unwrap();
    let node = create_node(&namespace, "test-child").unwrap();
    let publisher = Publisher::<WorldState>::create(&node, &namespace, Topic::WorldState).unwrap();
    match role.as_str() {
        "finite" => {
            for tick in 0..SAMPLES {
                publisher.publish(&patterned_state(tick)).unwrap();
                std::thread::sleep(Duration::from_micros(500));
            }
        }
        // Publishes until killed.
        "forever" => {
            for tick in 0.. {
                publisher.publish(&patterned_state(tick)).unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        other => panic!("unknown child role {other}"),
    }
}

fn spawn_child(role: &str, run_id: &str) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_publisher",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(ROLE_VAR, role)
        .env(RUN_VAR, run_id)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn the child test process")
}

/// Kills the child by PID if the test fails before reaping it.
struct Reaper(Option<Child>);

impl Drop for Reaper {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

#[test]
fn world_state_from_another_process_arrives_intact_and_in_order() {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    let received = {
        let node = create_node(&namespace, "test-parent").unwrap();
        let mut subscriber = Subscriber::<WorldState>::create(
            &node,
            &namespace,
            Topic::WorldState,
            Limits::for_robots(ROBOTS),
        )
        .unwrap();
        let mut reaper = Reaper(Some(spawn_child("finite", namespace.run_id())));
        let mut received = Vec::new();
        let watchdog = Instant::now() + Duration::from_secs(30);
        loop {
            subscriber.for_each(|s| received.push(*s)).expect("receive");
            let exited = reaper.0.as_mut().unwrap().try_wait().unwrap().is_some();
            if exited {
                subscriber.for_each(|s| received.push(*s)).unwrap();
                break;
            }
            assert!(Instant::now() < watchdog, "child did not finish in time");
            std::thread::sleep(Duration::from_micros(200));
        }
        let status = reaper.0.take().unwrap().wait().unwrap();
        assert!(status.success(), "child failed: {status}");
        assert_eq!(subscriber.rejected(), 0);
        received
    };

    // The subscriber drains continuously, so nearly everything arrives; the buffer may drop a
    // few under load (safe overflow), but never reorders or corrupts.
    assert!(
        received.len() as u64 >= SAMPLES / 2,
        "only {} of {SAMPLES} samples arrived",
        received.len()
    );
    for pair in received.windows(2) {
        assert!(
            pair[0].tick < pair[1].tick,
            "out of order: {} then {}",
            pair[0].tick,
            pair[1].tick
        );
    }
    for sample in &received {
        assert_eq!(
            *sample,
            patterned_state(sample.tick),
            "tick {} corrupted",
            sample.tick
        );
    }
    liveliness::remove_run(&namespace).unwrap();
    assert!(liveliness::shm_entries(&namespace).is_empty());
}

#[test]
fn two_runs_never_see_each_others_samples() {
    let run_a = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    let run_b = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let node_a = create_node(&run_a, "a").unwrap();
        let node_b = create_node(&run_b, "b").unwrap();
        let limits = Limits::for_robots(ROBOTS);
        let mut sub_a =
            Subscriber::<WorldState>::create(&node_a, &run_a, Topic::WorldState, limits).unwrap();
        let mut sub_b =
            Subscriber::<WorldState>::create(&node_b, &run_b, Topic::WorldState, limits).unwrap();
        let pub_a = Publisher::<WorldState>::create(&node_a, &run_a, Topic::WorldState).unwrap();
        let pub_b = Publisher::<WorldState>::create(&node_b, &run_b, Topic::WorldState).unwrap();
        pub_a.publish(&patterned_state(1)).unwrap();
        pub_b.publish(&patterned_state(2)).unwrap();
        pub_a.publish(&patterned_state(3)).unwrap();

        let mut ticks_a = Vec::new();
        let mut ticks_b = Vec::new();
        sub_a.for_each(|s| ticks_a.push(s.tick)).unwrap();
        sub_b.for_each(|s| ticks_b.push(s.tick)).unwrap();
        assert_eq!(ticks_a, vec![1, 3]);
        assert_eq!(ticks_b, vec![2]);
    }
    for run in [&run_a, &run_b] {
        liveliness::remove_run(run).unwrap();
        assert!(liveliness::shm_entries(run).is_empty());
    }
}

#[test]
fn a_killed_publisher_is_detected_dead_and_its_resources_are_cleaned() {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let node = create_node(&namespace, "test-parent").unwrap();
        let mut subscriber = Subscriber::<WorldState>::create(
            &node,
            &namespace,
            Topic::WorldState,
            Limits::for_robots(ROBOTS),
        )
        .unwrap();
        let mut reaper = Reaper(Some(spawn_child("forever", namespace.run_id())));
        let watchdog = Instant::now() + Duration::from_secs(30);
        while subscriber.latest().unwrap().is_none() {
            assert!(Instant::now() < watchdog, "no sample from the child");
            std::thread::sleep(Duration::from_millis(1));
        }
        let nodes = liveliness::list_nodes(&namespace).unwrap();
        assert!(
            nodes.iter().any(|n| n.name == "test-child" && n.alive),
            "{nodes:?}"
        );

        let mut child = reaper.0.take().unwrap();
        child.kill().unwrap(); // SIGKILL: no chance to clean up
        child.wait().unwrap();

        assert_eq!(
            liveliness::dead_nodes(&namespace).unwrap(),
            vec!["test-child"]
        );
        assert_eq!(
            liveliness::clean_dead_nodes(&namespace).unwrap(),
            vec!["test-child"]
        );
        assert!(liveliness::dead_nodes(&namespace).unwrap().is_empty());
        let nodes = liveliness::list_nodes(&namespace).unwrap();
        assert!(nodes.iter().all(|n| n.name != "test-child"), "{nodes:?}");
    }
    liveliness::remove_run(&namespace).unwrap();
    assert!(
        liveliness::shm_entries(&namespace).is_empty(),
        "left in /dev/shm: {:?}",
        liveliness::shm_entries(&namespace)
    );
    assert!(!namespace.root_dir().exists());
}
