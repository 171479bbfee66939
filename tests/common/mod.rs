//! Shared by the launcher's process tests: run `caging`, read what it wrote, check leftovers.
#![allow(dead_code)] // each test binary uses a different part

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Process-group tests run one at a time: on a 2-core machine two groups would starve each
/// other's real-time loops. Every such test holds this lock for its whole run (test binaries
/// themselves run one after another under `cargo test`).
static PROCESS_GROUP_LOCK: Mutex<()> = Mutex::new(());

pub fn one_group_at_a_time() -> MutexGuard<'static, ()> {
    PROCESS_GROUP_LOCK
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

pub fn caging() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_caging"));
    c.env("RUST_LOG", "warn");
    c
}

pub fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name)
}

/// A fresh, empty folder under the target dir for one test's run.
pub fn out_dir(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Waits for a child with a watchdog: a hung run fails the test instead of hanging it.
pub fn wait_with_watchdog(mut child: Child, limit: Duration) -> Output {
    let deadline = Instant::now() + limit;
    loop {
        if child.try_wait().expect("poll caging").is_some() {
            return child.wait_with_output().expect("collect caging output");
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let out = child.wait_with_output().expect("collect caging output");
            panic!(
                "caging did not finish within {limit:?}; stderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub fn run_caging(args: &[&str], limit: Duration) -> Output {
    let child = caging()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start caging");
    wait_with_watchdog(child, limit)
}

/// The run's report.json, as the launcher's own type.
pub fn run_report(out: &Path) -> caging::report::Report {
    let path = out.join("report.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("{} is not a report: {e}", path.display()))
}

/// The run's report.json as plain JSON (for comparing two reports field by field).
pub fn read_report(out: &Path) -> serde_json::Value {
    let path = out.join("report.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).expect("report.json is JSON")
}

/// Shared-memory files in /dev/shm of this run (by the run id's prefix).
pub fn shm_of_run(run_id: &str) -> Vec<String> {
    let prefix = format!("cg_{run_id}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

pub fn process_exists(pid: i64) -> bool {
    // A zombie still has a /proc entry but state Z; a reaped process has none.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| !s.contains(") Z "))
        .unwrap_or(false)
}

/// Every child the report lists was reaped and no longer exists; nothing of the run is left
/// in /dev/shm.
pub fn assert_clean_run(report: &caging::report::Report) {
    let run_id = &report.run_id;
    assert!(!report.processes.is_empty());
    for p in &report.processes {
        assert_ne!(p.exit, "unknown", "{} was not reaped", p.name);
        assert!(!process_exists(i64::from(p.pid)), "{} still exists", p.name);
    }
    assert_eq!(report.leftover_shm, Vec::<String>::new());
    assert!(
        shm_of_run(run_id).is_empty(),
        "left in /dev/shm: {:?}",
        shm_of_run(run_id)
    );
    let root = Path::new("/tmp/caging-iox2").join(run_id);
    assert!(!root.exists(), "{} left behind", root.display());
}

/// [`assert_clean_run`] for a report read as plain JSON.
pub fn assert_clean(report: &serde_json::Value) {
    let report: caging::report::Report =
        serde_json::from_value(report.clone()).expect("report.json is a report");
    assert_clean_run(&report);
}

/// A launcher whose stderr lines arrive on a channel, read on a thread so that a hung launcher
/// cannot block the test.
pub struct Watched {
    pub child: Child,
    pub lines: std::sync::mpsc::Receiver<String>,
    reader: std::thread::JoinHandle<()>,
}

impl Watched {
    pub fn spawn(args: &[&str]) -> Self {
        let mut child = caging()
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start caging");
        let stderr = child.stderr.take().expect("piped stderr");
        let (tx, lines) = std::sync::mpsc::channel();
        let reader = std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(Result::ok)
            {
                let _ = tx.send(line);
            }
        });
        Self {
            child,
            lines,
            reader,
        }
    }

    /// Waits for a line containing `needle`; returns it (the lines before it are passed to
    /// `seen`).
    pub fn wait_for(&self, needle: &str, limit: Duration, mut seen: impl FnMut(&str)) -> String {
        let deadline = Instant::now() + limit;
        loop {
            let line = self
                .lines
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
                .unwrap_or_else(|_| panic!("no line containing {needle:?} within {limit:?}"));
            if line.contains(needle) {
                return line;
            }
            seen(&line);
        }
    }

    /// Waits (with a watchdog) for the launcher to exit and for its stderr to close.
    pub fn finish(self, limit: Duration) -> std::process::Output {
        let output = wait_with_watchdog(self.child, limit);
        self.reader.join().expect("stderr reader");
        output
    }
}
