//! How a run ends: the launcher's outcome rules, as one pure function of what its loop knows
//! (docs/architecture.md, section 7). The loop gathers [`RunFacts`] after every look and stops
//! at the first [`decide`] that returns an outcome.

use std::time::{Duration, Instant};

use caging_core::Mode;
use caging_runtime::{AgentStatus, ResolvedScenario};

use crate::report::Outcome;

/// After first closure, the truth monitor finding the object uncaged this long ends the run.
pub const CLOSURE_LOST_AFTER_S: f64 = 5.0;
/// How long to watch the agents reach SafeStop after world-sim or vision-stub died.
pub const SAFE_STOP_WATCH: Duration = Duration::from_millis(1000);
/// Lockstep: this much wall time without simulated progress ends the run. Only a lack of
/// progress counts, never how long the run has taken, so a slow or loaded machine makes a run
/// slower but does not change how it ends. Well above what one tick can take while its
/// processes are alive (world-sim counts an agent lost after `--step-deadline-ms`, 1 s by
/// default).
pub const LOCKSTEP_STALL_LIMIT: Duration = Duration::from_secs(60);
/// How the reason of a lockstep run ended by [`LOCKSTEP_STALL_LIMIT`] begins.
pub const STALL_REASON: &str = "lockstep made no simulated progress";

/// Fewer running agents than this cannot cage the object.
pub const MIN_AGENTS: usize = 3;

/// world-sim or vision-stub died: the agents must all reach SafeStop.
#[derive(Debug, Clone, PartialEq)]
pub struct InfraDeath {
    /// The process that died first.
    pub name: String,
    /// How long ago it died (wall clock).
    pub since: Duration,
    /// Every running agent reports SafeStop, and every observer of a fault on it showed it.
    pub agents_safe: bool,
}

/// What the launcher's loop knows at the end of one turn.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunFacts {
    /// Sim time (s) at which the object reached the goal, once it has.
    pub goal_reached_s: Option<f64>,
    /// The first agent that died without the launcher killing it, and its exit status.
    pub unexpected_death: Option<(String, String)>,
    /// world-sim or vision-stub died.
    pub infra_death: Option<InfraDeath>,
    /// Agents whose process runs and is not stopped.
    pub agents_running: usize,
    /// Faults of the schedule not yet injected.
    pub faults_pending: bool,
    /// A child is stopped by a stall fault.
    pub any_stalled: bool,
    /// Sim time (s) the object has been uncaged since first closure, if it is.
    pub uncaged_for_s: Option<f64>,
    /// Ctrl-C or SIGTERM reached the launcher.
    pub signalled: bool,
    /// Run time (s): simulated in lockstep, wall clock in realtime.
    pub elapsed_s: f64,
    /// The scenario's time limit (s).
    pub time_limit_s: f64,
    /// Lockstep only: wall time since simulated time last advanced (or since the start).
    pub lockstep_stalled: Option<Duration>,
    /// Why the running agents cannot cage the object (the feasibility test's winding search), if
    /// they cannot.
    pub infeasible: Option<String>,
    /// Why the team is getting nowhere ([`StuckWatch`]), if it is.
    pub stuck: Option<String>,
}

/// The outcome the facts call for, with its reason, or `None` to go on. The rules are tried
/// in a fixed order and the first that applies wins.
pub fn decide(facts: &RunFacts) -> Option<(Outcome, String)> {
    if let Some(t) = facts.goal_reached_s {
        return Some((
            Outcome::GoalReached,
            format!("object reached the goal at t={t:.2}s"),
        ));
    }
    if let Some((name, status)) = &facts.unexpected_death {
        return Some((
            Outcome::Aborted,
            format!("{name} died unexpectedly ({status})"),
        ));
    }
    if let Some(death) = &facts.infra_death
        && (death.agents_safe || death.since > SAFE_STOP_WATCH)
    {
        return Some((
            Outcome::Aborted,
            format!("{} died; every agent went to SafeStop", death.name),
        ));
    }
    if facts.agents_running < MIN_AGENTS
        && !facts.faults_pending
        && facts.infra_death.is_none()
        && !facts.any_stalled
    {
        return Some((Outcome::Aborted, "fewer than 3 agents remain".to_string()));
    }
    // Waiting for the time limit would change nothing: say why and stop.
    if let Some(reason) = &facts.infeasible
        && facts.infra_death.is_none()
        && !facts.any_stalled
    {
        return Some((Outcome::Infeasible, reason.clone()));
    }
    if facts
        .uncaged_for_s
        .is_some_and(|s| s > CLOSURE_LOST_AFTER_S)
    {
        return Some((
            Outcome::ClosureLost,
            format!(
                "the object was not caged for {CLOSURE_LOST_AFTER_S} s after closure was established"
            ),
        ));
    }
    if facts.signalled {
        return Some((
            Outcome::Aborted,
            "stopped by a signal (Ctrl-C / SIGTERM)".to_string(),
        ));
    }
    // A team that has stopped getting anywhere says where it stands instead of waiting.
    if let Some(reason) = &facts.stuck
        && facts.infra_death.is_none()
        && !facts.any_stalled
    {
        return Some((Outcome::Stuck, reason.clone()));
    }
    if facts.elapsed_s > facts.time_limit_s {
        return Some((
            Outcome::Timeout,
            format!("time limit {} s reached", facts.time_limit_s),
        ));
    }
    // Lockstep never hangs: a group whose simulated time stops advancing is ended.
    if facts
        .lockstep_stalled
        .is_some_and(|stalled| stalled > LOCKSTEP_STALL_LIMIT)
    {
        return Some((
            Outcome::Aborted,
            format!(
                "{STALL_REASON} for {} s of wall time at t={:.2}s: a process stopped answering \
                 its ticks",
                LOCKSTEP_STALL_LIMIT.as_secs(),
                facts.elapsed_s
            ),
        ));
    }
    None
}

/// The pair of ring neighbours whose overlap is furthest from the claim threshold, as one of
/// its robots reported it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WidestPair {
    pub robot: usize,
    pub neighbour: usize,
    /// The pair's G (m) in that robot's test: it claims the pair at G ≤ δ1.
    pub g: f64,
}

impl WidestPair {
    /// The widest pair the running agents' newest statuses report, if any tests a pair (a
    /// robot without a ring, in SafeStop or with invalid inputs, tests none).
    pub fn of(statuses: &[Option<AgentStatus>], running: &[bool]) -> Option<Self> {
        let mut widest: Option<Self> = None;
        for (i, status) in statuses.iter().enumerate() {
            let Some(s) = status else { continue };
            if !running.get(i).copied().unwrap_or(false)
                || s.inputs_valid != 1
                || s.mode == Mode::SafeStop as u8
            {
                continue;
            }
            for (margin, neighbour) in [
                (s.margin_left, s.left_neighbour),
                (s.margin_right, s.right_neighbour),
            ] {
                let g = -margin;
                if neighbour >= 0 && g.is_finite() && widest.is_none_or(|w| g > w.g) {
                    widest = Some(Self {
                        robot: i,
                        neighbour: neighbour as usize,
                        g,
                    });
                }
            }
        }
        widest
    }
}

/// Ends a run that has stopped getting anywhere, from what the launcher sees: the agents'
/// statuses and the object's distance to the goal. Progress is either of two measures
/// reaching a new low by at least the hysteresis (twice one frame's pair noise, so noise
/// alone rarely fakes it, and a fake only delays the verdict): the G of the widest ring pair
/// (closing the cage) or the object's distance to the goal (carrying it). When neither has
/// for one window, the run is stuck. The window is the time a robot takes once around the
/// slot ring at the closure gain k1 (2π·slot radius / k1): any rearrangement of the ring the
/// controller makes moves its robots along the ring at least that fast, so a team still
/// converging shows progress well within it. A change in the number of running agents, a
/// stalled process or a dead world-sim or vision-stub starts the window again (the outcome
/// rules for those apply instead).
#[derive(Debug, Clone, PartialEq)]
pub struct StuckWatch {
    window_s: f64,
    step_m: f64,
    delta1: f64,
    slot_radius: f64,
    k1: f64,
    best_gap: f64,
    best_goal_m: f64,
    since_s: f64,
    agents: Option<usize>,
    widest: Option<WidestPair>,
    /// The robot whose chain winds least (its winding margin, rad), as last seen.
    least_winding: Option<(usize, f64)>,
    goal_m: f64,
    /// Looks since the last progress, and those at which every running agent claimed closure.
    looks: u64,
    claimed_looks: u64,
}

impl StuckWatch {
    /// For a ring of slot radius `slot_radius` (m), closure gain `k1` (m/s), claim threshold
    /// `delta1` and hysteresis `hysteresis` (m).
    pub fn new(slot_radius: f64, k1: f64, delta1: f64, hysteresis: f64) -> Self {
        Self {
            window_s: 2.0 * std::f64::consts::PI * slot_radius / k1,
            step_m: hysteresis,
            delta1,
            slot_radius,
            k1,
            best_gap: f64::INFINITY,
            best_goal_m: f64::INFINITY,
            since_s: 0.0,
            agents: None,
            widest: None,
            least_winding: None,
            goal_m: f64::INFINITY,
            looks: 0,
            claimed_looks: 0,
        }
    }

    /// The watch for a scenario's derived slot ring and its controller's gain and band.
    pub fn for_scenario(resolved: &ResolvedScenario) -> Self {
        let c = resolved.controller_config();
        Self::new(resolved.margins.slot_radius, c.k1, c.delta1, c.hysteresis)
    }

    /// How long (s) the team may go without progress.
    pub fn window_s(&self) -> f64 {
        self.window_s
    }

    /// What the launcher sees at sim time `now_s`: the object's distance to the goal, each
    /// agent's newest status and which agents run; `paused` while a process is stalled or
    /// world-sim or vision-stub is dead.
    pub fn note(
        &mut self,
        now_s: f64,
        goal_distance_m: f64,
        statuses: &[Option<AgentStatus>],
        running: &[bool],
        paused: bool,
    ) {
        let agents = running.iter().filter(|r| **r).count();
        if paused || self.agents != Some(agents) {
            self.agents = Some(agents);
            self.best_gap = f64::INFINITY;
            self.best_goal_m = f64::INFINITY;
            self.since_s = now_s;
        }
        let widest = WidestPair::of(statuses, running);
        let mut least_winding: Option<(usize, f64)> = None;
        let mut claims = agents > 0;
        for (i, status) in statuses.iter().enumerate() {
            if !running.get(i).copied().unwrap_or(false) {
                continue;
            }
            let Some(s) = status else {
                claims = false;
                continue;
            };
            claims &= s.closure_claimed == 1;
            // A robot without a ring (SafeStop) tests no pair.
            if s.inputs_valid != 1 || s.mode == Mode::SafeStop as u8 {
                continue;
            }
            if s.winding_margin.is_finite()
                && least_winding.is_none_or(|(_, m)| s.winding_margin < m)
            {
                least_winding = Some((i, s.winding_margin));
            }
        }
        self.goal_m = goal_distance_m;
        if least_winding.is_some() {
            self.least_winding = least_winding;
        }
        let mut progress = false;
        if let Some(w) = widest {
            self.widest = Some(w);
            if w.g < self.best_gap - self.step_m {
                self.best_gap = w.g;
                progress = true;
            }
        }
        if goal_distance_m.is_finite() && goal_distance_m < self.best_goal_m - self.step_m {
            self.best_goal_m = goal_distance_m;
            progress = true;
        }
        if progress {
            self.since_s = now_s;
            self.looks = 0;
            self.claimed_looks = 0;
        }
        self.looks += 1;
        self.claimed_looks += u64::from(claims);
    }

    /// Why the team is stuck at sim time `now_s`, or `None` while it progresses.
    pub fn stuck(&self, now_s: f64) -> Option<String> {
        let idle = now_s - self.since_s;
        if idle <= self.window_s {
            return None;
        }
        let window = format!(
            "{:.1} s (the time a robot takes once around the {:.2} m slot ring at k1 = {} m/s)",
            self.window_s, self.slot_radius, self.k1
        );
        let goal = format!(
            "the object is {:.2} m from the goal and came no closer than {:.2} m",
            self.goal_m, self.best_goal_m
        );
        let claimed = self.claimed_looks as f64 / self.looks.max(1) as f64;
        let claimed_text = format!("closure claimed on {:.0}% of that time", 100.0 * claimed);
        // The wording only: which of the two measures a user should look at.
        Some(if claimed >= 0.5 {
            format!("stuck: for {window} {goal}, {claimed_text}: something blocks the transport")
        } else {
            let ring = self.ring_text();
            format!("stuck: no progress for {window}: {ring}; {goal}, {claimed_text}")
        })
    }

    /// The widest ring pair against δ1 and the least winding margin.
    fn ring_text(&self) -> String {
        let pair = self.widest.map_or_else(
            || "no robot tests a ring pair".to_string(),
            |w| {
                let side = if w.g > self.delta1 { "above" } else { "within" };
                format!(
                    "the widest pair, robot-{}/robot-{}, reads G = {:.3} m (best {:.3} m), \
                     {side} the claim threshold delta1 = {:.3} m",
                    w.robot, w.neighbour, w.g, self.best_gap, self.delta1
                )
            },
        );
        let winding = self
            .least_winding
            .map_or_else(String::new, |(robot, margin)| {
                format!("; the least winding margin is robot-{robot}'s, {margin:.2} rad")
            });
        format!("{pair}{winding}")
    }

    /// Where a team that is still progressing stands at sim time `now_s`: for a run that
    /// reaches its time limit before the stuck window has passed, so the timeout says why.
    pub fn standing(&self, now_s: f64) -> String {
        let claimed = self.claimed_looks as f64 / self.looks.max(1) as f64;
        format!(
            "still progressing, the last progress {:.1} s ago (the stuck window is {:.1} s): the \
             object is {:.2} m from the goal, closure claimed on {:.0}% of the time since; {}",
            now_s - self.since_s,
            self.window_s,
            self.goal_m,
            100.0 * claimed,
            self.ring_text()
        )
    }
}

/// When lockstep's simulated time last advanced, on the wall clock: the launcher notes the
/// run time at every turn and the outcome rules read how long it has stood still.
#[derive(Debug, Clone, Copy)]
pub struct ProgressGuard {
    run_s: f64,
    since: Instant,
}

impl ProgressGuard {
    /// No progress yet; the wait for the first tick counts from `now`.
    pub fn new(now: Instant) -> Self {
        Self {
            run_s: 0.0,
            since: now,
        }
    }

    /// The run time (s) at wall time `now`: if it advanced, the stall starts over.
    pub fn note(&mut self, run_s: f64, now: Instant) {
        if run_s > self.run_s {
            self.run_s = run_s;
            self.since = now;
        }
    }

    /// Wall time since the run time last advanced.
    pub fn stalled(&self, now: Instant) -> Duration {
        now.saturating_duration_since(self.since)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A run in full swing: five agents, nothing wrong, 10 s into a 60 s limit.
    fn healthy() -> RunFacts {
        RunFacts {
            agents_running: 5,
            elapsed_s: 10.0,
            time_limit_s: 60.0,
            ..RunFacts::default()
        }
    }

    fn infra(since_ms: u64, agents_safe: bool) -> Option<InfraDeath> {
        Some(InfraDeath {
            name: "world-sim".to_string(),
            since: Duration::from_millis(since_ms),
            agents_safe,
        })
    }

    #[test]
    fn a_healthy_run_goes_on() {
        assert_eq!(decide(&healthy()), None);
    }

    #[test]
    fn reaching_the_goal_ends_the_run_with_its_time() {
        let facts = RunFacts {
            goal_reached_s: Some(17.854),
            ..healthy()
        };
        assert_eq!(
            decide(&facts),
            Some((
                Outcome::GoalReached,
                "object reached the goal at t=17.85s".to_string()
            ))
        );
    }

    #[test]
    fn an_agent_dying_unasked_aborts_the_run_naming_it() {
        let facts = RunFacts {
            unexpected_death: Some(("robot-2".to_string(), "signal: 11".to_string())),
            ..healthy()
        };
        assert_eq!(
            decide(&facts),
            Some((
                Outcome::Aborted,
                "robot-2 died unexpectedly (signal: 11)".to_string()
            ))
        );
    }

    #[test]
    fn a_dead_world_sim_aborts_once_every_agent_is_safe_or_the_watch_is_over() {
        let waiting = RunFacts {
            infra_death: infra(200, false),
            ..healthy()
        };
        assert_eq!(decide(&waiting), None);
        let safe = RunFacts {
            infra_death: infra(200, true),
            ..healthy()
        };
        let over = RunFacts {
            infra_death: infra(1001, false),
            ..healthy()
        };
        for facts in [safe, over] {
            assert_eq!(
                decide(&facts),
                Some((
                    Outcome::Aborted,
                    "world-sim died; every agent went to SafeStop".to_string()
                ))
            );
        }
    }

    #[test]
    fn fewer_than_three_agents_abort_unless_a_fault_is_due_or_an_agent_is_only_stalled() {
        let two = RunFacts {
            agents_running: 2,
            ..healthy()
        };
        assert_eq!(
            decide(&two),
            Some((Outcome::Aborted, "fewer than 3 agents remain".to_string()))
        );
        for excused in [
            RunFacts {
                faults_pending: true,
                ..two.clone()
            },
            RunFacts {
                any_stalled: true,
                ..two.clone()
            },
            RunFacts {
                infra_death: infra(10, false),
                ..two.clone()
            },
        ] {
            assert_eq!(decide(&excused), None, "{excused:?}");
        }
        let three = RunFacts {
            agents_running: 3,
            ..healthy()
        };
        assert_eq!(decide(&three), None);
    }

    /// `facts` end the run as `outcome` with `reason`; a stalled process defers the verdict (it
    /// may resume and change the picture), and reaching the goal beats it.
    fn assert_ends_unless_stalled_and_the_goal_wins(
        facts: RunFacts,
        outcome: Outcome,
        reason: &str,
    ) {
        assert_eq!(decide(&facts), Some((outcome, reason.to_string())));
        let stalled = RunFacts {
            any_stalled: true,
            ..facts.clone()
        };
        assert_eq!(decide(&stalled), None);
        let reached = RunFacts {
            goal_reached_s: Some(3.0),
            ..facts
        };
        assert_eq!(decide(&reached).map(|(o, _)| o), Some(Outcome::GoalReached));
    }

    #[test]
    fn an_infeasible_team_ends_the_run_with_its_reason_unless_a_process_is_only_stalled() {
        let reason = "infeasible: 3 robots of footprint disc r=0.08 m cannot cage";
        let facts = RunFacts {
            agents_running: 3,
            infeasible: Some(reason.to_string()),
            ..healthy()
        };
        assert_ends_unless_stalled_and_the_goal_wins(facts, Outcome::Infeasible, reason);
    }

    fn status(
        robot: usize,
        left: usize,
        right: usize,
        g: (f64, f64),
        claimed: bool,
    ) -> AgentStatus {
        AgentStatus {
            robot_id: robot as u32,
            mode: if claimed {
                Mode::MaintainClosure as u8
            } else {
                Mode::Enclose as u8
            },
            closure_claimed: u8::from(claimed),
            inputs_valid: 1,
            left_neighbour: left as i32,
            right_neighbour: right as i32,
            margin_left: -g.0,
            margin_right: -g.1,
            ..AgentStatus::ZERO
        }
    }

    /// Three robots in Enclose: robot-0/robot-1 read G = `gap`, the other pairs overlap.
    fn open_ring(gap: f64) -> Vec<Option<AgentStatus>> {
        vec![
            Some(status(0, 2, 1, (-0.2, gap), false)),
            Some(status(1, 0, 2, (gap, -0.2), false)),
            Some(status(2, 1, 0, (-0.2, -0.2), true)),
        ]
    }

    #[test]
    fn the_stuck_window_is_one_lap_of_the_slot_ring_at_the_closure_gain() {
        let watch = StuckWatch::new(0.4, 0.2, -0.06, 0.02);
        assert!((watch.window_s() - 2.0 * std::f64::consts::PI * 0.4 / 0.2).abs() < 1e-12);
    }

    #[test]
    fn a_ring_whose_widest_gap_stops_shrinking_is_stuck_after_one_window_naming_the_pair() {
        let mut watch = StuckWatch::new(0.4, 0.2, -0.06, 0.02);
        let window = watch.window_s();
        let running = [true; 3];
        // Closing: the gap shrinks by 5 cm a second, then settles at -0.04 m from t = 4 s on.
        let mut t = 0.0;
        while t <= 4.0 + window + 0.5 {
            let gap = (0.16 - 0.05 * t).max(-0.04);
            watch.note(t, 2.0, &open_ring(gap), &running, false);
            let verdict = watch.stuck(t);
            if t <= 3.5 + window {
                assert_eq!(verdict, None, "t = {t}");
            }
            t += 0.01;
        }
        let reason = watch
            .stuck(t)
            .expect("stuck one window after the last progress");
        assert!(
            reason.starts_with("stuck: no progress for 12.6 s"),
            "{reason}"
        );
        assert!(
            reason.contains("robot-0/robot-1, reads G = -0.040 m"),
            "{reason}"
        );
        assert!(
            reason.contains("above the claim threshold delta1 = -0.060 m"),
            "{reason}"
        );
        assert!(
            reason.contains("the least winding margin is robot-0's, 0.00 rad"),
            "{reason}"
        );
    }

    #[test]
    fn a_team_still_progressing_is_told_where_it_stands_with_the_last_progress_and_the_pair() {
        let mut watch = StuckWatch::new(0.4, 0.2, -0.06, 0.02);
        let running = [true; 3];
        // The gap shrinks until t = 4 s, then holds at -0.04 m: the last low by a hysteresis
        // (2 cm) was at t = 3.6 s.
        let mut t: f64 = 0.0;
        while t <= 6.0 {
            let gap = (0.16 - 0.05 * t).max(-0.04);
            watch.note(t, 2.0, &open_ring(gap), &running, false);
            t += 0.01;
        }
        assert_eq!(watch.stuck(t), None);
        let standing = watch.standing(t);
        assert!(
            standing.starts_with(
                "still progressing, the last progress 2.4 s ago (the stuck window is 12.6 s)"
            ),
            "{standing}"
        );
        assert!(
            standing.contains("the object is 2.00 m from the goal"),
            "{standing}"
        );
        assert!(
            standing.contains("robot-0/robot-1, reads G = -0.040 m"),
            "{standing}"
        );
    }

    #[test]
    fn a_stuck_ring_whose_pairs_all_overlap_says_so_and_names_the_least_winding() {
        let mut watch = StuckWatch::new(0.4, 0.2, -0.06, 0.02);
        let mut ring = open_ring(-0.1);
        if let Some(s) = ring[1].as_mut() {
            s.winding_margin = -0.31;
        }
        watch.note(0.0, 2.0, &ring, &[true; 3], false);
        watch.note(13.0, 2.0, &ring, &[true; 3], false);
        let reason = watch.stuck(13.0).expect("stuck");
        assert!(
            reason.contains("reads G = -0.100 m (best -0.100 m), within the claim threshold"),
            "{reason}"
        );
        assert!(
            reason.contains("the least winding margin is robot-1's, -0.31 rad"),
            "{reason}"
        );
    }

    #[test]
    fn a_closed_team_carrying_the_object_is_never_stuck_and_one_blocked_is() {
        let mut watch = StuckWatch::new(0.4, 0.2, -0.06, 0.02);
        let running = [true; 3];
        let closed = vec![
            Some(status(0, 2, 1, (-0.1, -0.1), true)),
            Some(status(1, 0, 2, (-0.1, -0.1), true)),
            Some(status(2, 1, 0, (-0.1, -0.1), true)),
        ];
        // Slowly (1 cm/s, half the hysteresis a second) but surely towards the goal.
        let mut t = 0.0;
        while t < 60.0 {
            watch.note(t, 2.0 - 0.01 * t, &closed, &running, false);
            assert_eq!(watch.stuck(t), None, "t = {t}");
            t += 0.01;
        }
        // Against a wall: the object stays put.
        let stop = t;
        while t < stop + watch.window_s() + 0.1 {
            watch.note(t, 1.4, &closed, &running, false);
            t += 0.01;
        }
        let reason = watch.stuck(t).expect("blocked");
        assert!(reason.starts_with("stuck: for 12.6 s"), "{reason}");
        assert!(
            reason.contains("the object is 1.40 m from the goal and came no closer than 1.42 m, closure claimed on 100% of that time"),
            "{reason}"
        );
        assert!(reason.contains("blocks the transport"), "{reason}");
    }

    #[test]
    fn a_loss_or_a_stalled_process_starts_the_stuck_window_again() {
        let mut watch = StuckWatch::new(0.4, 0.2, -0.06, 0.02);
        let window = watch.window_s();
        watch.note(0.0, 2.0, &open_ring(0.0), &[true; 3], false);
        watch.note(window, 2.0, &open_ring(0.0), &[true; 3], true);
        assert_eq!(watch.stuck(window + 1.0), None);
        let mut four = open_ring(0.0);
        four.push(None);
        watch.note(
            2.0 * window - 0.5,
            2.0,
            &four,
            &[true, true, true, false],
            false,
        );
        assert_eq!(watch.stuck(2.0 * window), None);
        assert!(watch.stuck(3.0 * window).is_some());
    }

    #[test]
    fn a_stuck_team_ends_the_run_before_its_time_limit_unless_a_process_is_stalled() {
        let reason = "stuck: no progress for 12.6 s";
        let facts = RunFacts {
            stuck: Some(reason.to_string()),
            ..healthy()
        };
        assert_ends_unless_stalled_and_the_goal_wins(facts, Outcome::Stuck, reason);
    }

    #[test]
    fn closure_lost_for_more_than_five_seconds_ends_the_run() {
        let five = RunFacts {
            uncaged_for_s: Some(5.0),
            ..healthy()
        };
        assert_eq!(decide(&five), None);
        let more = RunFacts {
            uncaged_for_s: Some(5.001),
            ..healthy()
        };
        assert_eq!(
            decide(&more),
            Some((
                Outcome::ClosureLost,
                "the object was not caged for 5 s after closure was established".to_string()
            ))
        );
    }

    #[test]
    fn a_termination_signal_aborts_the_run() {
        let facts = RunFacts {
            signalled: true,
            ..healthy()
        };
        assert_eq!(
            decide(&facts),
            Some((
                Outcome::Aborted,
                "stopped by a signal (Ctrl-C / SIGTERM)".to_string()
            ))
        );
    }

    #[test]
    fn passing_the_time_limit_is_a_timeout() {
        let at = RunFacts {
            elapsed_s: 60.0,
            ..healthy()
        };
        assert_eq!(decide(&at), None);
        let past = RunFacts {
            elapsed_s: 60.001,
            ..healthy()
        };
        assert_eq!(
            decide(&past),
            Some((Outcome::Timeout, "time limit 60 s reached".to_string()))
        );
    }

    #[test]
    fn a_lockstep_run_whose_simulated_time_stands_still_for_a_minute_is_aborted_saying_why() {
        let within = RunFacts {
            lockstep_stalled: Some(LOCKSTEP_STALL_LIMIT),
            ..healthy()
        };
        assert_eq!(decide(&within), None);
        let beyond = RunFacts {
            lockstep_stalled: Some(LOCKSTEP_STALL_LIMIT + Duration::from_millis(1)),
            ..healthy()
        };
        assert_eq!(
            decide(&beyond),
            Some((
                Outcome::Aborted,
                "lockstep made no simulated progress for 60 s of wall time at t=10.00s: a \
                 process stopped answering its ticks"
                    .to_string()
            ))
        );
    }

    #[test]
    fn a_slow_run_is_never_stalled_however_long_it_takes_while_its_time_advances() {
        let start = Instant::now();
        let mut guard = ProgressGuard::new(start);
        // A tick every 30 s of wall time: an hour for 120 ticks, never a stall.
        for k in 1..=120u64 {
            let now = start + Duration::from_secs(30 * k);
            assert_eq!(guard.stalled(now), Duration::from_secs(30));
            guard.note(k as f64 * 0.001, now);
            assert_eq!(guard.stalled(now), Duration::ZERO);
        }
        // Time standing still (the same run time noted again) is a stall.
        let last = start + Duration::from_secs(3600);
        let later = last + Duration::from_secs(61);
        guard.note(0.120, later);
        assert_eq!(guard.stalled(later), Duration::from_secs(61));
    }

    #[test]
    fn the_wait_for_the_first_tick_counts_as_no_progress() {
        let start = Instant::now();
        let mut guard = ProgressGuard::new(start);
        let now = start + Duration::from_secs(75);
        guard.note(0.0, now);
        assert_eq!(guard.stalled(now), Duration::from_secs(75));
    }

    #[test]
    fn rules_apply_in_a_fixed_order_and_the_first_wins() {
        // Every rule true at once; removing the winner each time shows the next in line.
        let mut facts = RunFacts {
            goal_reached_s: Some(20.0),
            unexpected_death: Some(("robot-1".to_string(), "signal: 9".to_string())),
            infra_death: infra(5000, true),
            agents_running: 0,
            uncaged_for_s: Some(9.0),
            signalled: true,
            elapsed_s: 100.0,
            time_limit_s: 60.0,
            lockstep_stalled: Some(Duration::from_secs(1000)),
            ..RunFacts::default()
        };
        let mut order = Vec::new();
        while let Some((outcome, reason)) = decide(&facts) {
            order.push((outcome, reason.clone()));
            if facts.goal_reached_s.take().is_some() {
                continue;
            }
            if facts.unexpected_death.take().is_some() {
                continue;
            }
            if facts.infra_death.take().is_some() {
                continue;
            }
            if facts.agents_running == 0 {
                facts.agents_running = 5;
                continue;
            }
            if facts.uncaged_for_s.take().is_some() {
                continue;
            }
            if facts.signalled {
                facts.signalled = false;
                continue;
            }
            if facts.elapsed_s > facts.time_limit_s {
                facts.elapsed_s = 0.0;
                continue;
            }
            facts.lockstep_stalled = None;
        }
        let reasons: Vec<&str> = order.iter().map(|(_, r)| r.as_str()).collect();
        assert_eq!(
            reasons,
            [
                "object reached the goal at t=20.00s",
                "robot-1 died unexpectedly (signal: 9)",
                "world-sim died; every agent went to SafeStop",
                "fewer than 3 agents remain",
                "the object was not caged for 5 s after closure was established",
                "stopped by a signal (Ctrl-C / SIGTERM)",
                "time limit 60 s reached",
                "lockstep made no simulated progress for 60 s of wall time at t=0.00s: a process \
                 stopped answering its ticks",
            ]
        );
    }
}
