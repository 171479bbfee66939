//! Fault injection options (`--kill`, `--stall`, `--corrupt`, `--chaos`) and their schedule
//! (docs/architecture.md, section 5).

use std::time::Duration;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    Kill,
    Stall,
    Corrupt,
}

/// One planned fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultSpec {
    pub kind: FaultKind,
    /// `robot-<i>`, `world-sim` or `vision-stub`.
    pub target: String,
    /// Seconds from the start of the run.
    pub at_s: f64,
    /// Stall and corrupt: how long (s).
    pub duration_s: Option<f64>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FaultError {
    #[error("{option} {value:?}: {reason}")]
    Invalid {
        option: &'static str,
        value: String,
        reason: String,
    },
}

fn invalid(option: &'static str, value: &str, reason: impl Into<String>) -> FaultError {
    FaultError::Invalid {
        option,
        value: value.to_string(),
        reason: reason.into(),
    }
}

fn seconds(option: &'static str, whole: &str, text: &str, what: &str) -> Result<f64, FaultError> {
    let v: f64 = text.parse().map_err(|_| {
        invalid(
            option,
            whole,
            format!("{what} {text:?} is not a number of seconds"),
        )
    })?;
    if !v.is_finite() || v < 0.0 {
        return Err(invalid(
            option,
            whole,
            format!("{what} must be a finite, non-negative number of seconds"),
        ));
    }
    Ok(v)
}

/// Checks that `name` is a process of a run with `robots` robots.
fn check_target(
    option: &'static str,
    whole: &str,
    name: &str,
    robots: usize,
    agents_only: bool,
) -> Result<(), FaultError> {
    if let Some(index) = name.strip_prefix("robot-") {
        let i: usize = index
            .parse()
            .map_err(|_| invalid(option, whole, format!("{name:?} is not robot-<index>")))?;
        if i >= robots {
            return Err(invalid(
                option,
                whole,
                format!(
                    "robot index {i} is out of range: the run has robots 0 to {}",
                    robots - 1
                ),
            ));
        }
        return Ok(());
    }
    if !agents_only && (name == "world-sim" || name == "vision-stub") {
        return Ok(());
    }
    let allowed = if agents_only {
        "robot-<i>"
    } else {
        "robot-<i>, world-sim or vision-stub"
    };
    Err(invalid(
        option,
        whole,
        format!("unknown target {name:?}: use {allowed}"),
    ))
}

/// `NAME@T`
pub fn parse_kill(value: &str, robots: usize) -> Result<FaultSpec, FaultError> {
    let (name, at) = value
        .split_once('@')
        .ok_or_else(|| invalid("--kill", value, "expected NAME@T, e.g. robot-1@5"))?;
    check_target("--kill", value, name, robots, false)?;
    Ok(FaultSpec {
        kind: FaultKind::Kill,
        target: name.to_string(),
        at_s: seconds("--kill", value, at, "T")?,
        duration_s: None,
    })
}

/// `NAME@T:D` for `--stall`, `robot-<i>@T:D` for `--corrupt`.
pub fn parse_timed(
    option: &'static str,
    kind: FaultKind,
    value: &str,
    robots: usize,
) -> Result<FaultSpec, FaultError> {
    let (name, times) = value
        .split_once('@')
        .ok_or_else(|| invalid(option, value, "expected NAME@T:D, e.g. robot-1@5:2"))?;
    let (at, duration) = times.split_once(':').ok_or_else(|| {
        invalid(
            option,
            value,
            "expected NAME@T:D (start T and duration D in seconds)",
        )
    })?;
    check_target(option, value, name, robots, kind == FaultKind::Corrupt)?;
    let duration = seconds(option, value, duration, "D")?;
    if duration <= 0.0 {
        return Err(invalid(option, value, "D must be positive"));
    }
    Ok(FaultSpec {
        kind,
        target: name.to_string(),
        at_s: seconds(option, value, at, "T")?,
        duration_s: Some(duration),
    })
}

/// `SEED[:K]`: K (default 1) agents killed at seeded random times between 3 s and 15 s (or
/// half the time limit, if shorter), never leaving fewer than 3 alive.
pub fn parse_chaos(
    value: &str,
    robots: usize,
    time_limit_s: f64,
    already_killed: usize,
) -> Result<Vec<FaultSpec>, FaultError> {
    let (seed, count) = match value.split_once(':') {
        Some((s, k)) => (s, k),
        None => (value, "1"),
    };
    let seed: u64 = seed
        .parse()
        .map_err(|_| invalid("--chaos", value, "SEED must be an unsigned integer"))?;
    let count: usize = count
        .parse()
        .map_err(|_| invalid("--chaos", value, "K must be an unsigned integer"))?;
    let killable = robots.saturating_sub(3 + already_killed);
    if count > killable {
        return Err(invalid(
            "--chaos",
            value,
            format!(
                "{count} kills would leave fewer than 3 of {robots} robots alive (at most {killable})"
            ),
        ));
    }
    // xorshift64*: small, stable across crate versions, seeded: the same SEED gives the same
    // faults forever.
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        state.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    let mut victims: Vec<usize> = (0..robots).collect();
    let mut faults = Vec::new();
    // Kills land while the team is carrying the object: after the cage can have formed (3 s)
    // and before a typical transport ends (the shipped scenarios reach their goals in about
    // 17-22 s), so that every kill is a fault the team must survive, not one after the goal.
    let window = (time_limit_s * 0.5 - 3.0).clamp(1.0, 12.0);
    for _ in 0..count {
        let pick = (next() % victims.len() as u64) as usize;
        let victim = victims.swap_remove(pick);
        let at = 3.0 + (next() >> 11) as f64 / (1u64 << 53) as f64 * window;
        faults.push(FaultSpec {
            kind: FaultKind::Kill,
            target: format!("robot-{victim}"),
            at_s: (at * 100.0).round() / 100.0,
            duration_s: None,
        });
    }
    Ok(faults)
}

/// What the launcher does to a fault's target when its time comes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Injection {
    /// SIGKILL (a kill fault).
    Kill,
    /// SIGSTOP (a stall fault begins).
    Stop,
    /// SIGCONT (a stall fault ends): not a new fault.
    Resume,
    /// Nothing to send: vision-stub injects a corruption itself; the launcher only notes when
    /// it starts.
    Watch,
}

impl Injection {
    /// The signal to send the target, if any.
    pub fn signal(self) -> Option<i32> {
        match self {
            Self::Kill => Some(libc::SIGKILL),
            Self::Stop => Some(libc::SIGSTOP),
            Self::Resume => Some(libc::SIGCONT),
            Self::Watch => None,
        }
    }

    /// Does this injection start fault (rather than end one)?
    pub fn starts_fault(self) -> bool {
        self != Self::Resume
    }
}

/// One injection due at a time of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Due {
    /// Run time (s) from which it is due.
    pub at_s: f64,
    /// Its fault's index in the run's fault list (and in `faults.json`).
    pub fault: usize,
    pub injection: Injection,
}

/// The run's faults as injections in time order: a stall is a SIGSTOP and, `duration_s`
/// later, its SIGCONT.
#[derive(Debug, Clone, Default)]
pub struct FaultSchedule {
    pending: std::collections::VecDeque<Due>,
}

impl FaultSchedule {
    pub fn new(faults: &[FaultSpec]) -> Self {
        let mut pending = Vec::new();
        for (fault, f) in faults.iter().enumerate() {
            let at = |at_s: f64, injection| Due {
                at_s,
                fault,
                injection,
            };
            match f.kind {
                FaultKind::Kill => pending.push(at(f.at_s, Injection::Kill)),
                FaultKind::Stall => {
                    pending.push(at(f.at_s, Injection::Stop));
                    let end = f.at_s + f.duration_s.unwrap_or(1.0);
                    pending.push(at(end, Injection::Resume));
                }
                FaultKind::Corrupt => pending.push(at(f.at_s, Injection::Watch)),
            }
        }
        // Stable: injections due at the same time keep the order of the fault list.
        pending.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Self {
            pending: pending.into(),
        }
    }

    /// The next injection due at run time `elapsed_s`, taken off the schedule.
    pub fn next_due(&mut self, elapsed_s: f64) -> Option<Due> {
        if self.pending.front()?.at_s > elapsed_s {
            return None;
        }
        self.pending.pop_front()
    }

    /// Is every injection done?
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// Until when (monotonic ns) a launcher turn taken at `now_ns`, run time `elapsed_s`, may
    /// wait: `longest` from now, or earlier when the next injection is due sooner, so a fault
    /// is injected at its time rather than at the next wake-up that happens to come.
    pub fn wait_deadline_ns(&self, now_ns: u64, elapsed_s: f64, longest: Duration) -> u64 {
        let longest_ns = now_ns.saturating_add(longest.as_nanos() as u64);
        let Some(next) = self.pending.front() else {
            return longest_ns;
        };
        let due_in_ns = ((next.at_s - elapsed_s).max(0.0) * 1e9).round() as u64;
        longest_ns.min(now_ns.saturating_add(due_in_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kill_and_stall_options_parse_and_name_bad_parts() {
        let k = parse_kill("robot-2@4.5", 5).unwrap();
        assert_eq!((k.target.as_str(), k.at_s), ("robot-2", 4.5));
        assert!(parse_kill("world-sim@1", 3).is_ok());
        assert!(
            parse_kill("robot-5@1", 5)
                .unwrap_err()
                .to_string()
                .contains("out of range")
        );
        assert!(parse_kill("robot-1", 5).is_err());
        assert!(
            parse_kill("sim@1", 5)
                .unwrap_err()
                .to_string()
                .contains("unknown target")
        );
        let s = parse_timed("--stall", FaultKind::Stall, "robot-0@2:1.5", 4).unwrap();
        assert_eq!(s.duration_s, Some(1.5));
        assert!(parse_timed("--corrupt", FaultKind::Corrupt, "world-sim@2:1", 4).is_err());
    }

    #[test]
    fn chaos_is_reproducible_and_never_goes_below_three() {
        let a = parse_chaos("7:2", 6, 60.0, 0).unwrap();
        assert_eq!(a, parse_chaos("7:2", 6, 60.0, 0).unwrap());
        assert_ne!(a, parse_chaos("8:2", 6, 60.0, 0).unwrap());
        assert_ne!(a[0].target, a[1].target);
        assert!(parse_chaos("7:3", 5, 60.0, 0).is_err());
        assert!(parse_chaos("7:1", 4, 60.0, 1).is_err());
    }

    fn spec(kind: FaultKind, target: &str, at_s: f64, duration_s: Option<f64>) -> FaultSpec {
        FaultSpec {
            kind,
            target: target.to_string(),
            at_s,
            duration_s,
        }
    }

    fn drain(schedule: &mut FaultSchedule, t: f64) -> Vec<(usize, Injection)> {
        std::iter::from_fn(|| schedule.next_due(t))
            .map(|d| (d.fault, d.injection))
            .collect()
    }

    #[test]
    fn the_schedule_yields_each_injection_once_when_its_time_comes() {
        let faults = [
            spec(FaultKind::Kill, "robot-2", 6.0, None),
            spec(FaultKind::Corrupt, "robot-0", 2.0, Some(1.0)),
        ];
        let mut schedule = FaultSchedule::new(&faults);
        assert_eq!(drain(&mut schedule, 1.99), []);
        assert_eq!(drain(&mut schedule, 2.0), [(1, Injection::Watch)]);
        assert_eq!(drain(&mut schedule, 5.0), []);
        assert!(!schedule.is_empty());
        assert_eq!(drain(&mut schedule, 7.0), [(0, Injection::Kill)]);
        assert_eq!(drain(&mut schedule, 100.0), []);
        assert!(schedule.is_empty());
    }

    #[test]
    fn a_stall_is_a_stop_then_a_resume_after_its_duration() {
        let faults = [spec(FaultKind::Stall, "robot-1", 10.0, Some(1.5))];
        let mut schedule = FaultSchedule::new(&faults);
        assert_eq!(drain(&mut schedule, 11.0), [(0, Injection::Stop)]);
        assert_eq!(drain(&mut schedule, 11.49), []);
        assert_eq!(drain(&mut schedule, 11.5), [(0, Injection::Resume)]);
        assert_eq!(Injection::Stop.signal(), Some(libc::SIGSTOP));
        assert_eq!(Injection::Resume.signal(), Some(libc::SIGCONT));
        assert!(!Injection::Resume.starts_fault());
        assert!(Injection::Watch.starts_fault() && Injection::Watch.signal().is_none());
    }

    #[test]
    fn a_turn_waits_no_longer_than_until_the_next_injection_is_due() {
        let longest = Duration::from_millis(20);
        let faults = [spec(FaultKind::Stall, "robot-1", 10.0, Some(1.5))];
        let mut schedule = FaultSchedule::new(&faults);
        let now = 1_000_000_000;
        // Far from the fault: the supervision period bounds the wait.
        assert_eq!(
            schedule.wait_deadline_ns(now, 5.0, longest),
            now + 20_000_000
        );
        // 3 ms before the stop: the wait ends at its time.
        assert_eq!(
            schedule.wait_deadline_ns(now, 9.997, longest),
            now + 3_000_000
        );
        // Overdue: no wait.
        assert_eq!(schedule.wait_deadline_ns(now, 10.5, longest), now);
        assert_eq!(drain(&mut schedule, 10.5), [(0, Injection::Stop)]);
        // Then the resume, 1.5 s later, bounds the wait.
        assert_eq!(
            schedule.wait_deadline_ns(now, 11.495, longest),
            now + 5_000_000
        );
        assert_eq!(drain(&mut schedule, 11.5), [(0, Injection::Resume)]);
        assert_eq!(
            schedule.wait_deadline_ns(now, 11.5, longest),
            now + 20_000_000
        );
    }

    #[test]
    fn injections_come_in_time_order_and_ties_keep_the_fault_order() {
        let faults = [
            spec(FaultKind::Kill, "robot-4", 16.0, None),
            spec(FaultKind::Stall, "robot-1", 4.0, Some(8.0)),
            spec(FaultKind::Kill, "robot-0", 12.0, None),
            spec(FaultKind::Kill, "world-sim", 4.0, None),
        ];
        let mut schedule = FaultSchedule::new(&faults);
        assert_eq!(
            drain(&mut schedule, 20.0),
            [
                (1, Injection::Stop),
                (3, Injection::Kill),
                (1, Injection::Resume),
                (2, Injection::Kill),
                (0, Injection::Kill),
            ]
        );
    }
}
