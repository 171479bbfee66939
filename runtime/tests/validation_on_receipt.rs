//! Samples with NaN, infinities, bad ids or absurd values never reach the caller; they are
//! counted.

use caging_runtime::liveliness;
use caging_runtime::{
    Control, Limits, Publisher, Rejection, RunNamespace, Subscriber, Topic, WorldState, create_node,
};

#[test]
fn corrupt_samples_are_rejected_counted_and_never_returned() {
    let namespace = RunNamespace::new(&RunNamespace::generate_run_id()).unwrap();
    {
        let node = create_node(&namespace, "validation-test").unwrap();
        let limits = Limits::for_robots(3);
        let world_pub =
            Publisher::<WorldState>::create(&node, &namespace, Topic::WorldState).unwrap();
        let mut world_sub =
            Subscriber::<WorldState>::create(&node, &namespace, Topic::WorldState, limits).unwrap();

        let mut good = WorldState::ZERO;
        good.robot_count = 3;
        let mut nan = good;
        nan.object_pose.theta = f64::NAN;
        let mut infinite = good;
        infinite.robots[1].twist.vy = f64::NEG_INFINITY;
        let mut absurd = good;
        absurd.robots[2].pose.x = 3.0e8;
        let mut too_many = good;
        too_many.robot_count = 65;

        // The subscriber buffer holds 4 samples: one good, then three corrupt ones.
        world_pub.publish(&good).unwrap();
        for bad in [nan, infinite, absurd] {
            world_pub.publish(&bad).unwrap();
        }
        let mut seen = Vec::new();
        world_sub.for_each(|s| seen.push(*s)).unwrap();
        assert_eq!(seen, vec![good]);
        assert_eq!(world_sub.rejected(), 3);
        assert_eq!(world_sub.accepted(), 1);
        // The newest sample is corrupt: latest() returns no sample rather than a bad one.
        world_pub.publish(&too_many).unwrap();
        assert_eq!(world_sub.latest().unwrap(), None);
        assert_eq!(world_sub.rejected(), 4);

        let control_pub =
            Publisher::<Control>::create(&node, &namespace, Topic::Control(0)).unwrap();
        let mut control_sub =
            Subscriber::<Control>::create(&node, &namespace, Topic::Control(0), limits).unwrap();
        let mut wrong_id = Control::ZERO;
        wrong_id.robot_id = 9;
        control_pub.publish(&wrong_id).unwrap();
        assert_eq!(control_sub.latest().unwrap(), None);
        assert_eq!(control_sub.rejected(), 1);
        assert!(matches!(
            control_sub.last_rejection(),
            Some(Rejection::OutOfRange {
                field: "robot_id",
                ..
            })
        ));
    }
    liveliness::remove_run(&namespace).unwrap();
    assert!(liveliness::shm_entries(&namespace).is_empty());
}
