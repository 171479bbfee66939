//! One robot's decision making: newest estimate → ring neighbours → closure test →
//! switched controller → Control and AgentStatus. [`Agent`] is the process's task
//! (docs/architecture.md, section 3): its [`Task::process`] takes in one cycle's
//! [`AgentInputs`] and runs [`Agent::cycle`], free of I/O and allocation, so tests drive it one
//! cycle at a time on any clock; [`process`] wires it to its ports and runs it on the realtime
//! or the lockstep driver.

pub mod cli;

pub mod object_track;
pub mod process;

use caging_core::{Command, ControlInput, Controller, Kinematics, Mode, ObjectEstimate, Pose};
use caging_runtime::{
    AgentStatus, Control, CycleContext, Estimate, LoopStats, MAX_ROBOTS, OverrunAction,
    ResolvedScenario, Task,
};
use glam::DVec2;
use object_track::{ObjectTrack, Sighting};

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("robot index {robot} is out of range: the scenario has {count} robots")]
    RobotOutOfRange { robot: usize, count: usize },
    #[error("controller configuration rejected")]
    Controller(#[from] caging_core::ConfigError),
}

/// Timing bounds of the agent's judgement, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Staleness {
    /// An estimate whose truth is older than this is not acted on.
    pub estimate_ns: u64,
    /// A teammate whose status is older than this is lost.
    pub heartbeat_ns: u64,
    /// Teammates never heard from count as present for this long after start, so the ring
    /// forms before every agent has published.
    pub startup_grace_ns: u64,
}

/// What one agent knows about one teammate between cycles.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Teammate {
    last_status_ns: u64,
    seen: bool,
    closure_claimed: bool,
    /// Its iceoryx2 node was seen dead, or world-sim counted it lost.
    dead: bool,
    last_pose: Pose,
    pose_seen_ns: u64,
}

/// The outputs of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleOutput {
    pub control: Control,
    pub status: AgentStatus,
    pub mode: Mode,
}

impl CycleOutput {
    /// Before the first cycle.
    pub const NONE: Self = Self {
        control: Control::ZERO,
        status: AgentStatus::ZERO,
        mode: Mode::Approach,
    };
}

/// What the agent's ports took in since the last cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentInputs {
    /// The newest valid estimate for this robot, if one arrived.
    pub estimate: Option<Estimate>,
    /// Per teammate, the newest status that arrived (by stamp).
    pub statuses: [Option<AgentStatus>; MAX_ROBOTS],
    /// An estimate was rejected by validation since the last cycle.
    pub rejected_estimate: bool,
    /// Samples rejected on receipt so far (estimates and statuses), for the status sample.
    pub rejected_samples: u64,
}

impl Default for AgentInputs {
    fn default() -> Self {
        Self {
            estimate: None,
            statuses: [None; MAX_ROBOTS],
            rejected_estimate: false,
            rejected_samples: 0,
        }
    }
}

impl AgentInputs {
    /// Forgets the last cycle's samples (the rejection total stays).
    pub fn clear(&mut self) {
        self.estimate = None;
        self.statuses = [None; MAX_ROBOTS];
        self.rejected_estimate = false;
    }

    /// Keeps `status` if it is its robot's newest so far: what [`Agent::on_status`] would
    /// keep had it been given every one in order.
    pub fn take_status(&mut self, status: &AgentStatus) {
        if let Some(slot) = self.statuses.get_mut(status.robot_id as usize)
            && slot.is_none_or(|kept| status.stamp_ns >= kept.stamp_ns)
        {
            *slot = Some(*status);
        }
    }
}

impl Task for Agent {
    type Input = AgentInputs;
    type Output = CycleOutput;

    /// Takes in the estimate, the teammates' statuses and who is lost, then runs
    /// [`Agent::cycle`] at the cycle's time.
    fn process(&mut self, cx: &CycleContext, input: &AgentInputs, output: &mut CycleOutput) {
        if let Some(estimate) = &input.estimate {
            self.on_estimate(estimate, cx.now_ns);
        }
        for status in input.statuses.iter().flatten() {
            self.on_status(status);
        }
        for k in (0..self.robot_count).filter(|&k| cx.is_lost(k)) {
            self.on_teammate_dead(k);
        }
        let mut loop_stats = cx.loop_stats;
        loop_stats.rejected_samples = input.rejected_samples;
        *output = self.cycle(
            cx.now_ns,
            cx.wake_late_ns,
            cx.overrun,
            input.rejected_estimate,
            loop_stats,
        );
    }
}

pub struct Agent {
    robot: usize,
    robot_count: usize,
    controller: Controller,
    drive: Kinematics,
    staleness: Staleness,
    goal: DVec2,
    goal_tolerance: f64,
    /// `controller.closure`: the tracked Δ, or π (full rotation).
    closure: caging_core::ClosureMode,
    period_ns: u64,
    started_ns: u64,
    last_estimate: Option<Estimate>,
    /// This robot's sightings of the object: held through dropouts, orientation filtered.
    object_track: ObjectTrack,
    teammates: [Teammate; MAX_ROBOTS],
    input: ControlInput,
    control_sequence: u64,
    status_sequence: u64,
    /// Cycles still to hold SafeStop after an overrun under the safe-stop policy.
    safe_stop_hold: u32,
    /// Times this agent noticed it had been stalled (a wake-up gap beyond the heartbeat bound).
    gaps_noticed: u64,
    /// Teammates counted alive last cycle.
    last_alive: [u8; MAX_ROBOTS],
    /// Teammates lost since the team last closed: their bodies stay in the cage until the
    /// living robots have re-closed without them.
    lost: [bool; MAX_ROBOTS],
    lost_since_ns: u64,
    /// Speed limit (m/s): how fast an unseen teammate's pose uncertainty grows.
    max_speed: f64,
    /// Age of a teammate pose (since receipt) the derived margins already cover: one
    /// perception frame and one control period.
    pose_covered_ns: u64,
}

/// Lost bodies are released after this long even if the team never re-closed (re-closing
/// with fewer robots is not always geometrically possible).
pub const LOST_TIMEOUT_NS: u64 = 20_000_000_000;
/// Lost bodies are held at least this long: several heartbeat bounds, so that every
/// teammate's closure claim was made after it, too, had noticed the loss.
pub const LOST_MIN_HOLD_NS: u64 = 300_000_000;

impl Agent {
    pub fn new(resolved: &ResolvedScenario, robot: usize, now_ns: u64) -> Result<Self, AgentError> {
        let count = resolved.robot_count();
        if robot >= count {
            return Err(AgentError::RobotOutOfRange { robot, count });
        }
        let s = &resolved.scenario;
        let kinematics = s.robots.kinematics;
        let controller = Controller::new(
            resolved.controller_config(),
            &resolved.object_polygon(),
            resolved.robot_shape(),
            kinematics,
        )?;
        let ms = |v: f64| (v * 1e6) as u64;
        Ok(Self {
            robot,
            robot_count: count,
            controller,
            drive: kinematics,
            staleness: Staleness {
                estimate_ns: ms(s.agents.estimate_stale_ms),
                heartbeat_ns: ms(s.agents.heartbeat_stale_ms),
                startup_grace_ns: 2_000_000_000,
            },
            goal: resolved.goal(),
            goal_tolerance: resolved.controller_config().goal_tolerance,
            closure: s.controller.closure,
            period_ns: ms(resolved.agent_timing[robot].period_ms),
            started_ns: now_ns,
            last_estimate: None,
            object_track: ObjectTrack::new(
                s.perception.bound_sigma,
                s.controller.object_omega_max_rps,
            ),
            teammates: [Teammate::default(); MAX_ROBOTS],
            input: ControlInput::default(),
            control_sequence: 0,
            status_sequence: 0,
            safe_stop_hold: 0,
            gaps_noticed: 0,
            last_alive: [0; MAX_ROBOTS],
            lost: [false; MAX_ROBOTS],
            lost_since_ns: 0,
            max_speed: s.robots.max_speed_mps,
            pose_covered_ns: ms(1e3 / s.perception.rate_hz + resolved.agent_timing[robot].period_ms),
        })
    }

    pub fn robot(&self) -> usize {
        self.robot
    }

    pub fn gaps_noticed(&self) -> u64 {
        self.gaps_noticed
    }

    /// What the last cycle gave the controller (the object estimate with its Δ, the
    /// teammates and their uncertainties).
    pub fn last_input(&self) -> &ControlInput {
        &self.input
    }

    /// The rate bound (rad/s) Δ is widened with: `controller.object_omega_max_rps`, or twice
    /// the rate this agent surely sees the object turn at, if larger (object_track.rs).
    pub fn object_omega_bound(&self) -> f64 {
        self.object_track.omega_bound()
    }

    /// Does the agent still hold teammate `k`'s body in the cage as a lost (static) member?
    pub fn holds_lost_body(&self, k: usize) -> bool {
        self.lost.get(k).copied().unwrap_or(false)
    }

    /// A new valid estimate for this robot arrived.
    pub fn on_estimate(&mut self, estimate: &Estimate, now_ns: u64) {
        if estimate.robot_id as usize != self.robot {
            return;
        }
        for k in 0..self.robot_count {
            if estimate.teammate_valid[k] == 1 {
                let p = estimate.teammates[k];
                self.teammates[k].last_pose = Pose::new(p.position(), p.theta);
                self.teammates[k].pose_seen_ns = now_ns;
            }
        }
        if estimate.object_valid == 1 {
            self.object_track.push(Sighting {
                position: estimate.object_pose.position(),
                theta: estimate.object_pose.theta,
                theta_bound: estimate.object_theta_bound,
                truth_ns: estimate.truth_stamp_ns,
                received_ns: now_ns,
            });
        }
        self.last_estimate = Some(*estimate);
    }

    /// A teammate's status arrived (our own is ignored).
    pub fn on_status(&mut self, status: &AgentStatus) {
        let k = status.robot_id as usize;
        if k == self.robot || k >= self.robot_count {
            return;
        }
        let t = &mut self.teammates[k];
        // Stamps from another process's clock reading are monotonic too; keep the newest.
        if status.stamp_ns >= t.last_status_ns {
            t.last_status_ns = status.stamp_ns;
            t.seen = true;
            t.closure_claimed = status.closure_claimed == 1;
        }
    }

    /// Teammate `k` is dead: the dead-node scan saw its node dead (or gone after being
    /// alive), or, in lockstep, world-sim counted it lost.
    pub fn on_teammate_dead(&mut self, k: usize) {
        if k < self.robot_count && k != self.robot {
            self.teammates[k].dead = true;
        }
    }

    fn teammate_alive(&self, k: usize, now_ns: u64) -> bool {
        let t = &self.teammates[k];
        if t.dead {
            return false;
        }
        if !t.seen {
            return now_ns.saturating_sub(self.started_ns) < self.staleness.startup_grace_ns;
        }
        now_ns.saturating_sub(t.last_status_ns) <= self.staleness.heartbeat_ns
    }

    /// One cycle: decide from what is known now. `wake_late_ns` is how late this cycle woke
    /// (a gap far beyond the period means this process was stalled); `overrun` is the loop's
    /// verdict on the previous cycle; `rejected_this_cycle` says an estimate was rejected by
    /// validation since the last cycle.
    pub fn cycle(
        &mut self,
        now_ns: u64,
        wake_late_ns: u64,
        overrun: OverrunAction,
        rejected_this_cycle: bool,
        loop_stats: LoopStats,
    ) -> CycleOutput {
        if overrun == OverrunAction::SafeStop {
            self.safe_stop_hold = 2;
        }
        let stalled = wake_late_ns > self.staleness.heartbeat_ns;
        if stalled {
            // Our teammates dropped us while we were stopped; take one safe cycle, then
            // re-enter through Enclose/Approach from fresh estimates.
            self.gaps_noticed += 1;
        }

        if rejected_this_cycle {
            // What came before a rejected estimate is suspect too.
            self.object_track.clear();
        }
        let estimate = self.last_estimate;
        let pose_bound = self.staleness.heartbeat_ns.max(self.staleness.estimate_ns);
        // A frame that missed the object leaves the last sighting in use, as a teammate's pose
        // is kept through its dropouts; its age widens Δ.
        let object = self
            .object_track
            .view(now_ns, self.period_ns)
            .filter(|v| now_ns.saturating_sub(v.received_ns) <= pose_bound);
        let fresh = object.is_some()
            && estimate.is_some_and(|e| {
                now_ns.saturating_sub(e.truth_stamp_ns) <= self.staleness.estimate_ns
                    && e.own_valid == 1
            });
        let inputs_valid = fresh && !rejected_this_cycle && !stalled && self.safe_stop_hold == 0;
        self.safe_stop_hold = self.safe_stop_hold.saturating_sub(1);

        let mut alive_view = [0u8; MAX_ROBOTS];
        let mut input = self.input;
        input.own_index = self.robot;
        input.inputs_valid = inputs_valid;
        let mut team_closed = true;
        if let Some(e) = estimate {
            input.own = Pose::new(e.own_pose.position(), e.own_pose.theta);
        }
        if let Some(view) = object {
            // Δ covers the filtered orientation's error bound plus how far the object can turn
            // from the sightings' truth to the end of this cycle's command (paper section 3.3:
            // Δ = ω_max·ΔT), at the rate bound the track keeps (object_track.rs).
            input.object = ObjectEstimate {
                position: view.position,
                theta: view.theta,
                delta: self.closure.delta(view.delta),
            };
            input.object_at_goal = (view.position - self.goal).length() <= self.goal_tolerance;
        }
        #[allow(clippy::needless_range_loop)] // k indexes four parallel arrays
        for k in 0..self.robot_count {
            let alive = if k == self.robot {
                true
            } else {
                let t = &self.teammates[k];
                // A pose never seen, or not seen for longer than a heartbeat, is unusable.
                let pose_fresh =
                    t.pose_seen_ns != 0 && now_ns.saturating_sub(t.pose_seen_ns) <= pose_bound;
                self.teammate_alive(k, now_ns) && pose_fresh
            };
            if alive {
                alive_view[k] = 1;
                if k != self.robot {
                    team_closed &= self.teammates[k].closure_claimed;
                }
            }
            input.valid[k] = alive;
            input.claims[k] = alive && k != self.robot && self.teammates[k].closure_claimed;
            // Unseen this frame (a dropout): predicted where last seen, uncertain by how far it
            // could have gone since.
            input.pose_uncertainty[k] = if k == self.robot {
                0.0
            } else {
                let unseen_ns = now_ns
                    .saturating_sub(self.teammates[k].pose_seen_ns)
                    .saturating_sub(self.pose_covered_ns);
                self.max_speed * unseen_ns as f64 / 1e9
            };
            input.teammates[k] = if k == self.robot {
                input.own
            } else {
                self.teammates[k].last_pose
            };
        }
        // A teammate lost this cycle leaves its body in the cage (world-sim stops a dead robot;
        // vision still sees it): it stays a static member of the virtual ring until the living
        // robots have re-closed without it. A teammate back alive is a member again.
        for (k, (lost, (&now, &before))) in self
            .lost
            .iter_mut()
            .zip(alive_view.iter().zip(&self.last_alive))
            .enumerate()
        {
            if now == 1 {
                *lost = false;
            } else if before == 1 && k != self.robot {
                *lost = true;
                self.lost_since_ns = now_ns;
            }
        }
        let any_lost = self.lost.iter().any(|&l| l);
        let held_ns = now_ns.saturating_sub(self.lost_since_ns);
        // Closure claims older than the loss say nothing about the new ring: hold the lost
        // bodies (and the goal term) long enough for every teammate to have re-tested.
        if any_lost && held_ns <= LOST_MIN_HOLD_NS {
            team_closed = false;
        }
        input.team_closed = team_closed;
        let recaged = team_closed && self.controller.mode().claims_closure();
        if any_lost && (recaged || held_ns > LOST_TIMEOUT_NS) {
            self.lost = [false; MAX_ROBOTS];
        }
        for ((out, &lost), t) in input.lost.iter_mut().zip(&self.lost).zip(&self.teammates) {
            // A body no longer seen (removed from the world) holds nothing.
            *out = lost && now_ns.saturating_sub(t.pose_seen_ns) <= pose_bound;
        }
        self.last_alive = alive_view;
        self.input = input;

        let out = self.controller.step(&self.input);
        let (vx, vy, omega) = match out.command {
            Command::Velocity(v) => (v.x, v.y, 0.0),
            Command::Unicycle { v, omega } => (v, 0.0, omega),
        };
        let (estimate_sequence, truth_stamp_ns, truth_tick) =
            estimate.map_or((0, 0, 0), |e| (e.sequence, e.truth_stamp_ns, e.truth_tick));
        let control = Control {
            sequence: self.control_sequence,
            estimate_sequence,
            truth_stamp_ns,
            truth_tick,
            publish_stamp_ns: now_ns,
            robot_id: self.robot as u32,
            mode: out.mode as u8,
            drive: self.drive as u8,
            _reserved: [0; 2],
            command: caging_runtime::Twist2 { vx, vy, omega },
        };
        self.control_sequence += 1;
        let (left, right) = out
            .neighbours
            .map_or((-1, -1), |(l, r)| (l as i32, r as i32));
        let finite_or = |v: f64, fallback: f64| if v.is_finite() { v } else { fallback };
        let status = AgentStatus {
            sequence: self.status_sequence,
            stamp_ns: now_ns,
            estimate_sequence,
            truth_tick,
            robot_id: self.robot as u32,
            mode: out.mode as u8,
            closure_claimed: u8::from(out.mode.claims_closure() && out.closure.closed),
            inputs_valid: u8::from(inputs_valid),
            _reserved: 0,
            left_neighbour: left,
            right_neighbour: right,
            margin_left: finite_or(out.closure.margin_left, 0.0).clamp(-1e4, 1e4),
            margin_right: finite_or(out.closure.margin_right, 0.0).clamp(-1e4, 1e4),
            winding_margin: finite_or(out.closure.winding_margin, 0.0).clamp(-1e4, 1e4),
            loop_stats,
            alive_view,
        };
        self.status_sequence += 1;
        CycleOutput {
            control,
            status,
            mode: out.mode,
        }
    }
}
