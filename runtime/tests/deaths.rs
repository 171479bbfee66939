//! One dead-node watcher per host: the scanner publishes who is dead on the deaths service,
//! and an agent learns it from a plain subscriber, without scanning anything itself.

use std::time::{Duration, Instant};

use caging_runtime::watch::{DeadNodeScanner, DeathNotices, PeerLiveness};
use caging_runtime::{Limits, RunNamespace, create_node, liveliness};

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
