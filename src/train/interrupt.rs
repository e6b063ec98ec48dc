//! SIGINT / SIGTERM during `pdcast train`: the handler only records the signal; the trainer
//! checks [`pending`] between optimiser steps, writes the checkpoint of the last completed step
//! and returns [`Interrupted`], which `main` turns into exit code 128 + signal (130, 143). A
//! second signal while the first is being handled ends the process at once (`_exit`), for a
//! user who does not want to wait for the checkpoint.
//!
//! Also here: removing the temporary files that killed runs left in a run directory.
use anyhow::Result;
use std::path::{Path, PathBuf};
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

/// Whether process `pid` exists (signal 0 probes without sending).
fn alive(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks for the process
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// The writer's pid of a temporary file name `.<name>.tmp-<pid>` ([`crate::util::temp_path`]).
pub fn temp_owner(name: &str) -> Option<i32> {
    let (_, pid) = name.strip_prefix('.')?.rsplit_once(".tmp-")?;
    pid.parse().ok()
}

/// Remove the temporary files in `dir` (not recursive) whose writing process is gone: what a
/// killed run leaves. Returns (files, bytes) removed.
pub fn remove_stale_temps(dir: &Path) -> Result<(usize, u64)> {
    let (mut files, mut bytes) = (0, 0);
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok((0, 0));
    };
    let me = std::process::id() as i32;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = temp_owner(&name) else {
            continue;
        };
        if pid == me || alive(pid) || !e.path().is_file() {
            continue;
        }
        let size = e.metadata().map(|m| m.len()).unwrap_or(0);
        std::fs::remove_file(e.path()).map_err(|err| {
            anyhow::anyhow!(
                "{}: cannot remove stale temporary file: {err}",
                e.path().display()
            )
        })?;
        files += 1;
        bytes += size;
    }
    Ok((files, bytes))
}

/// [`remove_stale_temps`] in `dir` and the folders up to `depth` levels below it (symbolic links
/// not followed): an output tree such as `eval --out` with its `frames/{gt,pred}/t+Δ` folders.
pub fn remove_stale_temps_tree(dir: &Path, depth: usize) -> Result<(usize, u64)> {
    let (mut files, mut bytes) = remove_stale_temps(dir)?;
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok((files, bytes));
    };
    for e in rd.flatten().filter(|_| depth > 0) {
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            let (f, b) = remove_stale_temps_tree(&e.path(), depth - 1)?;
            (files, bytes) = (files + f, bytes + b);
        }
    }
    Ok((files, bytes))
}

/// [`remove_stale_temps_tree`] on a command's output folder and the three levels below it (the
/// deepest that `eval` and `predict` write), saying what it removed.
pub fn clean_output_dir(dir: &Path) -> Result<()> {
    let (files, bytes) = remove_stale_temps_tree(dir, 3)?;
    if files > 0 {
        eprintln!(
            "removed {files} stale temporary file(s) of killed commands from {} ({bytes} bytes freed)",
            dir.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_temps_of_dead_writers_go_live_ones_stay() {
        assert_eq!(temp_owner(".step-00000004.safetensors.tmp-123"), Some(123));
        assert_eq!(temp_owner("step-00000004.safetensors"), None);
        assert_eq!(temp_owner(".x.tmp-abc"), None);
        let d = std::env::temp_dir().join(format!("pdcast-stale-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        // pid 0x7fff_fff0 does not exist; our own pid does
        let dead = d.join(format!(".step-00000001.safetensors.tmp-{}", 0x7fff_fff0));
        let ours = crate::util::temp_path(&d.join("config.yaml"));
        std::fs::write(&dead, [0u8; 100]).unwrap();
        std::fs::write(&ours, b"x").unwrap();
        assert_eq!(remove_stale_temps(&d).unwrap(), (1, 100));
        assert!(!dead.exists() && ours.exists());
        // the tree variant reaches the subfolders (an eval's frames/pred/t+1)
        let sub = d.join("frames").join("pred").join("t+1");
        std::fs::create_dir_all(&sub).unwrap();
        let deep = sub.join(format!(".x_depth.png.tmp-{}", 0x7fff_fff0));
        std::fs::write(&deep, [0u8; 7]).unwrap();
        std::fs::write(&dead, [0u8; 3]).unwrap();
        assert!(deep.exists());
        assert_eq!(remove_stale_temps_tree(&d, 2).unwrap(), (1, 3));
        assert_eq!(remove_stale_temps_tree(&d, 3).unwrap(), (1, 7));
        assert!(!deep.exists() && !dead.exists() && ours.exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
