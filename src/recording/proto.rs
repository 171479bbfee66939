//! The high-rate channels' messages, in protobuf: `/world_state`, `/estimate/robot-<i>`,
//! `/control/robot-<i>`, `/status/robot-<i>` and `/launcher/look`. Each type derives the SDK's
//! `Encode` (its schema comes from the type) and reads back with [`super::wire`]; it converts
//! from the sample it records and back, bit for bit (`caging report` replays the file).
//!
//! The conversions take the samples apart field by field, without `..`: a field added to a
//! sample does not compile until it is recorded. The `MAX_ROBOTS` arrays are written up to
//! their last used slot, as the JSON recording did, and padding is not written.

use caging_runtime as rt;
use caging_runtime::MAX_ROBOTS;

use super::wire::{WireError, enumeration, message};
use crate::observation::Look;

message! {
    /// A planar pose: metres, radians.
    pub struct Pose2 {
        x: f64,
        y: f64,
        theta: f64,
    }
}

message! {
    /// A planar velocity: m/s, rad/s.
    pub struct Twist2 {
        vx: f64,
        vy: f64,
        omega: f64,
    }
}

message! {
    /// Ground truth for one robot.
    pub struct RobotTruth {
        pose: Pose2,
        twist: Twist2,
        alive: u8,
        present: u8,
    }
}

message! {
    /// The simulator's ground truth at one physics step.
    pub struct WorldState {
        tick: u64,
        sim_time_ns: u64,
        truth_stamp_ns: u64,
        object_pose: Pose2,
        object_twist: Twist2,
        robot_count: u32,
        object_at_goal: u8,
        robots: Vec<RobotTruth>,
    }
}

message! {
    /// What one robot believes, from cooperative perception.
    pub struct Estimate {
        sequence: u64,
        truth_tick: u64,
        truth_stamp_ns: u64,
        publish_stamp_ns: u64,
        robot_id: u32,
        robot_count: u32,
        own_pose: Pose2,
        object_pose: Pose2,
        object_theta_bound: f64,
        own_valid: u8,
        object_valid: u8,
        teammates: Vec<Pose2>,
        teammate_valid: Vec<u8>,
    }
}

message! {
    /// One robot's velocity command.
    pub struct Control {
        sequence: u64,
        estimate_sequence: u64,
        truth_stamp_ns: u64,
        truth_tick: u64,
        publish_stamp_ns: u64,
        robot_id: u32,
        mode: u8,
        drive: u8,
        command: Twist2,
    }
}

message! {
    /// An agent's loop statistics.
    pub struct LoopStats {
        cycles: u64,
        overruns: u64,
        compute_ns_last: u64,
        compute_ns_max: u64,
        wake_late_ns_last: u64,
        wake_late_ns_max: u64,
        rejected_samples: u64,
    }
}

message! {
    /// An agent's mode, ring view, closure claim and loop statistics.
    pub struct AgentStatus {
        sequence: u64,
        stamp_ns: u64,
        estimate_sequence: u64,
        truth_tick: u64,
        robot_id: u32,
        mode: u8,
        closure_claimed: u8,
        inputs_valid: u8,
        left_neighbour: i32,
        right_neighbour: i32,
        margin_left: f64,
        margin_right: f64,
        winding_margin: f64,
        loop_stats: LoopStats,
        alive_view: Vec<u8>,
        /// The mode's name, for readers of the file; not read back (`mode` is the sample's).
        mode_name: String,
    }
}

enumeration! {
    /// Which of the launcher's looks a [`LauncherLook`] is.
    pub enum LookKind { Begin, FaultInjected, End, }
}

message! {
    /// What the launcher did or saw outside the samples, at `now_ns` on the run's clock.
    pub struct LauncherLook {
        now_ns: u64,
        kind: LookKind,
        /// `Begin`: when the look began.
        begin_now_ns: u64,
        /// `FaultInjected`: the fault's number in `faults.json` and its target.
        fault: u64,
        target: String,
        /// `FaultInjected`, `End`: `running[i]`, agent i's process runs.
        running: Vec<bool>,
    }
}

/// `array[..k]`, `k` one past the last element that is not the default.
fn used<T: Default + PartialEq>(array: &[T]) -> &[T] {
    let unused = T::default();
    let k = array
        .iter()
        .rposition(|e| *e != unused)
        .map_or(0, |k| k + 1);
    &array[..k]
}

/// `values` in an array of `MAX_ROBOTS`, the rest default.
fn array<T: Default + Copy, U>(
    field: &'static str,
    values: Vec<U>,
    convert: impl Fn(U) -> T,
) -> Result<[T; MAX_ROBOTS], WireError> {
    if values.len() > MAX_ROBOTS {
        return Err(WireError::TooLong {
            field,
            len: values.len(),
            max: MAX_ROBOTS,
        });
    }
    let mut out = [T::default(); MAX_ROBOTS];
    for (slot, value) in out.iter_mut().zip(values) {
        *slot = convert(value);
    }
    Ok(out)
}

impl From<&rt::Pose2> for Pose2 {
    fn from(&rt::Pose2 { x, y, theta }: &rt::Pose2) -> Self {
        Self { x, y, theta }
    }
}

impl From<Pose2> for rt::Pose2 {
    fn from(Pose2 { x, y, theta }: Pose2) -> Self {
        Self { x, y, theta }
    }
}

impl From<&rt::Twist2> for Twist2 {
    fn from(&rt::Twist2 { vx, vy, omega }: &rt::Twist2) -> Self {
        Self { vx, vy, omega }
    }
}

impl From<Twist2> for rt::Twist2 {
    fn from(Twist2 { vx, vy, omega }: Twist2) -> Self {
        Self { vx, vy, omega }
    }
}

impl From<&rt::RobotTruth> for RobotTruth {
    fn from(r: &rt::RobotTruth) -> Self {
        let rt::RobotTruth {
            pose,
            twist,
            alive,
            present,
            _reserved: _,
        } = r;
        Self {
            pose: pose.into(),
            twist: twist.into(),
            alive: *alive,
            present: *present,
        }
    }
}

impl From<RobotTruth> for rt::RobotTruth {
    fn from(r: RobotTruth) -> Self {
        let RobotTruth {
            pose,
            twist,
            alive,
            present,
        } = r;
        Self {
            pose: pose.into(),
            twist: twist.into(),
            alive,
            present,
            _reserved: [0; 6],
        }
    }
}

impl From<&rt::WorldState> for WorldState {
    fn from(w: &rt::WorldState) -> Self {
        let rt::WorldState {
            tick,
            sim_time_ns,
            truth_stamp_ns,
            object_pose,
            object_twist,
            robot_count,
            object_at_goal,
            _reserved: _,
            robots,
        } = w;
        Self {
            tick: *tick,
            sim_time_ns: *sim_time_ns,
            truth_stamp_ns: *truth_stamp_ns,
            object_pose: object_pose.into(),
            object_twist: object_twist.into(),
            robot_count: *robot_count,
            object_at_goal: *object_at_goal,
            robots: used(robots).iter().map(RobotTruth::from).collect(),
        }
    }
}

impl TryFrom<WorldState> for rt::WorldState {
    type Error = WireError;

    fn try_from(w: WorldState) -> Result<Self, WireError> {
        let WorldState {
            tick,
            sim_time_ns,
            truth_stamp_ns,
            object_pose,
            object_twist,
            robot_count,
            object_at_goal,
            robots,
        } = w;
        Ok(Self {
            tick,
            sim_time_ns,
            truth_stamp_ns,
            object_pose: object_pose.into(),
            object_twist: object_twist.into(),
            robot_count,
            object_at_goal,
            _reserved: [0; 3],
            robots: array("robots", robots, rt::RobotTruth::from)?,
        })
    }
}

impl From<&rt::Estimate> for Estimate {
    fn from(e: &rt::Estimate) -> Self {
        let rt::Estimate {
            sequence,
            truth_tick,
            truth_stamp_ns,
            publish_stamp_ns,
            robot_id,
            robot_count,
            own_pose,
            object_pose,
            object_theta_bound,
            own_valid,
            object_valid,
            _reserved: _,
            teammates,
            teammate_valid,
        } = e;
        Self {
            sequence: *sequence,
            truth_tick: *truth_tick,
            truth_stamp_ns: *truth_stamp_ns,
            publish_stamp_ns: *publish_stamp_ns,
            robot_id: *robot_id,
            robot_count: *robot_count,
            own_pose: own_pose.into(),
            object_pose: object_pose.into(),
            object_theta_bound: *object_theta_bound,
            own_valid: *own_valid,
            object_valid: *object_valid,
            teammates: used(teammates).iter().map(Pose2::from).collect(),
            teammate_valid: used(teammate_valid).to_vec(),
        }
    }
}

impl TryFrom<Estimate> for rt::Estimate {
    type Error = WireError;

    fn try_from(e: Estimate) -> Result<Self, WireError> {
        let Estimate {
            sequence,
            truth_tick,
            truth_stamp_ns,
            publish_stamp_ns,
            robot_id,
            robot_count,
            own_pose,
            object_pose,
            object_theta_bound,
            own_valid,
            object_valid,
            teammates,
            teammate_valid,
        } = e;
        Ok(Self {
            sequence,
            truth_tick,
            truth_stamp_ns,
            publish_stamp_ns,
            robot_id,
            robot_count,
            own_pose: own_pose.into(),
            object_pose: object_pose.into(),
            object_theta_bound,
            own_valid,
            object_valid,
            _reserved: [0; 6],
            teammates: array("teammates", teammates, rt::Pose2::from)?,
            teammate_valid: array("teammate_valid", teammate_valid, |v| v)?,
        })
    }
}

impl From<&rt::Control> for Control {
    fn from(c: &rt::Control) -> Self {
        let rt::Control {
            sequence,
            estimate_sequence,
            truth_stamp_ns,
            truth_tick,
            publish_stamp_ns,
            robot_id,
            mode,
            drive,
            _reserved: _,
            command,
        } = c;
        Self {
            sequence: *sequence,
            estimate_sequence: *estimate_sequence,
            truth_stamp_ns: *truth_stamp_ns,
            truth_tick: *truth_tick,
            publish_stamp_ns: *publish_stamp_ns,
            robot_id: *robot_id,
            mode: *mode,
            drive: *drive,
            command: command.into(),
        }
    }
}

impl From<Control> for rt::Control {
    fn from(c: Control) -> Self {
        let Control {
            sequence,
            estimate_sequence,
            truth_stamp_ns,
            truth_tick,
            publish_stamp_ns,
            robot_id,
            mode,
            drive,
            command,
        } = c;
        Self {
            sequence,
            estimate_sequence,
            truth_stamp_ns,
            truth_tick,
            publish_stamp_ns,
            robot_id,
            mode,
            drive,
            _reserved: [0; 2],
            command: command.into(),
        }
    }
}

impl From<&rt::LoopStats> for LoopStats {
    fn from(s: &rt::LoopStats) -> Self {
        let &rt::LoopStats {
            cycles,
            overruns,
            compute_ns_last,
            compute_ns_max,
            wake_late_ns_last,
            wake_late_ns_max,
            rejected_samples,
        } = s;
        Self {
            cycles,
            overruns,
            compute_ns_last,
            compute_ns_max,
            wake_late_ns_last,
            wake_late_ns_max,
            rejected_samples,
        }
    }
}

impl From<LoopStats> for rt::LoopStats {
    fn from(s: LoopStats) -> Self {
        let LoopStats {
            cycles,
            overruns,
            compute_ns_last,
            compute_ns_max,
            wake_late_ns_last,
            wake_late_ns_max,
            rejected_samples,
        } = s;
        Self {
            cycles,
            overruns,
            compute_ns_last,
            compute_ns_max,
            wake_late_ns_last,
            wake_late_ns_max,
            rejected_samples,
        }
    }
}

impl From<&rt::AgentStatus> for AgentStatus {
    fn from(s: &rt::AgentStatus) -> Self {
        let rt::AgentStatus {
            sequence,
            stamp_ns,
            estimate_sequence,
            truth_tick,
            robot_id,
            mode,
            closure_claimed,
            inputs_valid,
            _reserved: _,
            left_neighbour,
            right_neighbour,
            margin_left,
            margin_right,
            winding_margin,
            loop_stats,
            alive_view,
        } = s;
        Self {
            sequence: *sequence,
            stamp_ns: *stamp_ns,
            estimate_sequence: *estimate_sequence,
            truth_tick: *truth_tick,
            robot_id: *robot_id,
            mode: *mode,
            closure_claimed: *closure_claimed,
            inputs_valid: *inputs_valid,
            left_neighbour: *left_neighbour,
            right_neighbour: *right_neighbour,
            margin_left: *margin_left,
            margin_right: *margin_right,
            winding_margin: *winding_margin,
            loop_stats: loop_stats.into(),
            alive_view: used(alive_view).to_vec(),
            mode_name: caging_core::Mode::from_u8(*mode)
                .map_or("unknown", |m| m.as_str())
                .to_string(),
        }
    }
}

impl TryFrom<AgentStatus> for rt::AgentStatus {
    type Error = WireError;

    fn try_from(s: AgentStatus) -> Result<Self, WireError> {
        let AgentStatus {
            sequence,
            stamp_ns,
            estimate_sequence,
            truth_tick,
            robot_id,
            mode,
            closure_claimed,
            inputs_valid,
            left_neighbour,
            right_neighbour,
            margin_left,
            margin_right,
            winding_margin,
            loop_stats,
            alive_view,
            mode_name: _,
        } = s;
        Ok(Self {
            sequence,
            stamp_ns,
            estimate_sequence,
            truth_tick,
            robot_id,
            mode,
            closure_claimed,
            inputs_valid,
            _reserved: 0,
            left_neighbour,
            right_neighbour,
            margin_left,
            margin_right,
            winding_margin,
            loop_stats: loop_stats.into(),
            alive_view: array("alive_view", alive_view, |v| v)?,
        })
    }
}

impl LauncherLook {
    pub fn new(now_ns: u64, look: &Look) -> Self {
        let base = Self {
            now_ns,
            ..Self::default()
        };
        match look {
            &Look::Begin { now_ns } => Self {
                kind: LookKind::Begin,
                begin_now_ns: now_ns,
                ..base
            },
            Look::FaultInjected {
                fault,
                target,
                running,
            } => Self {
                kind: LookKind::FaultInjected,
                fault: *fault as u64,
                target: target.clone(),
                running: running.clone(),
                ..base
            },
            Look::End { running } => Self {
                kind: LookKind::End,
                running: running.clone(),
                ..base
            },
        }
    }

    /// The look's time on the run's clock and the look.
    pub fn into_look(self) -> Result<(u64, Look), WireError> {
        let look = match self.kind {
            LookKind::Begin => Look::Begin {
                now_ns: self.begin_now_ns,
            },
            LookKind::FaultInjected => Look::FaultInjected {
                fault: usize::try_from(self.fault).map_err(|_| WireError::OutOfRange {
                    value: self.fault,
                    what: "usize",
                })?,
                target: self.target,
                running: self.running,
            },
            LookKind::End => Look::End {
                running: self.running,
            },
        };
        Ok((self.now_ns, look))
    }
}
