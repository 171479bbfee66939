//! How a run ends: the launcher's outcome rules, as one pure function of what its loop knows
//! (docs/architecture.md, section 7). The loop gathers [`RunFacts`] after every look and stops
//! at the first [`decide`] that returns an outcome.

use std::time::{Duration, Instant};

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
    /// Why the running agents cannot cage the object (the closed-form feasibility test), if
    /// they cannot.
    pub infeasible: Option<String>,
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

    #[test]
    fn an_infeasible_team_ends_the_run_with_its_reason_unless_a_process_is_only_stalled() {
        let reason = "infeasible: 3 robots of footprint disc r=0.08 m cannot cage".to_string();
        let facts = RunFacts {
            agents_running: 3,
            infeasible: Some(reason.clone()),
            ..healthy()
        };
        assert_eq!(decide(&facts), Some((Outcome::Infeasible, reason)));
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
