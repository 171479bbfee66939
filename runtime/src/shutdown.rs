//! Graceful termination: SIGTERM and SIGINT set a flag that loops poll, so a process drops its
//! iceoryx2 node (and with it the run's shared memory) instead of dying mid-write.

use core::sync::atomic::{AtomicBool, Ordering};

static TERMINATION_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_termination_signal(_signal: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    TERMINATION_REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the SIGTERM/SIGINT handler. Call once at process start, before creating nodes
/// (nodes are created with iceoryx2's own signal handling disabled, see [`crate::ports`]).
pub fn install_termination_handler() -> std::io::Result<()> {
    for signal in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: sigaction with a zeroed struct, an empty mask and a handler that only does
        // an atomic store is the documented way to install an async-signal-safe handler.
        let rc = unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = on_termination_signal as *const () as usize;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// True once SIGTERM or SIGINT arrived (or [`request_termination`] was called).
pub fn termination_requested() -> bool {
    TERMINATION_REQUESTED.load(Ordering::Relaxed)
}

/// Asks every loop of this process to finish, as a signal would.
pub fn request_termination() {
    TERMINATION_REQUESTED.store(true, Ordering::SeqCst);
}
