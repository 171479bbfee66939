//! One dead-node watcher per host: the scanner publishes who is dead on the deaths service,
//! and an agent learns it from a plain subscriber, without scanning anything itself.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use caging_runtime::watch::{DeadNodeScanner, DeathNotices, PeerLiveness};
use caging_runtime::{Limits, RunNamespace, create_node, liveliness};

const RUN_VAR: &str = "CAGING_TEST_DEATHS_RUN_ID";

/// Runs only as a child (the variable set): holds node `robot-0` of the run until killed.
#[test]
fn child_agent_node() {
    let Ok(run_id) = std::env::var(RUN_VAR) else {
        return;
    };
    let namespace = RunNamespace::new(&run_id).unwrap();
    let _node = create_node(&namespace, "robot-0").unwrap();
    // Killed by the parent long before; the bound only keeps an orphan from living on.
    std::thread::sleep(Duration::from_secs(120));
}

/// Kills the child by PID if the test fails before reaping it.
struct Reaper(Child);

impl Drop for Reaper {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn an_agent_process_that_dies_wakes_the_watcher_without_waiting_for_its_next_scan() {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let mut child = Reaper(
            Command::new(std::env::current_exe().unwrap())
                .args(["--exact", "child_agent_node", "--test-threads=1"])
                .env(RUN_VAR, namespace.run_id())
                .stdout(Stdio::null())
                .spawn()
                .expect("spawn the child test process"),
        );
        let watchdog = Instant::now() + Duration::from_secs(30);
        while !liveliness::list_nodes(&namespace)
            .unwrap()
            .iter()
            .any(|n| n.name == "robot-0" && n.alive)
        {
            assert!(Instant::now() < watchdog, "the child never made its node");
            std::thread::sleep(Duration::from_millis(5));
        }
        let reader = create_node(&namespace, "deaths-reader").unwrap();
        let notices = DeathNotices::open(&reader, &namespace, Limits::for_robots(1)).unwrap();
        // A scan period far beyond the watchdog: only the process's exit descriptor can tell
        // the watcher in time.
        let scanner = DeadNodeScanner::spawn_publishing(
            namespace.clone(),
            1,
            Duration::from_secs(600),
            "deaths-watch",
        )
        .unwrap();
        // The first notice follows the first listing, which saw the node alive and started
        // watching its process.
        while notices.last_scan() == 0 {
            assert_eq!(notices.dead_mask(), 0, "robot 0 is alive");
            assert!(Instant::now() < watchdog, "no notice from the watcher");
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(scanner.dead_mask(), 0, "robot 0 is alive");
        child.0.kill().unwrap();
        child.0.wait().unwrap();
        while scanner.dead_mask() != 1 {
            assert!(
                Instant::now() < watchdog,
                "the watcher missed robot 0's death"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        drop(scanner);
        drop(notices);
    }
    let _ = liveliness::clean_dead_nodes(&namespace);
    liveliness::remove_run(&namespace).unwrap();
    assert!(liveliness::shm_entries(&namespace).is_empty());
}

#[test]
fn an_agent_learns_from_the_watchers_notices_which_teammate_died() {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let reader = create_node(&namespace, "deaths-reader").unwrap();
        let notices = DeathNotices::open(&reader, &namespace, Limits::for_robots(3)).unwrap();
        let robot_0 = create_node(&namespace, "robot-0").unwrap();
        let robot_1 = create_node(&namespace, "robot-1").unwrap();
        let scanner = DeadNodeScanner::spawn_publishing(
            namespace.clone(),
            3,
            Duration::from_millis(5),
            "deaths-watch",
        )
        .unwrap();

        // Both nodes existed before the first scan: once a notice arrives, the watcher has
        // seen them alive, so robot 1 vanishing afterwards is a death.
        let watchdog = Instant::now() + Duration::from_secs(30);
        while notices.last_scan() == 0 {
            assert_eq!(notices.dead_mask(), 0, "both teammates alive");
            assert!(Instant::now() < watchdog, "no notice from the watcher");
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(scanner.dead_mask(), 0);
        drop(robot_1);
        while notices.dead_mask() & 0b10 == 0 {
            assert!(
                Instant::now() < watchdog,
                "robot 1's death never reached the reader"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(notices.dead_mask(), 0b10, "only robot 1 is dead");
        assert_eq!(notices.rejected(), 0);
        // Robot 2 never started: not dead, only absent.
        drop(scanner);
        // A death is never revoked, even after the watcher stops.
        assert_eq!(notices.dead_mask(), 0b10);
        drop(robot_0);
    }
    liveliness::remove_run(&namespace).unwrap();
    assert!(liveliness::shm_entries(&namespace).is_empty());
}
