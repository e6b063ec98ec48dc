//! SIGINT / SIGTERM during `pdcast train`: the handler only records the signal; the trainer
//! checks [`pending`] between optimiser steps, writes the checkpoint of the last completed step
//! and returns [`Interrupted`], which `main` turns into exit code 128 + signal (130, 143). A
//! second signal while the first is being handled ends the process at once (`_exit`), for a
//! user who does not want to wait for the checkpoint.
use std::path::PathBuf;
use std::sync::atomic::{AtomicI32, Ordering};

static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    if SIGNAL.swap(sig, Ordering::SeqCst) != 0 {
        // async-signal-safe: no destructors, no allocation
        unsafe { libc::_exit(128 + sig) };
    }
}

/// Install the handler for SIGINT and SIGTERM (idempotent).
pub fn install() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a plain sigaction with an async-signal-safe handler (an atomic swap, _exit)
        unsafe {
            let mut act: libc::sigaction = std::mem::zeroed();
            act.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            act.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut act.sa_mask);
            libc::sigaction(sig, &act, std::ptr::null_mut());
        }
    }
}

/// The signal received since [`install`], if any.
pub fn pending() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// `SIGINT`, `SIGTERM` or `signal N`.
pub fn signal_name(sig: i32) -> String {
    match sig {
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        s => format!("signal {s}"),
    }
}

/// A run stopped by a signal: the error `pdcast train` ends with (exit code [`Self::exit_code`]).
#[derive(Debug)]
pub struct Interrupted {
    pub signal: i32,
    /// optimiser steps done
    pub step: u64,
    /// the checkpoint holding that step (None when step 0 and nothing was saved)
    pub checkpoint: Option<PathBuf>,
}

impl Interrupted {
    /// 128 + signal, the shell's convention for a process ended by a signal.
    pub fn exit_code(&self) -> i32 {
        128 + self.signal
    }
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "interrupted by {} after step {}: ",
            signal_name(self.signal),
            self.step
        )?;
        match &self.checkpoint {
            Some(p) => write!(
                f,
                "checkpoint {} holds it; `--resume auto` continues from there",
                p.display()
            ),
            None => write!(f, "no step was completed, no checkpoint written"),
        }
    }
}

impl std::error::Error for Interrupted {}
