//! Starting, watching and stopping the run's child processes.
//!
//! Every child is put in one process group of the run and gets `PR_SET_PDEATHSIG = SIGKILL`,
//! so if the launcher dies by any means its children die with it. Children are signalled by
//! their own PIDs only, and every one is reaped.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// One child of the run.
pub struct ChildProcess {
    pub name: String,
    pub child: Child,
    pub exit: Option<ExitStatus>,
    /// Stopped by SIGSTOP (a stall fault) and not yet continued.
    pub stalled: bool,
    /// CPU time (user, system) in seconds the child used, known once it is reaped.
    pub cpu_s: Option<(f64, f64)>,
    /// `wait4` failed: the child cannot be reaped by us (never expected).
    reap_failed: bool,
}

impl ChildProcess {
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn running(&self) -> bool {
        self.exit.is_none()
    }

    /// Reaps the child if it has exited (or, with `block`, once it does) with `wait4`, which
    /// also gives the CPU time it used; records both.
    fn try_reap(&mut self, block: bool) -> Option<ExitStatus> {
        if self.exit.is_some() || self.reap_failed {
            return None;
        }
        let mut status = 0;
        let flags = if block { 0 } else { libc::WNOHANG };
        // SAFETY: wait4 on our own unreaped child's PID, writing into locals we own.
        let (pid, usage) = unsafe {
            let mut usage: libc::rusage = std::mem::zeroed();
            let pid = libc::wait4(self.pid(), &mut status, flags, &mut usage);
            (pid, usage)
        };
        if pid == self.pid() {
            let status = ExitStatus::from_raw(status);
            self.exit = Some(status);
            self.cpu_s = Some((
                caging_runtime::stats::timeval_s(usage.ru_utime),
                caging_runtime::stats::timeval_s(usage.ru_stime),
            ));
            Some(status)
        } else {
            // 0: still running; -1: not ours to wait for any more (ECHILD), give up on it.
            self.reap_failed = pid < 0;
            None
        }
    }
}

/// The run's process group.
pub struct Supervisor {
    children: Vec<ChildProcess>,
    group: Option<i32>,
    launcher_pid: i32,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::new()
    }
}

impl Supervisor {
    pub fn new() -> Self {
        Self {
            children: Vec::new(),
            group: None,
            // SAFETY: getpid has no preconditions.
            launcher_pid: unsafe { libc::getpid() },
        }
    }

    /// Starts `command` as a child named `name` in the run's process group.
    pub fn spawn(
        &mut self,
        name: &str,
        mut command: Command,
        log: Option<std::fs::File>,
    ) -> anyhow::Result<i32> {
        let group = self.group.unwrap_or(0);
        let launcher = self.launcher_pid;
        command.stdin(Stdio::null());
        match log {
            Some(file) => {
                let err = file.try_clone()?;
                command.stdout(file).stderr(err);
            }
            None => {
                command.stdout(Stdio::null()).stderr(Stdio::inherit());
            }
        }
        // SAFETY: the closure runs in the forked child before exec and only calls
        // async-signal-safe functions (setpgid, prctl, getppid, _exit).
        unsafe {
            command.pre_exec(move || {
                libc::setpgid(0, group);
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong);
                // The launcher may have died between fork and prctl: then nobody would send
                // the death signal, so leave now.
                if libc::getppid() != launcher {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        let child = command
            .spawn()
            .map_err(|e| anyhow::anyhow!("cannot start {name}: {e}"))?;
        let pid = child.id() as i32;
        if self.group.is_none() {
            self.group = Some(pid);
        }
        self.children.push(ChildProcess {
            name: name.to_string(),
            child,
            exit: None,
            stalled: false,
            cpu_s: None,
            reap_failed: false,
        });
        Ok(pid)
    }

    pub fn children(&self) -> &[ChildProcess] {
        &self.children
    }

    pub fn find(&self, name: &str) -> Option<&ChildProcess> {
        self.children.iter().find(|c| c.name == name)
    }

    /// Reaps children that have exited since the last call; returns their names and statuses.
    pub fn reap_exited(&mut self) -> Vec<(String, ExitStatus)> {
        let mut exited = Vec::new();
        for c in &mut self.children {
            if c.exit.is_none()
                && let Some(status) = c.try_reap(false)
            {
                exited.push((c.name.clone(), status));
            }
        }
        exited
    }

    /// Waits up to `timeout` for the named child to exit and reaps it; returns its status if it
    /// exited now (not if it had been reaped before).
    pub fn wait_exit(&mut self, name: &str, timeout: Duration) -> Option<ExitStatus> {
        let c = self.children.iter_mut().find(|c| c.name == name)?;
        let deadline = Instant::now() + timeout;
        while c.exit.is_none() && Instant::now() < deadline {
            match c.try_reap(false) {
                Some(status) => return Some(status),
                None if c.reap_failed => return None,
                None => std::thread::sleep(Duration::from_micros(200)),
            }
        }
        None
    }

    /// Sends `signal` to the named child if it is still running (by its PID).
    pub fn signal(&mut self, name: &str, signal: i32) -> anyhow::Result<()> {
        let Some(c) = self.children.iter_mut().find(|c| c.name == name) else {
            anyhow::bail!("no process named {name} in this run");
        };
        if c.exit.is_some() {
            return Ok(());
        }
        // SAFETY: kill with the PID of our own unreaped child: the PID cannot have been reused.
        if unsafe { libc::kill(c.pid(), signal) } != 0 {
            anyhow::bail!("cannot signal {name}: {}", std::io::Error::last_os_error());
        }
        match signal {
            libc::SIGSTOP => c.stalled = true,
            libc::SIGCONT => c.stalled = false,
            _ => {}
        }
        Ok(())
    }

    /// Stops every child: SIGCONT the stalled, SIGTERM all, wait up to `grace`, SIGKILL the
    /// rest, and reap every one.
    pub fn stop_all(&mut self, grace: Duration) {
        for c in &mut self.children {
            if c.exit.is_none() {
                // SAFETY: signalling our own unreaped children by PID.
                unsafe {
                    if c.stalled {
                        libc::kill(c.pid(), libc::SIGCONT);
                    }
                    libc::kill(c.pid(), libc::SIGTERM);
                }
            }
        }
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline && self.children.iter().any(|c| c.exit.is_none()) {
            self.reap_exited();
            std::thread::sleep(Duration::from_millis(5));
        }
        for c in &mut self.children {
            if c.exit.is_none() {
                tracing::warn!(child = %c.name, "did not stop on SIGTERM; killing it");
                let _ = c.child.kill();
                c.try_reap(true);
            }
        }
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        // Never leave a child behind, whatever path led here.
        self.stop_all(Duration::from_secs(2));
    }
}
