//! Publishing in place: `Publisher::publish_with` fills the loaned sample where it lies, and
//! whatever it leaves alone arrives as zero, even in a chunk that held a full sample before.

use caging_runtime::{Limits, Publisher, RunNamespace, Subscriber, Topic, WorldState, create_node};

#[test]
fn a_sample_filled_in_the_loan_arrives_with_only_the_fields_written() {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let node = create_node(&namespace, "in-place").unwrap();
        let limits = Limits::for_robots(3);
        let publisher =
            Publisher::<WorldState>::create(&node, &namespace, Topic::WorldState).unwrap();
        let mut subscriber =
            Subscriber::<WorldState>::create(&node, &namespace, Topic::WorldState, limits).unwrap();
        for round in 0..20u64 {
            // A full value first, so later loans may reuse a chunk with data in it.
            let mut full = WorldState::ZERO;
            full.robot_count = 3;
            full.tick = 1_000 + round;
            full.object_pose.x = 1.5;
            full.robots[2].pose.y = -2.0;
            full.robots[2].alive = 1;
            publisher.publish(&full).unwrap();
            assert_eq!(subscriber.latest().unwrap(), Some(full));

            publisher
                .publish_with(|w| {
                    w.robot_count = 3;
                    w.tick = round;
                    w.truth_stamp_ns = 42 + round;
                })
                .unwrap();
            let got = subscriber
                .latest()
                .unwrap()
                .expect("the in-place sample arrives");
            let mut expected = WorldState::ZERO;
            expected.robot_count = 3;
            expected.tick = round;
            expected.truth_stamp_ns = 42 + round;
            assert_eq!(
                got, expected,
                "round {round}: only the written fields are set"
            );
        }
    }
    caging_runtime::liveliness::remove_run(&namespace).unwrap();
    assert!(caging_runtime::liveliness::shm_entries(&namespace).is_empty());
}
