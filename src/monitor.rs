//! The launcher's analysis of a run: the truth monitor, closure statistics, the trace, fault
//! detection and re-caging, and the report built from them.
//!
//! It is a pure function of what the launcher observed: [`Monitor::observe`] takes the run's
//! [`Observation`]s in order, in "looks" (a look's beginning, the faults injected, the world
//! states, statuses and controls received, the look's end). A live run feeds it from its
//! subscribers; `caging report` feeds it the same observations from the run's recording, so
//! both give the same report.

use caging_core::se2::Se2Verdict;
use caging_core::truth::in_contact;
use caging_core::{CageGeometry, ConvexPolygon, Mode, ObjectEstimate, Pose};
use caging_runtime::rt_loop::percentiles_us;
use caging_runtime::scenario::DeadRobotPolicy;
use caging_runtime::stats::{AgentStats, WorldSimStats};
use caging_runtime::{AgentStatus, Control, ResolvedScenario, WorldState};
use glam::DVec2;

use crate::exit_code;
use crate::faults::{FaultKind, FaultSpec};
use crate::observation::{Look, Observation, RunEnd};
use crate::outcome::WidestPair;
use se2_worker::{Se2Due, Se2Worker};

use crate::report::{
    AgentEntry, AssumptionBreaches, ClosureStats, FaultRecord, LatencyStats, Opening, Outcome,
    Report, RunMode, Se2Resolution, TraceRobot, TraceRow,
};

/// Truth is monitored, and the trace written, on every this-many-th physics tick at most
/// (100 Hz at the default 1 kHz world).
pub const TRACE_HZ: f64 = 100.0;

/// Orientation slices of the SE(2) truth check (2° each); its margin ε = 2ρ·sin(w/4) is in
/// the report.
pub const SE2_SLICES: usize = caging_core::se2::DEFAULT_SLICES;

/// The SE(2) check runs on every this-many-th monitored tick (100 ms of simulated time at the
/// default 1 kHz physics and 10-tick monitor): one check costs up to a few hundred times the
/// translation check when the object can spin in its cage, and the fractions it feeds move
/// slowly. Chosen by tick index, so `caging report` replays the same ticks.
pub const SE2_EVERY_MONITORED: u64 = 10;

/// Times kept of the first few events of a kind (violations, breaches).
const FIRST_TIMES_KEPT: usize = 20;

pub fn monitor_every(resolved: &ResolvedScenario) -> u64 {
    ((resolved.scenario.world.rate_hz / TRACE_HZ).round() as u64).max(1)
}

pub fn robot_index(name: &str) -> Option<usize> {
    name.strip_prefix("robot-").and_then(|i| i.parse().ok())
}

/// Per fault, what the monitor learns as the run goes.
struct FaultState {
    spec: FaultSpec,
    injected_ns: Option<u64>,
    observers: Vec<usize>,
    detected_ns: Vec<Option<u64>>,
    recaged_ns: Option<u64>,
    caged_throughout: bool,
    object_at_injection: Option<DVec2>,
    max_moved: f64,
    truth_recaged: bool,
}

/// World-frame footprints of every robot body present, for the truth monitor.
fn footprints(world: &WorldState, outline: &[DVec2]) -> Vec<Vec<DVec2>> {
    world
        .robots()
        .iter()
        .filter(|r| r.present == 1)
        .map(|r| {
            let rot = DVec2::from_angle(r.pose.theta);
            outline
                .iter()
                .map(|v| r.pose.position() + rot.rotate(*v))
                .collect()
        })
        .collect()
}

pub struct Monitor {
    n: usize,
    lockstep: bool,
    remove_dead: bool,
    object: ConvexPolygon,
    outline: Vec<DVec2>,
    /// The agents' pair test, for the true G of an opening's widest pair (None: the shapes
    /// were refused, which scenario validation rules out).
    pair_geometry: Option<CageGeometry>,
    goal: DVec2,
    monitor_every: u64,
    statuses: Vec<Option<AgentStatus>>,
    latency: hdrhistogram::Histogram<u64>,
    trace: Vec<TraceRow>,
    closure: ClosureStats,
    claimed_ticks: u64,
    caged_ticks: u64,
    se2_every: u64,
    se2_checked_ticks: u64,
    se2_caged_ticks: u64,
    ticks_since_first: u64,
    caged_since_first: u64,
    se2_checked_since_first: u64,
    se2_caged_since_first: u64,
    /// Realtime only: the SE(2) checks run here, off the launcher's turn.
    se2_worker: Option<Se2Worker>,
    se2_skipped_ticks: u64,
    /// Orientation slices the SE(2) checks built, in all (their cost).
    se2_slices_built: u64,
    /// |ω| of the object against the agents' assumed bound, on every world state observed.
    breaches: AssumptionBreaches,
    last_omega_tick: Option<u64>,
    unexcused_uncaged: u64,
    uncaged_since_s: Option<f64>,
    /// The current unexcused uncaged stretch has its opening noted.
    opening_noted: bool,
    latest_world: Option<WorldState>,
    time_to_goal: Option<f64>,
    faults: Vec<FaultState>,
    /// This look's state: its time and the monitored world states received.
    now_ns: u64,
    worlds: Vec<WorldState>,
}

impl Monitor {
    /// Runs the SE(2) check on every `every`-th monitored tick instead of
    /// [`SE2_EVERY_MONITORED`] (1: every tick).
    pub fn with_se2_every(mut self, every: u64) -> Self {
        self.se2_every = every.max(1);
        self.closure.se2_resolution.every_monitored_ticks = self.se2_every;
        self
    }

    /// Runs the SE(2) checks on a worker thread in a live realtime run: the launcher's turn
    /// never waits for one, and a check the worker is too far behind to start is skipped and
    /// counted (`se2_skipped_ticks`). Lockstep keeps checking inline, and so does a monitor
    /// without it (`caging report`): every due tick, deterministically.
    pub fn with_se2_worker(self) -> Self {
        self.with_se2_worker_queue(se2_worker::QUEUE)
    }

    /// [`Self::with_se2_worker`] with `queue` checks waiting at most.
    fn with_se2_worker_queue(mut self, queue: usize) -> Self {
        if self.lockstep {
            return self;
        }
        let object = self.object.clone();
        let worker = Se2Worker::with_check(queue, move |pose, bodies| {
            caging_core::se2::object_caged_se2_footprints(&object, pose, bodies, SE2_SLICES)
        });
        match worker {
            Ok(worker) => self.se2_worker = Some(worker),
            Err(e) => tracing::warn!("cannot start the SE(2) check thread, checking inline: {e}"),
        }
        self
    }

    pub fn new(resolved: &ResolvedScenario, faults: &[FaultSpec], mode: RunMode) -> Self {
        let n = resolved.robot_count();
        let monitor_every = monitor_every(resolved);
        // The bodies as they are: a body pressed into the object is shrunk by its own depth
        // (`in_contact`), every other is exact, so the verdict is neither optimistic nor
        // biased against the team (a blanket 3 mm erosion, scaled about the centroid, took
        // 2 × 4.3 mm off a pair's overlap on 0.184 × 0.129 m rectangles and counted held cages
        // as open: campaign seed 2031 trial 24).
        let outline = resolved
            .robot_footprint_vertices
            .iter()
            .map(|v| DVec2::new(v[0], v[1]))
            .collect();
        Self {
            n,
            lockstep: mode == RunMode::Lockstep,
            remove_dead: resolved.scenario.world.dead_robot == DeadRobotPolicy::Remove,
            object: resolved.object_polygon(),
            outline,
            pair_geometry: CageGeometry::new(&resolved.object_polygon(), resolved.robot_shape())
                .ok(),
            goal: resolved.goal(),
            monitor_every,
            statuses: vec![None; n],
            latency: hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3)
                .expect("static histogram bounds are valid"),
            trace: Vec::new(),
            closure: ClosureStats {
                monitor_every_ticks: monitor_every,
                se2_resolution: Se2Resolution::new(
                    SE2_SLICES,
                    resolved.object_polygon().circumradius(),
                    SE2_EVERY_MONITORED,
                ),
                ..ClosureStats::default()
            },
            claimed_ticks: 0,
            caged_ticks: 0,
            se2_every: SE2_EVERY_MONITORED,
            se2_checked_ticks: 0,
            se2_caged_ticks: 0,
            ticks_since_first: 0,
            caged_since_first: 0,
            se2_checked_since_first: 0,
            se2_caged_since_first: 0,
            se2_worker: None,
            se2_skipped_ticks: 0,
            se2_slices_built: 0,
            breaches: AssumptionBreaches {
                omega_max_rps: resolved.scenario.controller.object_omega_max_rps,
                ..AssumptionBreaches::default()
            },
            last_omega_tick: None,
            unexcused_uncaged: 0,
            uncaged_since_s: None,
            opening_noted: false,
            latest_world: None,
            time_to_goal: None,
            faults: faults
                .iter()
                .map(|f| FaultState {
                    spec: f.clone(),
                    injected_ns: None,
                    observers: Vec::new(),
                    detected_ns: Vec::new(),
                    recaged_ns: None,
                    caged_throughout: true,
                    object_at_injection: None,
                    max_moved: 0.0,
                    truth_recaged: false,
                })
                .collect(),
            now_ns: 0,
            worlds: Vec::new(),
        }
    }

    pub fn statuses(&self) -> &[Option<AgentStatus>] {
        &self.statuses
    }

    pub fn latest_world(&self) -> Option<WorldState> {
        self.latest_world
    }

    pub fn trace(&self) -> &[TraceRow] {
        &self.trace
    }

    /// Is the world state of this tick one the monitor checks?
    pub fn monitors(&self, tick: u64) -> bool {
        tick.is_multiple_of(self.monitor_every)
    }

    /// The sim time since which the object has been uncaged after first closure, if it is.
    pub fn uncaged_since_s(&self) -> Option<f64> {
        self.uncaged_since_s
    }

    /// The sim time (s) at which the object reached the goal, once it has.
    pub fn goal_reached(&self) -> Option<f64> {
        self.time_to_goal
    }

    /// Have the observers of every fault on `target` shown it?
    pub fn all_detected(&self, target: &str) -> bool {
        self.faults
            .iter()
            .filter(|f| f.spec.target == target)
            .all(|f| f.detected_ns.iter().all(|d| d.is_some()))
    }

    /// Takes the next observation of the run.
    pub fn observe(&mut self, observation: &Observation) {
        match observation {
            Observation::Look { look, .. } => match look {
                Look::Begin { now_ns } => self.begin_look(*now_ns),
                Look::FaultInjected { fault, running, .. } => self.fault_injected(*fault, running),
                Look::End { running } => self.end_look(running),
            },
            Observation::World(w) => self.world(w),
            Observation::Status(s) => self.status(s),
            Observation::Control(c) => self.control(c),
            // The report follows: every queued SE(2) check is waited for.
            Observation::End { .. } => self.finish_se2(),
            // Estimates are the agents' view, not truth.
            Observation::Estimate(_) => {}
        }
    }

    fn begin_look(&mut self, now_ns: u64) {
        self.now_ns = now_ns;
        self.worlds.clear();
    }

    /// Fault `k` was injected now: its observers are the victim's running ring neighbours as
    /// their statuses last said (or every running agent). `running[i]`: agent i runs.
    fn fault_injected(&mut self, k: usize, running: &[bool]) {
        let statuses = &self.statuses;
        let n = self.n;
        let latest = self.latest_world;
        let runs = |i: usize| running.get(i).copied().unwrap_or(false);
        let Some(state) = self.faults.get_mut(k) else {
            return;
        };
        state.injected_ns = Some(self.now_ns);
        state.object_at_injection = latest.map(|w| w.object_pose.position());
        state.observers = match robot_index(&state.spec.target) {
            Some(victim) if state.spec.kind != FaultKind::Corrupt => {
                let neighbours: Vec<usize> = statuses
                    .iter()
                    .flatten()
                    .filter(|s| {
                        s.left_neighbour == victim as i32 || s.right_neighbour == victim as i32
                    })
                    .map(|s| s.robot_id as usize)
                    // A dead teammate's last status still names its old neighbours.
                    .filter(|&i| i != victim && runs(i))
                    .collect();
                if neighbours.is_empty() {
                    (0..n).filter(|&i| i != victim && runs(i)).collect()
                } else {
                    neighbours
                }
            }
            Some(victim) => vec![victim],
            None => (0..n).collect(),
        };
        state.detected_ns = vec![None; state.observers.len()];
    }

    fn world(&mut self, w: &WorldState) {
        self.check_omega(w);
        if self.monitors(w.tick) {
            self.worlds.push(*w);
        }
        self.latest_world = Some(*w);
    }

    /// The rotation assumption of the agents' orientation interval: the object's true |ω|
    /// stays within `object_omega_max_rps`. Each physics tick counts once.
    fn check_omega(&mut self, w: &WorldState) {
        if self.last_omega_tick.is_some_and(|t| w.tick <= t) {
            return;
        }
        self.last_omega_tick = Some(w.tick);
        let omega = w.object_twist.omega.abs();
        if !omega.is_finite() {
            return;
        }
        let b = &mut self.breaches;
        b.max_abs_omega_rps = b.max_abs_omega_rps.max(omega);
        if omega > b.omega_max_rps {
            b.ticks += 1;
            if b.first_times_s.len() < FIRST_TIMES_KEPT {
                b.first_times_s.push(w.sim_time_ns as f64 / 1e9);
            }
        }
    }

    fn status(&mut self, s: &AgentStatus) {
        let i = s.robot_id as usize;
        if i >= self.n {
            return;
        }
        if self.statuses[i].is_none_or(|old| old.stamp_ns <= s.stamp_ns) {
            self.statuses[i] = Some(*s);
        }
        for f in self.faults.iter_mut() {
            let Some(injected) = f.injected_ns else {
                continue;
            };
            if s.stamp_ns < injected {
                continue;
            }
            for (o, observer) in f.observers.iter().enumerate() {
                if *observer != i || f.detected_ns[o].is_some() {
                    continue;
                }
                let shown = match (f.spec.kind, robot_index(&f.spec.target)) {
                    (FaultKind::Corrupt, _) => s.inputs_valid == 0,
                    (_, Some(victim)) => s.alive_view.get(victim).is_some_and(|a| *a == 0),
                    (_, None) => s.mode == Mode::SafeStop as u8,
                };
                if shown {
                    f.detected_ns[o] = Some(s.stamp_ns);
                }
            }
        }
    }

    fn control(&mut self, c: &Control) {
        // A SafeStop command answers no fresh estimate: its age is not pipeline latency.
        // Lockstep stamps are simulated time: no latency to measure.
        if !self.lockstep && c.truth_stamp_ns != 0 && c.mode != Mode::SafeStop as u8 {
            self.latency
                .saturating_record(self.now_ns.saturating_sub(c.truth_stamp_ns).max(1));
        }
    }

    /// Checks the truth of the monitored world states of this look. `running[i]`: agent i's
    /// process runs (not dead, not stopped).
    fn end_look(&mut self, running: &[bool]) {
        let worlds = std::mem::take(&mut self.worlds);
        for w in &worlds {
            self.check_truth(w, running);
        }
        self.worlds = worlds;
        let ready: Vec<(Se2Due, Se2Verdict)> = self
            .se2_worker
            .as_ref()
            .map(|worker| worker.ready().collect())
            .unwrap_or_default();
        for (due, verdict) in ready {
            self.se2_checked(due, verdict);
        }
    }

    fn finish_se2(&mut self) {
        let rest = self
            .se2_worker
            .take()
            .map(|mut worker| worker.finish())
            .unwrap_or_default();
        for (due, verdict) in rest {
            self.se2_checked(due, verdict);
        }
    }

    /// A finished SE(2) check of the tick `due` describes.
    fn se2_checked(&mut self, due: Se2Due, verdict: Se2Verdict) {
        let caged = verdict.caged;
        let slices = verdict.slices_built as u64;
        self.se2_slices_built += slices;
        self.closure.se2_slices_built_max = self.closure.se2_slices_built_max.max(slices);
        self.se2_checked_ticks += 1;
        self.se2_caged_ticks += u64::from(caged);
        if due.since_first {
            self.se2_checked_since_first += 1;
            self.se2_caged_since_first += u64::from(caged);
        }
        let closure = &mut self.closure;
        if due.team_claims && !caged {
            closure.se2_escapes_while_claimed += 1;
            // The earliest few, whatever order the worker's results arrive in (a tick not
            // caged at its orientation is decided inline, before older queued ones).
            let times = &mut closure.se2_escape_times_s;
            times.insert(times.partition_point(|&s| s <= due.t), due.t);
            times.truncate(FIRST_TIMES_KEPT);
        }
        if let Some(row) = self.trace.get_mut(due.row) {
            row.se2_caged = Some(caged);
        }
    }

    fn check_truth(&mut self, w: &WorldState, running: &[bool]) {
        let n = self.n;
        let t = w.sim_time_ns as f64 / 1e9;
        let pose = Pose::new(w.object_pose.position(), w.object_pose.theta);
        let bodies = in_contact(footprints(w, &self.outline), &self.object, pose);
        let caged = caging_core::truth::object_caged_footprints(&self.object, pose, &bodies);
        let se2_due = self.closure.monitored_ticks.is_multiple_of(self.se2_every);
        let live: Vec<usize> = (0..n)
            .filter(|&i| running.get(i).copied().unwrap_or(false))
            .collect();
        let team_claims = live.len() >= 3
            && live
                .iter()
                .all(|&i| self.statuses[i].is_some_and(|s| s.closure_claimed == 1));
        let closure = &mut self.closure;
        closure.monitored_ticks += 1;
        self.claimed_ticks += u64::from(team_claims);
        self.caged_ticks += u64::from(caged);
        if team_claims && closure.first_established_s.is_none() {
            closure.first_established_s = Some(t);
        }
        if team_claims && !caged {
            closure.soundness_violations += 1;
            if closure.violation_times_s.len() < FIRST_TIMES_KEPT {
                closure.violation_times_s.push(t);
            }
        }
        // With `dead_robot = "remove"` a killed robot's body leaves the cage: the object may
        // be uncaged until the survivors re-close (the report says how far it moved).
        let excused = self.remove_dead
            && self.faults.iter().any(|f| {
                f.injected_ns.is_some() && !f.truth_recaged && f.spec.kind == FaultKind::Kill
            });
        let since_first = closure.first_established_s.is_some() && self.time_to_goal.is_none();
        if since_first {
            self.ticks_since_first += 1;
            self.caged_since_first += u64::from(caged);
            if !caged && !excused {
                self.unexcused_uncaged += 1;
            }
            if caged {
                self.uncaged_since_s = None;
            } else if self.uncaged_since_s.is_none() {
                self.uncaged_since_s = Some(t);
            }
        }
        if since_first && !caged && !excused && !self.opening_noted {
            self.opening_noted = true;
            let opening = self.opening(t, running, w);
            self.closure
                .first_opening
                .get_or_insert_with(|| opening.clone());
            self.closure.last_opening = Some(opening);
        }
        if caged {
            self.opening_noted = false;
        }
        self.follow_faults(w, caged, team_claims);
        self.trace.push(self.trace_row(w, t, caged));
        if se2_due {
            let due = Se2Due {
                row: self.trace.len() - 1,
                t,
                team_claims,
                since_first,
            };
            self.check_se2(due, caged, pose, bodies);
        }
        if w.object_at_goal == 1 && self.time_to_goal.is_none() {
            self.time_to_goal = Some(t);
        }
    }

    /// The agents' view at a tick the object became uncaged at sim time `t`, and the widest
    /// pair at the true poses.
    fn opening(&self, t: f64, running: &[bool], w: &WorldState) -> Opening {
        let name = |i: usize| format!("robot-{i}");
        let not_claiming = (0..self.n)
            .filter(|&i| running.get(i).copied().unwrap_or(false))
            .filter(|&i| self.statuses[i].is_none_or(|s| s.closure_claimed != 1))
            .map(name)
            .collect();
        let widest = WidestPair::of(&self.statuses, running);
        let true_widest = self.true_widest_pair(w);
        Opening {
            t_s: t,
            not_claiming,
            widest_pair: widest.map(|w| format!("{}/{}", name(w.robot), name(w.neighbour))),
            widest_g_m: widest.map(|w| w.g),
            true_widest_pair: true_widest.map(|(i, j, _)| format!("{}/{}", name(i), name(j))),
            true_widest_g_m: true_widest.map(|(_, _, g)| g),
        }
    }

    /// The widest pair of neighbours in bearing order about the object at the true poses:
    /// (robot, its counter-clockwise neighbour, G at the true orientation).
    fn true_widest_pair(&self, w: &WorldState) -> Option<(usize, usize, f64)> {
        let geometry = self.pair_geometry.as_ref()?;
        let object = ObjectEstimate {
            position: w.object_pose.position(),
            theta: w.object_pose.theta,
            delta: 0.0,
        };
        let mut ring: Vec<(usize, Pose)> = w
            .robots()
            .iter()
            .enumerate()
            .filter(|(_, r)| r.present == 1)
            .map(|(i, r)| (i, Pose::new(r.pose.position(), r.pose.theta)))
            .collect();
        if ring.len() < 2 {
            return None;
        }
        let bearing = |p: &Pose| (p.position - object.position).to_angle();
        ring.sort_by(|a, b| bearing(&a.1).total_cmp(&bearing(&b.1)));
        (0..ring.len())
            .map(|k| {
                let ((i, own), (j, next)) = (ring[k], ring[(k + 1) % ring.len()]);
                (i, j, geometry.pair(own, next, &object).constraint.value)
            })
            .filter(|(_, _, g)| g.is_finite())
            .max_by(|a, b| a.2.total_cmp(&b.2))
    }

    /// The SE(2) check of a due tick: inline, or queued on the worker.
    fn check_se2(&mut self, due: Se2Due, caged: bool, pose: Pose, bodies: Vec<Vec<DVec2>>) {
        // Caged in SE(2) implies caged at the true orientation: only then is it asked.
        if !caged {
            let not_caged = Se2Verdict {
                caged: false,
                slices_built: 0,
            };
            return self.se2_checked(due, not_caged);
        }
        match &self.se2_worker {
            Some(worker) => {
                if let Some(skipped) = worker.submit(due, pose, bodies) {
                    self.se2_skipped_ticks += 1;
                    tracing::debug!(
                        "SE(2) check of t = {:.2} s skipped: the worker is behind",
                        skipped.t
                    );
                }
            }
            None => {
                let verdict = caging_core::se2::object_caged_se2_footprints(
                    &self.object,
                    pose,
                    &bodies,
                    SE2_SLICES,
                );
                self.se2_checked(due, verdict);
            }
        }
    }

    /// A monitored tick's part in each injected fault: caged throughout, how far the object
    /// moved, and whether the team has re-caged it. `team_claims`: every running agent (at
    /// least 3) claims closure.
    fn follow_faults(&mut self, w: &WorldState, caged: bool, team_claims: bool) {
        let now_ns = self.now_ns;
        for f in self.faults.iter_mut() {
            let Some(injected) = f.injected_ns else {
                continue;
            };
            if !caged {
                f.caged_throughout = false;
            }
            if !f.truth_recaged {
                if let Some(p0) = f.object_at_injection {
                    f.max_moved = f.max_moved.max((w.object_pose.position() - p0).length());
                }
                if caged && team_claims {
                    f.truth_recaged = true;
                }
            }
            if f.recaged_ns.is_none() && team_claims {
                let resumed = match f.spec.kind {
                    FaultKind::Kill => true,
                    _ => now_ns >= injected + (f.spec.duration_s.unwrap_or(0.0) * 1e9) as u64,
                };
                let victim_back = match (f.spec.kind, robot_index(&f.spec.target)) {
                    (FaultKind::Kill, _) | (_, None) => true,
                    (_, Some(v)) => self
                        .statuses
                        .get(v)
                        .copied()
                        .flatten()
                        .is_some_and(|s| s.closure_claimed == 1 && s.stamp_ns > injected),
                };
                let all_detected = f.detected_ns.iter().all(|d| d.is_some());
                if resumed && victim_back && all_detected {
                    f.recaged_ns = Some(now_ns);
                }
            }
        }
    }

    /// The tick's trace row; its `se2_caged` is filled when its SE(2) check finishes.
    fn trace_row(&self, w: &WorldState, t: f64, caged: bool) -> TraceRow {
        let statuses = &self.statuses;
        TraceRow {
            t,
            object: [w.object_pose.x, w.object_pose.y, w.object_pose.theta],
            robots: (0..self.n)
                .map(|i| {
                    let r = w.robots[i];
                    let s = statuses[i];
                    TraceRobot {
                        pose: [r.pose.x, r.pose.y, r.pose.theta],
                        alive: r.alive == 1,
                        mode: s
                            .and_then(|s| Mode::from_u8(s.mode))
                            .map_or("Approach", |m| m.as_str()),
                        closed: s.is_some_and(|s| s.closure_claimed == 1),
                    }
                })
                .collect(),
            caged,
            se2_caged: None,
        }
    }

    /// One progress line for the terminal.
    pub fn progress_line(&self, running: &[bool]) -> Option<String> {
        let w = self.latest_world?;
        let modes: Vec<String> = (0..self.n)
            .map(|i| {
                let mode = self.statuses[i]
                    .and_then(|s| Mode::from_u8(s.mode))
                    .map_or("-", |m| m.as_str());
                if running.get(i).copied().unwrap_or(false) {
                    format!("r{i}:{mode}")
                } else {
                    format!("r{i}:dead")
                }
            })
            .collect();
        let monitored = self.closure.monitored_ticks.max(1) as f64;
        Some(format!(
            "caging: t={:5.1}s  goal {:.2} m  closure claimed {:>3.0}% true {:>3.0}% se2 {:>3.0}%  {}",
            w.sim_time_ns as f64 / 1e9,
            (w.object_pose.position() - self.goal).length(),
            100.0 * self.claimed_ticks as f64 / monitored,
            100.0 * self.caged_ticks as f64 / monitored,
            100.0 * self.se2_caged_ticks as f64 / self.se2_checked_ticks.max(1) as f64,
            modes.join(" ")
        ))
    }

    /// The report. `agent_stats[i]` is what agent i wrote at exit (its `--stats-out` file),
    /// `world_sim` what world-sim wrote.
    pub fn report(
        &self,
        resolved: &ResolvedScenario,
        end: &RunEnd,
        agent_stats: &[Option<AgentStats>],
        world_sim: Option<WorldSimStats>,
    ) -> anyhow::Result<Report> {
        let mut closure = self.closure.clone();
        let monitored = closure.monitored_ticks.max(1) as f64;
        closure.claimed_fraction = self.claimed_ticks as f64 / monitored;
        closure.true_fraction = self.caged_ticks as f64 / monitored;
        let share = |ticks: u64, of: u64| {
            if of > 0 {
                ticks as f64 / of as f64
            } else {
                0.0
            }
        };
        closure.true_fraction_since_first = share(self.caged_since_first, self.ticks_since_first);
        closure.se2_true_fraction =
            self.se2_caged_ticks as f64 / self.se2_checked_ticks.max(1) as f64;
        closure.se2_true_fraction_since_first =
            share(self.se2_caged_since_first, self.se2_checked_since_first);
        closure.se2_checked_ticks = self.se2_checked_ticks;
        closure.se2_checked_ticks_since_first = self.se2_checked_since_first;
        closure.se2_skipped_ticks = self.se2_skipped_ticks;
        closure.se2_slices_built_mean = share(self.se2_slices_built, self.se2_checked_ticks);
        let agents = (0..self.n)
            .map(|i| {
                agent_entry(
                    resolved,
                    i,
                    agent_stats.get(i).and_then(Option::as_ref),
                    self.statuses[i],
                )
            })
            .collect();
        let faults = self.faults.iter().map(fault_record).collect();
        let closure_held = self.unexcused_uncaged == 0 && closure.soundness_violations == 0;
        let exit_code = if end.outcome == Outcome::GoalReached && closure_held {
            exit_code::SUCCESS
        } else {
            exit_code::RUN_FAILED
        };
        let delta1 = resolved.controller_config().delta1;
        let reason = match (&closure.first_opening, &closure.last_opening) {
            (first, _) if end.outcome == Outcome::GoalReached && !closure_held => format!(
                "{}, but closure was not held throughout ({} uncaged ticks, {} soundness \
                 violations){}",
                end.reason,
                self.unexcused_uncaged,
                closure.soundness_violations,
                first.as_ref().map_or(String::new(), |o| format!(
                    "; first uncaged {}",
                    o.describe(delta1)
                ))
            ),
            (_, Some(last)) if end.outcome == Outcome::ClosureLost => {
                format!("{}; it opened {}", end.reason, last.describe(delta1))
            }
            _ => end.reason.clone(),
        };
        Ok(Report {
            outcome: end.outcome,
            exit_code: i32::from(exit_code),
            reason,
            run_id: end.run_id.clone(),
            mode: end.mode,
            wall_time_s: end.wall_time_s,
            sim_time_s: self
                .latest_world
                .map_or(0.0, |w| w.sim_time_ns as f64 / 1e9),
            time_to_goal_s: self.time_to_goal,
            final_distance_to_goal_m: self.latest_world.map_or(f64::NAN, |w| {
                (w.object_pose.position() - self.goal).length()
            }),
            closure,
            assumption_breaches: self.breaches.clone(),
            agents,
            latency: LatencyStats {
                truth_to_control_us: percentiles_us(&self.latency),
                samples: self.latency.len(),
                measured_at: if self.lockstep {
                    "not measured: lockstep runs on simulated time".to_string()
                } else {
                    "the launcher's Control subscriber, read when world-sim's caging/wake/launcher event wakes it (an upper bound on what world-sim sees); SafeStop commands excluded".to_string()
                },
            },
            faults,
            processes: end.processes.clone(),
            leftover_shm: end.leftover_shm.clone(),
            world_sim,
            vision_stub: None,
            scenario: serde_json::to_value(resolved)?,
        })
    }
}

fn agent_entry(
    resolved: &ResolvedScenario,
    i: usize,
    stats: Option<&AgentStats>,
    last: Option<AgentStatus>,
) -> AgentEntry {
    let timing = resolved.agent_timing[i];
    let mut entry = AgentEntry {
        name: format!("robot-{i}"),
        period_ms: timing.period_ms,
        budget_ms: timing.budget_ms,
        final_mode: last
            .and_then(|s| Mode::from_u8(s.mode))
            .map_or("-", |m| m.as_str())
            .to_string(),
        ..AgentEntry::default()
    };
    if let Some(stats) = stats {
        let summary = &stats.loop_summary;
        entry.cycles = summary.cycles;
        entry.overruns = summary.overruns;
        entry.compute_us = summary.compute_us;
        entry.wake_late_us = summary.wake_late_us;
        entry.rejected_samples = stats.rejected_estimates + stats.rejected_statuses;
        entry.source = "stats_file".to_string();
        entry.histograms = stats.histograms.clone();
    } else if let Some(s) = last {
        entry.cycles = s.loop_stats.cycles;
        entry.overruns = s.loop_stats.overruns;
        entry.compute_us.max = s.loop_stats.compute_ns_max as f64 / 1e3;
        entry.wake_late_us.max = s.loop_stats.wake_late_ns_max as f64 / 1e3;
        entry.rejected_samples = s.loop_stats.rejected_samples;
        entry.source = "last_status".to_string();
    }
    entry
}

fn fault_record(f: &FaultState) -> FaultRecord {
    let injected = f.injected_ns.unwrap_or(0);
    FaultRecord {
        kind: f.spec.kind,
        target: f.spec.target.clone(),
        at_s: f.spec.at_s,
        duration_s: f.spec.duration_s,
        detected_after_ms: if f.injected_ns.is_some()
            && !f.detected_ns.is_empty()
            && f.detected_ns.iter().all(|d| d.is_some())
        {
            f.detected_ns
                .iter()
                .flatten()
                .map(|d| d.saturating_sub(injected) as f64 / 1e6)
                .reduce(f64::max)
        } else {
            None
        },
        recaged_after_s: f
            .recaged_ns
            .map(|r| r.saturating_sub(injected) as f64 / 1e9),
        caged_throughout: f.injected_ns.is_some() && f.caged_throughout,
        object_moved_before_recaged_m: f.injected_ns.map(|_| f.max_moved),
    }
}

mod se2_worker;
#[cfg(test)]
mod tests;
