//! The launcher's exit codes (docs/architecture.md, section 7), in one place: `caging --help`
//! lists them from here.

/// The goal was reached with closure held throughout (or a command other than `run`
/// succeeded).
pub const SUCCESS: u8 = 0;
/// The run ended badly: timeout, closure lost, infeasible, a process died, or stopped by a signal.
pub const RUN_FAILED: u8 = 1;
/// A usage or scenario error: nothing was started.
pub const USAGE: u8 = 2;
/// The launcher itself failed (sysexits' EX_SOFTWARE).
pub const INTERNAL: u8 = 70;

/// The exit codes and signal handling, for `caging --help`.
pub const HELP: &str = "\
Exit codes:
  0   the goal was reached with closure held throughout (other commands: success)
  1   the run ended badly: timeout, closure lost, infeasible, a process died, or stopped by a signal
  2   usage or scenario error (also an unreadable recording for `caging report`): nothing started
  70  internal error: the launcher itself failed

Ctrl-C / SIGTERM during `caging run`: the process group is stopped and reaped, the recording
is closed, report.json and trace.csv are written, and the launcher exits 1 (outcome aborted).

Logging: --log-level (or RUST_LOG) sets the launcher's filter and every child's; children log
to <run folder>/logs/<name>.log without terminal colours.";
