//! `caging campaign`: N scenarios drawn from a documented, seeded distribution
//! ([`generate::DISTRIBUTION_HELP`]), each written as a TOML file and run in lockstep as its own
//! `caging run` (the soak's child runner); prints and writes the success rate, the failures by
//! cause and a plot of success against team size and noise.

pub mod generate;
mod plot;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use caging_runtime::shutdown;
use serde::{Deserialize, Serialize};

use crate::exit_code::{INTERNAL, RUN_FAILED, SUCCESS, USAGE};
use crate::outputs::{FolderLock, LOCK_FILE};
use crate::report::{ProcessEntry, RunMode};
use crate::soak::{ChildEnd, LauncherChild, hang_limit, leftovers};
use generate::{Distribution, Draw, Fixups, TrialParams};

/// World-sim's wait for an agent's answer to a tick before counting it lost (ms), for the
/// trials: well below the launcher's stall limit, far above any scheduling delay.
const TRIAL_STEP_DEADLINE_MS: &str = "20000";

/// How long trials still running at Ctrl-C get to stop and write their reports.
const INTERRUPT_GRACE: Duration = Duration::from_secs(30);

#[derive(Debug, clap::Args)]
#[command(after_help = generate::DISTRIBUTION_HELP)]
pub struct CampaignArgs {
    /// Number of scenarios to draw and run.
    #[arg(long = "random", value_name = "N",
          value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub trials: u64,
    /// Seed of the distribution: the same seed draws the same scenarios.
    #[arg(long, value_name = "S")]
    pub seed: u64,
    /// Campaign folder (must not exist or be empty): scenarios/trial-K.toml, runs/trial-K/,
    /// campaign.json, summary.txt, success.svg (default: runs/campaign-S-N).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Trials run at once (each is a whole process group).
    #[arg(long, value_name = "J", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..=64))]
    pub jobs: u64,
    /// Team sizes to draw from, MIN..=MAX (3 to 64).
    #[arg(long, value_name = "MIN..=MAX", default_value = "3..=64", value_parser = parse_robots)]
    pub robots: std::ops::RangeInclusive<usize>,
    /// Time limit of every trial (s), instead of the one derived from its distances.
    #[arg(long, value_name = "S", value_parser = parse_time_limit)]
    pub time_limit: Option<f64>,
    /// Exit 1 below this success rate (0 to 1; the goal is 0.98).
    #[arg(long, value_name = "RATE", default_value_t = 0.98, value_parser = parse_rate)]
    pub require: f64,
    /// Keep each trial's run.mcap and trace.csv (by default they are deleted once its report
    /// is read: rerunning the trial's TOML in lockstep rebuilds them exactly).
    #[arg(long)]
    pub keep_recordings: bool,
    /// Only write every trial's scenarios/trial-K.toml and exit, running nothing (to rerun
    /// one trial alone: `caging run DIR/scenarios/trial-K.toml --mode lockstep`).
    #[arg(long, conflicts_with_all = ["jobs", "require", "keep_recordings"])]
    pub scenarios_only: bool,
}

impl CampaignArgs {
    fn distribution(&self) -> Distribution {
        Distribution {
            robots: self.robots.clone(),
            time_limit_s: self.time_limit,
        }
    }
}

fn parse_robots(text: &str) -> Result<std::ops::RangeInclusive<usize>, String> {
    let (lo, hi) = text
        .split_once("..=")
        .or_else(|| text.split_once(".."))
        .map_or((text, text), |(a, b)| (a, b));
    let parse = |v: &str| {
        v.trim()
            .parse::<usize>()
            .map_err(|_| format!("`{v}` is not a whole number (give MIN..=MAX, e.g. 3..=8)"))
    };
    let (lo, hi) = (parse(lo)?, parse(hi)?);
    let max = caging_core::MAX_ROBOTS;
    if lo < 3 || hi > max || lo > hi {
        return Err(format!(
            "{lo}..={hi}: team sizes must satisfy 3 <= MIN <= MAX <= {max}"
        ));
    }
    Ok(lo..=hi)
}

fn parse_time_limit(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 3600.0 => Ok(v),
        _ => Err(format!(
            "`{text}` is not a time limit: give seconds, above 0 and at most 3600"
        )),
    }
}

fn parse_rate(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("`{text}` is not a rate: give a number from 0 to 1")),
    }
}

/// What the campaign reads of a trial's report.json: only these fields, and the outcome as a
/// string, so reports with outcomes this build does not know still count (under their name).
#[derive(Debug, Deserialize)]
struct TrialReport {
    outcome: String,
    #[serde(default)]
    reason: String,
    exit_code: i32,
    run_id: String,
    sim_time_s: f64,
    closure: TrialClosure,
    #[serde(default)]
    processes: Vec<ProcessEntry>,
}

#[derive(Debug, Deserialize)]
struct TrialClosure {
    first_established_s: Option<f64>,
    claimed_fraction: f64,
    true_fraction_since_first: f64,
    soundness_violations: u64,
}

/// One trial as campaign.json records it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialResult {
    pub index: u64,
    /// Relative to the campaign folder; `caging run` reruns it alone.
    pub scenario: String,
    pub run_dir: String,
    pub params: TrialParams,
    /// The report's outcome, "no_report" or "hung".
    pub outcome: String,
    pub reason: String,
    /// `success`, or what the failure counts under: the outcome (`timeout`, `infeasible`,
    /// `stuck`, `closure_lost`, `aborted`, ...), or
    /// `goal_reached_not_caged_throughout`, `goal_reached_with_soundness_violations`,
    /// `stalled` (lockstep's simulated time stood still: a process stopped answering),
    /// `no_report`, `hung`.
    pub cause: String,
    pub success: bool,
    pub exit_code: Option<i32>,
    pub sim_time_s: Option<f64>,
    pub wall_time_s: f64,
    pub first_closure_s: Option<f64>,
    pub claimed_fraction: Option<f64>,
    pub true_fraction_since_first: Option<f64>,
    pub soundness_violations: Option<u64>,
    pub leftover_shm: Vec<String>,
    pub leftover_processes: Vec<String>,
}

impl TrialResult {
    /// Trial `index` as the campaign knows it before reading its report (or without one).
    fn unread(index: u64, params: TrialParams, outcome: &str, reason: &str, end: ChildEnd) -> Self {
        let name = trial_name(index);
        Self {
            index,
            scenario: format!("scenarios/{name}.toml"),
            run_dir: format!("runs/{name}"),
            params,
            outcome: outcome.to_string(),
            reason: reason.to_string(),
            cause: String::new(),
            success: false,
            exit_code: end.exit_code,
            sim_time_s: None,
            wall_time_s: end.wall_s,
            first_closure_s: None,
            claimed_fraction: None,
            true_fraction_since_first: None,
            soundness_violations: None,
            leftover_shm: Vec::new(),
            leftover_processes: Vec::new(),
        }
    }
}

/// The trials of one range of a drawn value.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Bin {
    pub label: String,
    pub trials: u64,
    pub successes: u64,
    pub mean_wall_time_s: Option<f64>,
}

impl Bin {
    pub fn success_rate(&self) -> Option<f64> {
        (self.trials > 0).then(|| self.successes as f64 / self.trials as f64)
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Cause {
    pub count: u64,
    /// Each distinct reason the reports gave, with how often.
    pub reasons: BTreeMap<String, u64>,
    pub trials: Vec<u64>,
}

/// campaign.json.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CampaignSummary {
    pub seed: u64,
    pub requested: u64,
    /// Trials that ran to their own end (counted below).
    pub completed: u64,
    /// Ctrl-C stopped the campaign: these trials were cut short and are not counted.
    pub interrupted: Vec<u64>,
    pub robots: String,
    pub time_limit_s: Option<f64>,
    pub successes: u64,
    pub success_rate: f64,
    /// Failures by cause; with `successes` they add up to `completed`.
    pub failures: BTreeMap<String, Cause>,
    pub generator_fixups: Fixups,
    pub by_robots: Vec<Bin>,
    pub by_noise: Vec<Bin>,
    pub mean_wall_time_s: Option<f64>,
    pub leftovers: u64,
    pub distribution: String,
    pub trials: Vec<TrialResult>,
}

/// `caging campaign`: its exit code (0 when the success rate reaches `--require`, 1 below it
/// or when interrupted, 2 for bad arguments or folder, 70 when the campaign itself failed).
pub fn main(args: CampaignArgs) -> u8 {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/campaign-{}-{}", args.seed, args.trials)));
    let _folder = match prepare_folder(&out, args.scenarios_only) {
        Ok(lock) => lock,
        Err(e) => {
            eprintln!("caging campaign: {e}");
            return USAGE;
        }
    };
    if args.scenarios_only {
        return match write_scenarios(&args, &out) {
            Ok(()) => SUCCESS,
            Err(e) => {
                eprintln!("caging campaign: {e:#}");
                INTERNAL
            }
        };
    }
    if let Err(e) = shutdown::install_termination_handler() {
        eprintln!("caging campaign: cannot install the signal handler: {e}");
        return INTERNAL;
    }
    match run(&args, &out) {
        Ok(summary) => {
            if !summary.interrupted.is_empty() || summary.success_rate < args.require {
                RUN_FAILED
            } else {
                SUCCESS
            }
        }
        Err(e) => {
            eprintln!("caging campaign: {e:#}");
            INTERNAL
        }
    }
}

/// Holds the campaign folder (two campaigns given one folder would overwrite each other's
/// trials) and makes its parts; refuses a folder that holds anything but its lock.
fn prepare_folder(out: &Path, scenarios_only: bool) -> Result<FolderLock, String> {
    let lock = FolderLock::acquire(out).map_err(|e| format!("{:#}", anyhow::Error::new(e)))?;
    let empty = std::fs::read_dir(out)
        .map_err(|e| format!("cannot read the campaign folder {}: {e}", out.display()))?
        .filter_map(Result::ok)
        .all(|entry| entry.file_name() == LOCK_FILE);
    if !empty {
        return Err(format!(
            "the campaign folder {} exists and is not empty: give a new --out or remove it",
            out.display()
        ));
    }
    let subs: &[&str] = if scenarios_only {
        &["scenarios"]
    } else {
        &["scenarios", "runs", "logs"]
    };
    for sub in subs {
        std::fs::create_dir_all(out.join(sub))
            .map_err(|e| format!("cannot create {}: {e}", out.join(sub).display()))?;
    }
    Ok(lock)
}

/// `--scenarios-only`: the campaign's trials as TOML files, drawn exactly as a run draws them.
fn write_scenarios(args: &CampaignArgs, out: &Path) -> anyhow::Result<()> {
    let dist = args.distribution();
    for index in 0..args.trials {
        write_trial(out, args.seed, index, &dist)?;
    }
    let folder = out.join("scenarios");
    eprintln!(
        "campaign: wrote {} scenario(s) of seed {} to {} (rerun one: caging run {}/trial-K.toml \
         --mode lockstep)",
        args.trials,
        args.seed,
        folder.display(),
        folder.display()
    );
    Ok(())
}

/// The TOML a trial is written as: the scenario with its `[controller]` table left out, so
/// every controller key keeps the default (or derived) value of the build that reruns it.
pub fn scenario_toml(draw: &Draw, index: u64, seed: u64) -> String {
    let mut text = format!(
        "# caging campaign --seed {seed}, trial {index}: {}\n# Rerun alone: caging run THIS_FILE \
         --mode lockstep\n",
        draw.params
    );
    let mut skipping = false;
    for line in draw.scenario.to_toml().lines() {
        if line.starts_with('[') {
            skipping = line.trim() == "[controller]";
        }
        if !skipping {
            text.push_str(line);
            text.push('\n');
        }
    }
    text
}

struct Running {
    index: u64,
    draw: Draw,
    child: LauncherChild,
}

fn run(args: &CampaignArgs, out: &Path) -> anyhow::Result<CampaignSummary> {
    let dist = args.distribution();
    let exe = std::env::current_exe()?;
    let mut results: Vec<TrialResult> = Vec::new();
    let mut interrupted = Vec::new();
    let mut running: Vec<Running> = Vec::new();
    let mut next = 0;
    let mut stop_by: Option<Instant> = None;
    let mut failed_to_start: Option<anyhow::Error> = None;
    loop {
        if stop_by.is_none() && shutdown::termination_requested() {
            eprintln!(
                "campaign: stopping: waiting for {} running trial(s) to write their reports",
                running.len()
            );
            for r in &running {
                r.child.terminate();
            }
            stop_by = Some(Instant::now() + INTERRUPT_GRACE);
        }
        while stop_by.is_none()
            && failed_to_start.is_none()
            && next < args.trials
            && (running.len() as u64) < args.jobs
        {
            match start_trial(&exe, out, args.seed, next, &dist) {
                Ok(r) => running.push(r),
                // The trials already running finish and are written; then the campaign fails.
                Err(e) => failed_to_start = Some(e.context(format!("cannot start trial {next}"))),
            }
            next += 1;
        }
        if running.is_empty() {
            break;
        }
        let mut k = 0;
        while k < running.len() {
            let end = match running[k].child.poll()? {
                Some(end) => Some(end),
                None if stop_by.is_some_and(|t| Instant::now() > t) => {
                    Some(running[k].child.kill(false))
                }
                None => None,
            };
            let Some(end) = end else {
                k += 1;
                continue;
            };
            let r = running.swap_remove(k);
            if stop_by.is_some() {
                interrupted.push(r.index);
                continue;
            }
            let result = finish_trial(out, &r, end, args.keep_recordings);
            results.push(result);
            print_progress(&results, args.trials);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    results.sort_by_key(|r| r.index);
    interrupted.sort_unstable();
    let summary = summarize(args, results, interrupted);
    std::fs::write(
        out.join("campaign.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    let text = summary_text(&summary, out);
    std::fs::write(out.join("summary.txt"), &text)?;
    if let Err(e) = plot::success_svg(
        &out.join("success.svg"),
        &summary.by_robots,
        &summary.by_noise,
    ) {
        tracing::warn!("cannot draw success.svg: {e:#}");
    }
    print!("{text}");
    match failed_to_start {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

fn trial_name(index: u64) -> String {
    format!("trial-{index:03}")
}

/// Draws trial `index` and writes it as scenarios/trial-K.toml.
fn write_trial(
    out: &Path,
    seed: u64,
    index: u64,
    dist: &Distribution,
) -> anyhow::Result<(Draw, PathBuf)> {
    let draw = generate::draw(seed, index, dist)?;
    let path = out
        .join("scenarios")
        .join(format!("{}.toml", trial_name(index)));
    std::fs::write(&path, scenario_toml(&draw, index, seed))
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok((draw, path))
}

fn start_trial(
    exe: &Path,
    out: &Path,
    seed: u64,
    index: u64,
    dist: &Distribution,
) -> anyhow::Result<Running> {
    let (draw, toml_path) = write_trial(out, seed, index, dist)?;
    let name = trial_name(index);
    let log = std::fs::File::create(out.join("logs").join(format!("{name}.log")))?;
    let run_dir = out.join("runs").join(&name);
    let child = LauncherChild::spawn(
        exe,
        [
            toml_path.into_os_string(),
            "--mode".into(),
            "lockstep".into(),
            // An agent a loaded machine leaves unscheduled for a second is not lost: the
            // outcome must not depend on the load (no faults are injected here).
            "--step-deadline-ms".into(),
            TRIAL_STEP_DEADLINE_MS.into(),
            "--quiet".into(),
            "--out".into(),
            run_dir.into_os_string(),
        ],
        Some(log),
        hang_limit(draw.scenario.time_limit_s, RunMode::Lockstep),
    )?;
    Ok(Running { index, draw, child })
}

fn finish_trial(out: &Path, r: &Running, end: ChildEnd, keep_recordings: bool) -> TrialResult {
    let name = trial_name(r.index);
    let run_dir = out.join("runs").join(&name);
    let report: Option<TrialReport> = std::fs::read_to_string(run_dir.join("report.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let (outcome, reason) = if end.hung {
        (
            "hung",
            "the launcher outlived its own wall-clock limit and was killed",
        )
    } else {
        ("no_report", "no readable report.json")
    };
    let mut result = TrialResult::unread(r.index, r.draw.params.clone(), outcome, reason, end);
    if let Some(report) = report {
        // The launcher's own verdict (exit 0: goal reached with the object caged from first
        // closure on), checked against the fields it rests on.
        result.success = report.outcome == "goal_reached"
            && report.exit_code == i32::from(SUCCESS)
            && report.closure.soundness_violations == 0
            && report.closure.true_fraction_since_first >= 1.0;
        result.outcome = report.outcome;
        result.reason = report.reason;
        result.sim_time_s = Some(report.sim_time_s);
        result.first_closure_s = report.closure.first_established_s;
        result.claimed_fraction = Some(report.closure.claimed_fraction);
        result.true_fraction_since_first = Some(report.closure.true_fraction_since_first);
        result.soundness_violations = Some(report.closure.soundness_violations);
        (result.leftover_shm, result.leftover_processes) =
            leftovers(&report.run_id, &report.processes);
    }
    result.cause = cause_of(&result);
    if !keep_recordings {
        // The scenario reruns it bit for bit (lockstep), recording and all; the recordings of
        // 200 trials would fill the disk (a failed 30-robot trial records about 200 MB).
        for file in ["run.mcap", "trace.csv"] {
            let _ = std::fs::remove_file(run_dir.join(file));
        }
    }
    result
}

/// What a trial counts under: `success`, or its failure's cause.
fn cause_of(t: &TrialResult) -> String {
    if t.success {
        "success".to_string()
    } else if t.outcome == "goal_reached" {
        if t.soundness_violations.unwrap_or(0) > 0 {
            "goal_reached_with_soundness_violations".to_string()
        } else {
            "goal_reached_not_caged_throughout".to_string()
        }
    } else if t.outcome == "aborted" && t.reason.starts_with(crate::outcome::STALL_REASON) {
        "stalled".to_string()
    } else {
        t.outcome.clone()
    }
}

fn print_progress(results: &[TrialResult], total: u64) {
    let Some(r) = results.last() else { return };
    let successes = results.iter().filter(|r| r.success).count();
    eprintln!(
        "campaign {}/{total}: trial {} {}: {}{} ({:.1} s wall) | {successes}/{} succeeded ({:.0}%)",
        results.len(),
        r.index,
        r.params,
        r.cause,
        if r.success {
            String::new()
        } else {
            format!(" [{}]", r.reason)
        },
        r.wall_time_s,
        results.len(),
        100.0 * successes as f64 / results.len() as f64
    );
}

fn bin(label: String, trials: &[&TrialResult]) -> Bin {
    Bin {
        label,
        trials: trials.len() as u64,
        successes: trials.iter().filter(|t| t.success).count() as u64,
        mean_wall_time_s: mean(trials.iter().map(|t| t.wall_time_s)),
    }
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, count) = values.fold((0.0, 0usize), |(s, c), v| (s + v, c + 1));
    (count > 0).then(|| sum / count as f64)
}

fn summarize(
    args: &CampaignArgs,
    trials: Vec<TrialResult>,
    interrupted: Vec<u64>,
) -> CampaignSummary {
    let mut failures: BTreeMap<String, Cause> = BTreeMap::new();
    let mut fixups = Fixups::default();
    for t in &trials {
        fixups.add(&t.params.fixups);
        if !t.success {
            let cause = failures.entry(t.cause.clone()).or_default();
            cause.count += 1;
            *cause.reasons.entry(t.reason.clone()).or_default() += 1;
            cause.trials.push(t.index);
        }
    }
    let robot_bins = [(3, 4), (5, 8), (9, 16), (17, 32), (33, 64)];
    let by_robots = robot_bins
        .iter()
        .filter(|(lo, hi)| lo <= args.robots.end() && hi >= args.robots.start())
        .map(|&(lo, hi)| {
            let in_bin: Vec<&TrialResult> = trials
                .iter()
                .filter(|t| (lo..=hi).contains(&t.params.robots))
                .collect();
            bin(format!("{lo}-{hi}"), &in_bin)
        })
        .collect();
    let by_noise = (0..4)
        .map(|k| {
            let (lo, hi) = (k as f64 * 0.25, (k + 1) as f64 * 0.25);
            let in_bin: Vec<&TrialResult> = trials
                .iter()
                .filter(|t| t.params.noise_level >= lo && (t.params.noise_level < hi || k == 3))
                .collect();
            bin(format!("{lo:.2}-{hi:.2}"), &in_bin)
        })
        .collect();
    let successes = trials.iter().filter(|t| t.success).count() as u64;
    let completed = trials.len() as u64;
    CampaignSummary {
        seed: args.seed,
        requested: args.trials,
        completed,
        interrupted,
        robots: format!("{}..={}", args.robots.start(), args.robots.end()),
        time_limit_s: args.time_limit,
        successes,
        success_rate: if completed > 0 {
            successes as f64 / completed as f64
        } else {
            0.0
        },
        failures,
        generator_fixups: fixups,
        by_robots,
        by_noise,
        mean_wall_time_s: mean(trials.iter().map(|t| t.wall_time_s)),
        leftovers: trials
            .iter()
            .map(|t| (t.leftover_shm.len() + t.leftover_processes.len()) as u64)
            .sum(),
        distribution: generate::DISTRIBUTION_HELP.to_string(),
        trials,
    }
}

fn summary_text(s: &CampaignSummary, out: &Path) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "campaign seed {}: {}/{} trials completed{}, {} succeeded ({:.1}%: goal reached, object caged from first closure to the goal, 0 soundness violations)",
        s.seed,
        s.completed,
        s.requested,
        if s.interrupted.is_empty() {
            String::new()
        } else {
            format!(
                " (interrupted: {} cut short, not counted)",
                s.interrupted.len()
            )
        },
        s.successes,
        100.0 * s.success_rate
    );
    if s.failures.is_empty() {
        let _ = writeln!(t, "failures: none");
    } else {
        let _ = writeln!(t, "failures by cause:");
        for (cause, c) in &s.failures {
            let _ = writeln!(t, "  {cause}: {} (trials {:?})", c.count, c.trials);
            for (reason, k) in &c.reasons {
                let _ = writeln!(t, "      {k} x {reason}");
            }
        }
    }
    let bins = |bins: &[Bin]| {
        bins.iter()
            .map(|b| format!("{} {}/{}", b.label, b.successes, b.trials))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(t, "success by n: {}", bins(&s.by_robots));
    let _ = writeln!(t, "success by noise level: {}", bins(&s.by_noise));
    let wall = |b: &Bin| b.mean_wall_time_s.map(|w| format!("{} {w:.1} s", b.label));
    let _ = writeln!(
        t,
        "mean wall time per trial: {} (by n: {})",
        s.mean_wall_time_s
            .map_or("-".to_string(), |w| format!("{w:.1} s")),
        s.by_robots
            .iter()
            .filter_map(wall)
            .collect::<Vec<_>>()
            .join(", ")
    );
    let f = &s.generator_fixups;
    let _ = writeln!(
        t,
        "generator: {} object enlargements (+{} for the margins), {} objects drawn again, {} start widenings; {} leftover processes or shared-memory files",
        f.object_enlarged,
        f.object_enlarged_for_margins,
        f.object_redrawn,
        f.starts_widened,
        s.leftovers
    );
    let _ = writeln!(
        t,
        "details: {} (plot {}, scenarios in {})",
        out.join("campaign.json").display(),
        out.join("success.svg").display(),
        out.join("scenarios").display()
    );
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(robots: std::ops::RangeInclusive<usize>) -> CampaignArgs {
        CampaignArgs {
            trials: 3,
            seed: 2,
            out: None,
            jobs: 1,
            robots,
            time_limit: None,
            require: 0.98,
            keep_recordings: false,
            scenarios_only: false,
        }
    }

    #[test]
    fn a_written_trial_reads_back_as_the_same_scenario_without_a_controller_table() {
        let dist = Distribution {
            robots: 3..=64,
            time_limit_s: None,
        };
        for k in 0..5 {
            let d = generate::draw(4, k, &dist).unwrap();
            let text = scenario_toml(&d, k, 4);
            assert!(!text.contains("[controller]") && !text.contains("delta"));
            let back = caging_runtime::Scenario::from_toml(&text, "test").unwrap();
            assert_eq!(back, d.scenario);
        }
    }

    #[test]
    fn team_sizes_outside_three_to_sixty_four_are_refused() {
        assert_eq!(parse_robots("3..=8").unwrap(), 3..=8);
        assert_eq!(parse_robots("5").unwrap(), 5..=5);
        for bad in ["2..=8", "3..=65", "9..=4", "a..=4"] {
            assert!(parse_robots(bad).is_err(), "{bad}");
        }
    }

    fn trial(index: u64, robots: usize, cause: &str) -> TrialResult {
        let dist = Distribution {
            robots: robots..=robots,
            time_limit_s: None,
        };
        let end = ChildEnd {
            exit_code: Some(0),
            hung: false,
            wall_s: 1.0,
        };
        let params = generate::draw(1, index, &dist).unwrap().params;
        let mut t = TrialResult::unread(index, params, cause, &format!("because {cause}"), end);
        t.cause = cause.to_string();
        t.success = cause == "success";
        t
    }

    #[test]
    fn a_stalled_lockstep_run_counts_apart_from_other_aborts_and_a_timeout_is_a_timeout() {
        let mut t = trial(0, 3, "timeout");
        t.sim_time_s = Some(0.5 * t.params.time_limit_s);
        assert_eq!(cause_of(&t), "timeout");
        let mut t = trial(0, 3, "aborted");
        t.reason = crate::outcome::decide(&crate::outcome::RunFacts {
            agents_running: 3,
            lockstep_stalled: Some(crate::outcome::LOCKSTEP_STALL_LIMIT * 2),
            ..Default::default()
        })
        .unwrap()
        .1;
        assert_eq!(cause_of(&t), "stalled");
        t.reason = "robot-2 died unexpectedly (signal: 11)".to_string();
        assert_eq!(cause_of(&t), "aborted");
        let mut t = trial(1, 3, "goal_reached");
        t.soundness_violations = Some(2);
        assert_eq!(cause_of(&t), "goal_reached_with_soundness_violations");
        t.soundness_violations = Some(0);
        assert_eq!(cause_of(&t), "goal_reached_not_caged_throughout");
        assert_eq!(cause_of(&trial(2, 3, "infeasible")), "infeasible");
        assert_eq!(cause_of(&trial(3, 3, "success")), "success");
    }

    #[test]
    fn the_summary_counts_failures_by_cause_including_unknown_outcomes() {
        let trials = vec![
            trial(0, 3, "success"),
            trial(1, 3, "timeout"),
            trial(2, 20, "infeasible"),
            trial(3, 40, "timeout"),
        ];
        let s = summarize(&args(3..=64), trials, vec![]);
        assert_eq!((s.completed, s.successes), (4, 1));
        assert_eq!(s.failures["timeout"].count, 2);
        assert_eq!(s.failures["timeout"].trials, vec![1, 3]);
        assert_eq!(s.failures["infeasible"].count, 1);
        assert_eq!(s.by_robots.iter().map(|b| b.trials).sum::<u64>(), 4);
        assert_eq!(s.by_noise.iter().map(|b| b.trials).sum::<u64>(), 4);
        assert_eq!(s.success_rate, 0.25);
    }
}
