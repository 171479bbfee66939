//! Receiving in place: `Subscriber::next_in_place` and `latest_in_place` lend validated
//! samples where they lie in shared memory; invalid ones are counted and never lent; the
//! copying `latest` still returns the newest valid sample; `next_view` checks each field as it
//! is read.

mod common;

use caging_runtime::{Publisher, Rejection, Subscriber, WorldState};

fn state(tick: u64) -> WorldState {
    let mut w = WorldState::ZERO;
    w.robot_count = 3;
    w.tick = tick;
    w.robots[1].pose.x = tick as f64;
    w
}

fn corrupt(tick: u64) -> WorldState {
    let mut w = state(tick);
    w.robots[2].pose.y = f64::NAN;
    w
}

fn with_ports(body: impl FnOnce(&Publisher<WorldState>, &mut Subscriber<WorldState>)) {
    common::with_world_ports("receive-in-place", body);
}

#[test]
fn next_in_place_lends_valid_samples_oldest_first_and_skips_corrupt_ones() {
    with_ports(|publisher, subscriber| {
        for w in [state(1), corrupt(2), state(3), corrupt(4)] {
            publisher.publish(&w).unwrap();
        }
        let first = subscriber
            .next_in_place()
            .unwrap()
            .expect("tick 1 is valid");
        assert_eq!(*first, state(1));
        drop(first);
        let second = subscriber
            .next_in_place()
            .unwrap()
            .expect("tick 3 is valid");
        assert_eq!((second.tick, second.robots[1].pose.x), (3, 3.0));
        drop(second);
        assert!(subscriber.next_in_place().unwrap().is_none());
        assert_eq!((subscriber.accepted(), subscriber.rejected()), (2, 2));
    });
}

#[test]
fn latest_in_place_lends_the_newest_valid_sample_and_releases_the_rest() {
    with_ports(|publisher, subscriber| {
        // Many rounds: samples released by the views must come back to the publisher, or its
        // loans run out.
        for round in 0..50u64 {
            let base = 10 * round;
            for w in [state(base + 1), state(base + 2), corrupt(base + 3)] {
                publisher.publish(&w).unwrap();
            }
            let newest = subscriber.latest_in_place().unwrap().expect("a valid one");
            assert_eq!(newest.tick, base + 2, "round {round}");
            drop(newest);
            assert!(subscriber.latest_in_place().unwrap().is_none());
        }
        assert_eq!((subscriber.accepted(), subscriber.rejected()), (100, 50));
    });
}

#[test]
fn latest_copies_the_newest_valid_sample_even_when_a_corrupt_one_follows_it() {
    with_ports(|publisher, subscriber| {
        for w in [state(7), state(8), corrupt(9)] {
            publisher.publish(&w).unwrap();
        }
        assert_eq!(subscriber.latest().unwrap(), Some(state(8)));
        assert_eq!((subscriber.accepted(), subscriber.rejected()), (2, 1));
        assert_eq!(subscriber.latest().unwrap(), None);
    });
}

#[test]
fn next_view_checks_each_field_as_it_is_read_and_counts_a_sample_whose_read_field_fails() {
    with_ports(|publisher, subscriber| {
        for w in [state(1), corrupt(2), corrupt(3)] {
            publisher.publish(&w).unwrap();
        }
        let first = subscriber.next_view().unwrap().expect("tick 1");
        assert_eq!((first.tick(), first.robot_count()), (1, Ok(3)));
        assert_eq!(first.robot(1).unwrap().pose.x, 1.0);
        assert_eq!(first.object().unwrap().pose, WorldState::ZERO.object_pose);
        assert_eq!(first.to_checked(), Ok(state(1)));
        // An id beyond the run is the caller's mistake, not the sample's: it stays accepted.
        assert!(matches!(
            first.robot(3),
            Err(Rejection::OutOfRange {
                field: "robot id",
                value: 3,
                limit: 3
            })
        ));
        drop(first);

        // Tick 2's corrupt slot is robot 2: reading robot 1 succeeds, robot 2 names the field.
        let second = subscriber.next_view().unwrap().expect("tick 2");
        assert_eq!(second.robot(1).unwrap().pose.x, 2.0);
        assert_eq!(
            second.robot(2),
            Err(Rejection::NonFinite {
                field: "robots[].pose"
            })
        );
        assert!(second.to_checked().is_err());
        drop(second);
        assert_eq!((subscriber.accepted(), subscriber.rejected()), (1, 1));
        assert_eq!(
            subscriber.last_rejection(),
            Some(Rejection::NonFinite {
                field: "robots[].pose"
            })
        );

        // Tick 3 is read only for its header, which has no invalid value: it stays accepted.
        let third = subscriber.next_view().unwrap().expect("tick 3");
        assert_eq!(third.tick(), 3);
        drop(third);
        assert!(subscriber.next_view().unwrap().is_none());
        assert_eq!((subscriber.accepted(), subscriber.rejected()), (2, 1));
    });
}

#[test]
fn next_view_refuses_robots_of_a_sample_from_a_run_of_another_size() {
    with_ports(|publisher, subscriber| {
        let mut w = state(5);
        w.robot_count = 40;
        publisher.publish(&w).unwrap();
        let view = subscriber.next_view().unwrap().expect("tick 5");
        assert!(matches!(
            view.robot(0),
            Err(Rejection::OutOfRange {
                field: "robot_count",
                value: 40,
                ..
            })
        ));
        drop(view);
        assert_eq!((subscriber.accepted(), subscriber.rejected()), (0, 1));
    });
}
