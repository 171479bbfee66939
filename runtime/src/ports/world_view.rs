//! A WorldState lent where it lies, each field checked when it is read.
//!
//! [`Subscriber::next_in_place`] checks every robot slot before lending a sample: a receiver
//! that reads two fields still brings every cache line of the sample over. This view defers
//! the checks to the accessors, so a consumer pays for the lines it reads and no more.

use core::cell::Cell;

use iceoryx2::prelude::ipc;

use super::{ReceiveError, Subscriber};
use crate::samples::{Pose2, RobotTruth, Twist2, WorldState};
use crate::validate::{self, Limits, Rejection};

/// The object's truth in a WorldState, copied out and checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectTruth {
    pub pose: Pose2,
    pub twist: Twist2,
    /// Within the goal tolerance.
    pub at_goal: bool,
}

/// A WorldState lent in place by [`Subscriber::next_view`]. The integer header fields (tick,
/// times) have no invalid value and are read as they are. Every other accessor copies the
/// fields it returns out of shared memory and checks the copy, so what it returns is what was
/// checked, whatever a process writing the segment by other means does (the limit of
/// [`super::Received`]). Fields never read are never checked.
///
/// A failed check is an `Err` naming the field; when the view is dropped the sample is then
/// counted as rejected rather than accepted ([`Subscriber::rejected`],
/// [`Subscriber::last_rejection`]), as if the whole-sample check had refused it.
pub struct WorldStateView<'a> {
    sample: iceoryx2::sample::Sample<ipc::Service, WorldState, ()>,
    limits: Limits,
    rejection: Cell<Option<Rejection>>,
    // Lent by the subscriber, which settles the sample's count when the view is dropped.
    subscriber: &'a mut Subscriber<WorldState>,
}

impl WorldStateView<'_> {
    /// Physics step index; the sample's sequence number.
    pub fn tick(&self) -> u64 {
        self.sample.payload().tick
    }

    /// Simulated time (ns since the start of the run).
    pub fn sim_time_ns(&self) -> u64 {
        self.sample.payload().sim_time_ns
    }

    /// CLOCK_MONOTONIC (ns) at which world-sim published this truth.
    pub fn truth_stamp_ns(&self) -> u64 {
        self.sample.payload().truth_stamp_ns
    }

    /// The robots in the run (the subscriber's limits), once the sample's own count is checked
    /// against it.
    pub fn robot_count(&self) -> Result<usize, Rejection> {
        let count = self.sample.payload().robot_count;
        self.settle(validate::robot_count(count, &self.limits))?;
        Ok(count as usize)
    }

    /// The object's pose, twist and goal flag.
    pub fn object(&self) -> Result<ObjectTruth, Rejection> {
        let w = self.sample.payload();
        let (pose, twist, at_goal) = (w.object_pose, w.object_twist, w.object_at_goal);
        self.settle(validate::world_object(&pose, &twist, at_goal, &self.limits))?;
        Ok(ObjectTruth {
            pose,
            twist,
            at_goal: at_goal == 1,
        })
    }

    /// Robot `id`'s slot; an id at or beyond the run's robot count is an `Err`.
    pub fn robot(&self, id: usize) -> Result<RobotTruth, Rejection> {
        let count = self.robot_count()?;
        if id >= count {
            // The caller's index, not the sample's data: the sample stays accepted.
            return Err(Rejection::OutOfRange {
                field: "robot id",
                value: id as u64,
                limit: count as u64,
            });
        }
        let robot = self.sample.payload().robots[id];
        self.settle(validate::robot_truth(&robot, &self.limits))?;
        Ok(robot)
    }

    /// The whole sample, copied out and checked as one (what [`Subscriber::next`] returns).
    pub fn to_checked(&self) -> Result<WorldState, Rejection> {
        let copy = *self.sample.payload();
        self.settle(validate::Validate::validate(&copy, &self.limits))?;
        Ok(copy)
    }

    /// Remembers the first failed check, for the count at drop.
    fn settle(&self, verdict: Result<(), Rejection>) -> Result<(), Rejection> {
        if let Err(rejection) = verdict
            && self.rejection.get().is_none()
        {
            self.rejection.set(Some(rejection));
        }
        verdict
    }
}

impl Drop for WorldStateView<'_> {
    fn drop(&mut self) {
        if let Some(rejection) = self.rejection.get() {
            self.subscriber.accepted -= 1;
            self.subscriber.rejected += 1;
            self.subscriber.last_rejection = Some(rejection);
        }
    }
}

impl core::fmt::Debug for WorldStateView<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        // The raw fields, unchecked: a debug print must not change the sample's count.
        f.debug_struct("WorldStateView")
            .field("tick", &self.tick())
            .field("payload", self.sample.payload())
            .finish()
    }
}

impl Subscriber<WorldState> {
    /// Zero-copy with the checks deferred to the read: the oldest WorldState not yet taken,
    /// lent as a [`WorldStateView`]. It is counted as accepted until one of the view's checks
    /// fails. Use it when the consumer reads a few fields; a consumer that reads every robot
    /// gains nothing over [`Subscriber::next_in_place`], which checks them all up front.
    pub fn next_view(&mut self) -> Result<Option<WorldStateView<'_>>, ReceiveError> {
        let topic = self.topic;
        let Some(sample) = self
            .inner
            .receive()
            .map_err(|source| ReceiveError { topic, source })?
        else {
            return Ok(None);
        };
        self.accepted += 1;
        Ok(Some(WorldStateView {
            sample,
            limits: self.limits,
            rejection: Cell::new(None),
            subscriber: self,
        }))
    }
}
