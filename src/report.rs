//! What a run writes: `report.json` and `trace.csv` (docs/architecture.md, section 6). Every
//! reader of report.json deserializes [`Report`].

use std::io::Write;
use std::path::Path;

use caging_runtime::rt_loop::{LoopHistograms, Percentiles};
use caging_runtime::stats::WorldSimStats;
use serde::{Deserialize, Serialize};

use crate::faults::FaultKind;

/// How the group keeps time (docs/architecture.md, section 3).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum RunMode {
    /// Every process on the monotonic clock at its own rate.
    #[default]
    Realtime,
    /// Deterministic: each tick waits for every answer, and runs as fast as the CPU allows.
    Lockstep,
}

/// How a run ended (the rules are in `crate::outcome`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    GoalReached,
    Timeout,
    ClosureLost,
    Aborted,
    /// The living robots cannot cage the object at the derived margins (the feasibility test,
    /// docs/architecture.md §4.9).
    Infeasible,
    /// The team stopped getting anywhere: neither its widest pair's overlap nor the object's
    /// distance to the goal improved for a derived window (`crate::outcome::StuckWatch`).
    Stuck,
}

impl Outcome {
    /// The name report.json gives it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::GoalReached => "goal_reached",
            Self::Timeout => "timeout",
            Self::ClosureLost => "closure_lost",
            Self::Aborted => "aborted",
            Self::Infeasible => "infeasible",
            Self::Stuck => "stuck",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct ClosureStats {
    /// Sim time (s) at which every alive agent first claimed closure.
    pub first_established_s: Option<f64>,
    /// Share of monitored ticks on which every alive agent claimed closure.
    pub claimed_fraction: f64,
    /// Share of monitored ticks on which the truth monitor found the object caged.
    pub true_fraction: f64,
    /// From first closure to the end (or goal): share of monitored ticks truly caged.
    pub true_fraction_since_first: f64,
    /// Ticks where the team claimed closure but the truth monitor disagreed.
    pub soundness_violations: u64,
    /// Sim times (s) of the first few violations.
    pub violation_times_s: Vec<f64>,
    pub monitored_ticks: u64,
    /// Truth is checked on every this-many-th physics tick.
    pub monitor_every_ticks: u64,
    /// Share of SE(2)-checked ticks on which the SE(2) check found the object caged even when
    /// free to rotate as well as translate (sound: a checked tick is never SE(2)-caged when
    /// it is not caged at its orientation).
    #[serde(default)]
    pub se2_true_fraction: f64,
    /// From first closure to the end (or goal): share of SE(2)-checked ticks caged in SE(2).
    #[serde(default)]
    pub se2_true_fraction_since_first: f64,
    /// Monitored ticks the SE(2) check ran on (every `se2_resolution.every_monitored_ticks`-th).
    #[serde(default)]
    pub se2_checked_ticks: u64,
    /// Of them, those from first closure to the goal (the denominator of
    /// `se2_true_fraction_since_first`).
    #[serde(default)]
    pub se2_checked_ticks_since_first: u64,
    /// Due ticks a realtime run did not check: its SE(2) worker was too far behind (the
    /// newest due tick replaces the oldest waiting one). 0 in lockstep and `caging report`,
    /// which check every due tick.
    #[serde(default)]
    pub se2_skipped_ticks: u64,
    /// Orientation slices a check built, on average over the checked ticks and at most: the
    /// check's cost (0 when the tube certificate decided, or the object was not caged at its
    /// orientation).
    #[serde(default)]
    pub se2_slices_built_mean: f64,
    #[serde(default)]
    pub se2_slices_built_max: u64,
    /// The SE(2) check's orientation resolution.
    #[serde(default)]
    pub se2_resolution: Se2Resolution,
    /// SE(2)-checked ticks on which the team claimed closure but the check did not certify a
    /// cage under rotation: the object could have turned and slid out of the claimed cage (the
    /// full-rotation mode's goal is 0). The check is sound, not complete: a tick counted here
    /// may still be a cage narrower than the check's resolution.
    #[serde(default)]
    pub se2_escapes_while_claimed: u64,
    /// Sim times (s) of the first few of them.
    #[serde(default)]
    pub se2_escape_times_s: Vec<f64>,
    /// The first time, after first closure and before the goal, the truth monitor found the
    /// object uncaged (a removed body's stretch excused), and what the agents read then.
    #[serde(default)]
    pub first_opening: Option<Opening>,
    /// The start of the last such uncaged stretch: the one a `closure_lost` run ended in.
    #[serde(default)]
    pub last_opening: Option<Opening>,
}

/// A tick on which the object became uncaged, with the agents' view of it: who had stopped
/// claiming, and which ring pair read widest.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Opening {
    /// Sim time (s).
    pub t_s: f64,
    /// Running robots whose newest status did not claim closure (every robot claiming: a
    /// soundness violation).
    pub not_claiming: Vec<String>,
    /// The widest ring pair in the agents' statuses, `robot-i/robot-j` (None: no agent tested
    /// a pair).
    pub widest_pair: Option<String>,
    /// Its G (m) as robot i read it; it claims the pair at G ≤ δ1.
    pub widest_g_m: Option<f64>,
    /// The widest pair of neighbours in bearing order about the object at the true poses
    /// (`robot-i/robot-j`), and its G (m) there at the true orientation: the agents' reading
    /// can be off by their perception error, so this says how far the cage really opened.
    #[serde(default)]
    pub true_widest_pair: Option<String>,
    #[serde(default)]
    pub true_widest_g_m: Option<f64>,
}

impl Opening {
    /// "at 5.67 s, robot-1 and robot-2 not claiming, the widest pair robot-1/robot-2 reading
    /// G = -0.010 m (claim threshold delta1 = -0.017 m)".
    pub fn describe(&self, delta1: f64) -> String {
        let claims = match self.not_claiming.as_slice() {
            [] => "every robot claiming".to_string(),
            [one] => format!("{one} not claiming"),
            [init @ .., last] => format!("{} and {last} not claiming", init.join(", ")),
        };
        let pair = match (&self.widest_pair, self.widest_g_m) {
            (Some(pair), Some(g)) => format!(
                ", the widest pair {pair} reading G = {g:.3} m (claim threshold delta1 = \
                 {delta1:.3} m)"
            ),
            _ => String::new(),
        };
        let truth = match (&self.true_widest_pair, self.true_widest_g_m) {
            (Some(pair), Some(g)) => format!("; at the true poses {pair} reads G = {g:.4} m"),
            _ => String::new(),
        };
        format!("at {:.2} s, {claims}{pair}{truth}", self.t_s)
    }
}

/// Resolution of the SE(2) truth check: K orientation slices of width w, each C-obstacle
/// eroded by ε = 2ρ·sin(w/4) (ρ the object's circumradius about its reference point).
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct Se2Resolution {
    pub slices: usize,
    pub slice_width_deg: f64,
    /// ε (m): gaps narrower than about 2ε may be read as open (never the other way).
    pub margin_m: f64,
    /// The check runs on every this-many-th monitored tick.
    #[serde(default)]
    pub every_monitored_ticks: u64,
}

impl Se2Resolution {
    pub fn new(slices: usize, circumradius: f64, every_monitored_ticks: u64) -> Self {
        Self {
            slices,
            slice_width_deg: 360.0 / slices.max(1) as f64,
            margin_m: caging_core::se2::slice_margin(circumradius, slices),
            every_monitored_ticks,
        }
    }
}

/// Ticks on which the truth broke an assumption the agents' guarantee rests on.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct AssumptionBreaches {
    /// The bound the agents assume (`controller.object_omega_max_rps`).
    pub omega_max_rps: f64,
    /// Physics ticks observed with the object's true |ω| above the bound.
    pub ticks: u64,
    /// Sim times (s) of the first few.
    pub first_times_s: Vec<f64>,
    /// Largest true |ω| observed (rad/s).
    pub max_abs_omega_rps: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct AgentEntry {
    pub name: String,
    pub period_ms: f64,
    pub budget_ms: f64,
    pub cycles: u64,
    pub overruns: u64,
    pub compute_us: Percentiles,
    pub wake_late_us: Percentiles,
    pub rejected_samples: u64,
    /// `stats_file` when the agent wrote its histograms at exit, `last_status` when it died
    /// and only its last heartbeat is known (then p50/p99 are absent: 0).
    pub source: String,
    pub final_mode: String,
    /// Compute and wake-lateness histograms (doubling buckets), when the agent wrote them.
    #[serde(default)]
    pub histograms: LoopHistograms,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct LatencyStats {
    /// Truth stamp → Control received, µs.
    pub truth_to_control_us: Percentiles,
    pub samples: u64,
    /// Where the receive time was taken.
    pub measured_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FaultRecord {
    pub kind: FaultKind,
    pub target: String,
    pub at_s: f64,
    pub duration_s: Option<f64>,
    /// Worst over the observers (neighbours for an agent; every agent for world-sim or
    /// vision-stub, reaching SafeStop): time from injection until they showed it.
    pub detected_after_ms: Option<f64>,
    /// From injection until the team claimed closure again.
    pub recaged_after_s: Option<f64>,
    /// Truth monitor: caged on every monitored tick from injection to the end of the run.
    pub caged_throughout: bool,
    /// Largest distance the object moved (m) between injection and re-caging.
    pub object_moved_before_recaged_m: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ProcessEntry {
    pub name: String,
    pub pid: i32,
    pub exit: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    pub outcome: Outcome,
    pub exit_code: i32,
    pub reason: String,
    pub run_id: String,
    #[serde(default)]
    pub mode: RunMode,
    pub wall_time_s: f64,
    pub sim_time_s: f64,
    pub time_to_goal_s: Option<f64>,
    pub final_distance_to_goal_m: f64,
    pub closure: ClosureStats,
    /// The object's true angular speed against `controller.object_omega_max_rps`.
    #[serde(default)]
    pub assumption_breaches: AssumptionBreaches,
    pub agents: Vec<AgentEntry>,
    pub latency: LatencyStats,
    pub faults: Vec<FaultRecord>,
    pub processes: Vec<ProcessEntry>,
    /// Shared-memory files of the run still in /dev/shm after cleanup (should be empty).
    pub leftover_shm: Vec<String>,
    /// What world-sim wrote at exit (its `--stats-out` file), if it did.
    pub world_sim: Option<WorldSimStats>,
    pub vision_stub: Option<serde_json::Value>,
    pub scenario: serde_json::Value,
}

/// Where a run folder keeps its [`CpuTable`] (beside report.json; also attached to the
/// recording under this name).
pub const CPU_FILE: &str = "cpu.json";

/// A run's per-process CPU table (`cpu.json`): what each process of the group used (user +
/// system), per thread where the process reported its threads at exit.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CpuTable {
    pub processes: Vec<ProcessCpuRow>,
    /// Every process of the group, the launcher included.
    pub group_total_s: f64,
    /// `group_total_s` per simulated second (1.0 = one core busy all the time, in realtime);
    /// `None` when world-sim wrote no stats.
    pub group_per_sim_s: Option<f64>,
}

impl CpuTable {
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self)?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProcessCpuRow {
    pub name: String,
    pub user_s: f64,
    pub system_s: f64,
    /// Threads alive when the process measured itself at exit (empty when it did not).
    #[serde(default)]
    pub threads: Vec<caging_runtime::stats::ThreadCpu>,
}

impl Report {
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self)?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
    }
}

/// One row of `trace.csv`.
#[derive(Debug, Clone)]
pub struct TraceRow {
    pub t: f64,
    pub object: [f64; 3],
    pub robots: Vec<TraceRobot>,
    /// The truth monitor's verdict on this tick.
    pub caged: bool,
    /// The SE(2) check's verdict (caged even if the object may rotate), on the ticks it ran.
    pub se2_caged: Option<bool>,
}

#[derive(Debug, Clone, Copy)]
pub struct TraceRobot {
    pub pose: [f64; 3],
    pub alive: bool,
    pub mode: &'static str,
    pub closed: bool,
}

pub fn write_trace(path: &Path, robots: usize, rows: &[TraceRow]) -> anyhow::Result<()> {
    let file = std::fs::File::create(path)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    write!(out, "t,obj_x,obj_y,obj_th")?;
    for i in 0..robots {
        write!(
            out,
            ",r{i}_x,r{i}_y,r{i}_th,r{i}_alive,r{i}_mode,r{i}_closed"
        )?;
    }
    writeln!(out, ",true_caged,se2_caged")?;
    for row in rows {
        write!(
            out,
            "{:.4},{:.6},{:.6},{:.6}",
            row.t, row.object[0], row.object[1], row.object[2]
        )?;
        for r in &row.robots {
            write!(
                out,
                ",{:.6},{:.6},{:.6},{},{},{}",
                r.pose[0],
                r.pose[1],
                r.pose[2],
                u8::from(r.alive),
                r.mode,
                u8::from(r.closed)
            )?;
        }
        // An empty se2_caged cell: the SE(2) check did not run on that tick.
        match row.se2_caged {
            Some(se2) => writeln!(out, ",{},{}", u8::from(row.caged), u8::from(se2))?,
            None => writeln!(out, ",{},", u8::from(row.caged))?,
        }
    }
    out.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_opening_names_every_robot_not_claiming_and_the_widest_pair() {
        let opening = |names: &[&str], pair: Option<(&str, f64)>| Opening {
            t_s: 5.674,
            not_claiming: names.iter().map(|n| n.to_string()).collect(),
            widest_pair: pair.map(|(p, _)| p.to_string()),
            widest_g_m: pair.map(|(_, g)| g),
            true_widest_pair: None,
            true_widest_g_m: None,
        };
        assert_eq!(
            opening(
                &["robot-1", "robot-2", "robot-4"],
                Some(("robot-1/robot-2", -0.0103))
            )
            .describe(-0.0167),
            "at 5.67 s, robot-1, robot-2 and robot-4 not claiming, the widest pair \
             robot-1/robot-2 reading G = -0.010 m (claim threshold delta1 = -0.017 m)"
        );
        assert_eq!(
            opening(&[], None).describe(-0.0167),
            "at 5.67 s, every robot claiming"
        );
        let truth = Opening {
            true_widest_pair: Some("robot-4/robot-3".to_string()),
            true_widest_g_m: Some(0.00031),
            ..opening(&["robot-3"], None)
        };
        assert_eq!(
            truth.describe(-0.0167),
            "at 5.67 s, robot-3 not claiming; at the true poses robot-4/robot-3 reads G = 0.0003 m"
        );
    }

    #[test]
    fn an_outcome_prints_as_report_json_names_it() {
        for outcome in [
            Outcome::GoalReached,
            Outcome::Timeout,
            Outcome::ClosureLost,
            Outcome::Aborted,
            Outcome::Infeasible,
            Outcome::Stuck,
        ] {
            assert_eq!(
                serde_json::to_value(outcome).unwrap(),
                serde_json::Value::from(outcome.as_str())
            );
        }
    }
}
