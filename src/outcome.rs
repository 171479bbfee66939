//! How a run ends: the launcher's outcome rules, as one pure function of what its loop knows
//! (docs/architecture.md, section 7). The loop gathers [`RunFacts`] after every look and stops
//! at the first [`decide`] that returns an outcome.

use std::time::Duration;

use crate::report::Outcome;

/// After first closure, the truth monitor finding the object uncaged this long ends the run.
pub const CLOSURE_LOST_AFTER_S: f64 = 5.0;
/// How long to watch the agents reach SafeStop after world-sim or vision-stub died.
pub const SAFE_STOP_WATCH: Duration = Duration::from_millis(1000);
/// Lockstep is given this many times the scenario's time limit in wall time (plus 30 s).
pub const LOCKSTEP_WALL_FACTOR: f64 = 4.0;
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
    /// Lockstep only: wall-clock seconds since the start.
    pub lockstep_wall_s: Option<f64>,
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
    // Lockstep never hangs: a group that stops answering is ended on the wall clock too.
    let wall_limit = LOCKSTEP_WALL_FACTOR * facts.time_limit_s + 30.0;
    if facts.lockstep_wall_s.is_some_and(|wall| wall > wall_limit) {
        return Some((
            Outcome::Timeout,
            format!(
                "lockstep made no progress to the time limit within {wall_limit:.0} s of wall time"
            ),
        ));
    }
    None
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
    fn a_lockstep_run_that_stops_progressing_times_out_on_the_wall_clock() {
        let within = RunFacts {
            lockstep_wall_s: Some(270.0),
            ..healthy()
        };
        assert_eq!(decide(&within), None);
        let beyond = RunFacts {
            lockstep_wall_s: Some(270.5),
            ..healthy()
        };
        assert_eq!(
            decide(&beyond),
            Some((
                Outcome::Timeout,
                "lockstep made no progress to the time limit within 270 s of wall time".to_string()
            ))
        );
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
            lockstep_wall_s: Some(1000.0),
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
            facts.lockstep_wall_s = None;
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
                "lockstep made no progress to the time limit within 270 s of wall time",
            ]
        );
    }
}
