//! A graceful stop on request: the command line's long jobs (`train`,
//! `sweep`, `reproduce`) install [`install_handlers`], so that SIGTERM (what
//! Slurm and Kubernetes send before they kill a job at its time limit or on
//! pre-emption) and SIGINT (Ctrl-C) are only recorded here. The trainer
//! looks at [`requested`] after every update, writes its checkpoint and
//! `resume.bin` and stops with [`Error::Stopped`](crate::Error::Stopped); a
//! sweep starts no further run. The binary exits with 128 + the signal (143,
//! 130), as the signal itself would have ended it, and re-running the same
//! command with `--resume` (`train`) or `--resume-incomplete` (`sweep`)
//! continues bit-identically.
//!
//! The first signal restores the default action, so a second one ends the
//! process at once. A library user (the Python package) installs nothing:
//! the flag stays clear and nothing changes.

use std::sync::atomic::{AtomicI32, Ordering};

/// The signal that asked for a stop, 0 while none did.
static SIGNAL: AtomicI32 = AtomicI32::new(0);

/// The signal number that asked for a stop, if one did.
#[inline]
pub fn requested() -> Option<i32> {
    match SIGNAL.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
}

/// The name of signal `sig` in messages ("SIGTERM", "SIGINT", else its number).
pub fn signal_name(sig: i32) -> String {
    match sig {
        15 => "SIGTERM".into(),
        2 => "SIGINT".into(),
        s => format!("signal {s}"),
    }
}

/// Record SIGTERM and SIGINT instead of dying of them (module header).
#[cfg(unix)]
pub fn install_handlers() {
    extern "C" fn on_signal(sig: libc::c_int) {
        // Only async-signal-safe work: an atomic store and signal().
        SIGNAL.store(sig, Ordering::Relaxed);
        // SAFETY: resetting a disposition is async-signal-safe.
        unsafe { libc::signal(sig, libc::SIG_DFL) };
    }
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: the handler only stores an atomic and resets itself.
        unsafe {
            libc::signal(
                sig,
                on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t,
            )
        };
    }
}

/// Elsewhere a signal ends the process as before.
#[cfg(not(unix))]
pub fn install_handlers() {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert_eq!(signal_name(15), "SIGTERM");
        assert_eq!(signal_name(2), "SIGINT");
        assert_eq!(signal_name(1), "signal 1");
    }
}
