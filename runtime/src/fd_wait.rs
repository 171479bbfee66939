//! Waiting until one of a few file descriptors is readable or a timeout passes: the one place
//! the runtime and the bridge call `ppoll` (the lockstep wake-up's deadline wait, the
//! supervisor's process watch, the bridge's outbound wait).
//!
//! `ppoll` rather than `poll` for its nanosecond timeout: a loop's deadline is finer than a
//! millisecond. The caller owns the `pollfd` storage, so a wait allocates nothing.

use std::os::fd::RawFd;
use std::time::Duration;

/// A descriptor to wait on until it is readable (or hung up, or in error: all end the wait).
pub fn readable(fd: RawFd) -> libc::pollfd {
    libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    }
}

/// How a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// This many descriptors have something to report: see each one's `revents`.
    Ready(usize),
    TimedOut,
    /// A signal came first (SIGTERM asking the process to stop: the caller checks).
    Interrupted,
}

#[derive(Debug, thiserror::Error)]
#[error("cannot wait on {descriptors} file descriptors")]
pub struct FdWaitError {
    pub descriptors: usize,
    #[source]
    pub source: std::io::Error,
}

/// Blocks until one of `fds` has something to report or `timeout` passes; writes each
/// one's `revents`. With no descriptor it is a plain sleep. A descriptor that is negative is
/// skipped; one that is closed reports `POLLNVAL` (never undefined behaviour: `ppoll` only
/// looks descriptors up).
pub fn wait(fds: &mut [libc::pollfd], timeout: Duration) -> Result<Waited, FdWaitError> {
    let timespec = libc::timespec {
        tv_sec: timeout.as_secs().min(libc::time_t::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `fds` is a live, exclusively borrowed array of `fds.len()` pollfds, of which
    // ppoll writes only the `revents`; the timespec is ours and no signal mask is passed.
    let ready = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &timespec,
            std::ptr::null(),
        )
    };
    match ready {
        0 => Ok(Waited::TimedOut),
        n if n > 0 => Ok(Waited::Ready(n as usize)),
        _ => {
            let source = std::io::Error::last_os_error();
            if source.kind() == std::io::ErrorKind::Interrupted {
                Ok(Waited::Interrupted)
            } else {
                Err(FdWaitError {
                    descriptors: fds.len(),
                    source,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::os::fd::AsRawFd;
    use std::os::unix::net::UnixStream;

    #[test]
    fn a_wait_ends_on_the_descriptor_that_became_readable_and_says_which() {
        let (mut quiet_tx, quiet) = UnixStream::pair().unwrap();
        let (mut talking_tx, talking) = UnixStream::pair().unwrap();
        let mut fds = [readable(quiet.as_raw_fd()), readable(talking.as_raw_fd())];
        assert_eq!(wait(&mut fds, Duration::ZERO).unwrap(), Waited::TimedOut);
        talking_tx.write_all(b"x").unwrap();
        // Written before the wait: readable at once (the timeout only bounds a failure).
        assert_eq!(
            wait(&mut fds, Duration::from_secs(30)).unwrap(),
            Waited::Ready(1)
        );
        assert_eq!(fds[0].revents, 0);
        assert_ne!(fds[1].revents & libc::POLLIN, 0);
        quiet_tx.write_all(b"y").unwrap();
        assert_eq!(
            wait(&mut fds, Duration::from_secs(30)).unwrap(),
            Waited::Ready(2)
        );
    }

    #[test]
    fn a_wait_on_no_descriptor_is_a_timed_out_sleep_and_a_bad_set_is_an_error() {
        assert_eq!(wait(&mut [], Duration::ZERO).unwrap(), Waited::TimedOut);
        // A negative descriptor is skipped, not an error.
        assert_eq!(
            wait(&mut [readable(-1)], Duration::ZERO).unwrap(),
            Waited::TimedOut
        );
        // More descriptors than the process may have open: EINVAL, typed and kept.
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes the one struct we own.
        assert_eq!(
            unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) },
            0
        );
        let too_many = limit.rlim_cur as usize + 1;
        if too_many > 1 << 24 {
            eprintln!(
                "RLIMIT_NOFILE is {}: the error case is not tried",
                limit.rlim_cur
            );
            return;
        }
        let mut many = vec![readable(-1); too_many];
        let error = wait(&mut many, Duration::ZERO).unwrap_err();
        assert_eq!(error.descriptors, too_many);
        assert_eq!(error.source.raw_os_error(), Some(libc::EINVAL));
    }
}
