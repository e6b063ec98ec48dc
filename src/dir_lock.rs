//! One process per output folder (docs/formats.md, "Errors"): `train` holds an exclusive lock on
//! its run directory for its whole life, and `eval --out`, `predict --out`, `stream --out` and
//! `export --out` (the folder of the exported file) take the same lock on theirs.
//!
//! The lock is an OS file lock (`flock`, through `File::try_lock`) on `<dir>/.pdcast.lock`: the
//! kernel drops it when the process ends, however it ends, so a crash leaves nothing to clean.
//! The holder writes `pid host command` into the file after taking the lock, and a refused
//! command names them. A clean exit removes the file (and the folder, when the lock created it
//! and nothing else was written there).
use anyhow::{bail, Context, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The lock file's name inside a locked folder.
pub const LOCK_FILE: &str = ".pdcast.lock";

/// An exclusive lock on a folder, held until dropped.
#[derive(Debug)]
pub struct DirLock {
    file: File,
    path: PathBuf,
    /// the folders the lock had to create, innermost first: removed again if left empty
    created: Vec<PathBuf>,
}

impl DirLock {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Take the lock on `dir` (created when missing), or fail with
/// `<dir> is in use by pid N on host H (<command>)` when another process holds it.
pub fn lock_dir(dir: &Path) -> Result<DirLock> {
    let created: Vec<PathBuf> = dir
        .ancestors()
        .filter(|a| !a.as_os_str().is_empty())
        .take_while(|a| !a.exists())
        .map(Path::to_path_buf)
        .collect();
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the folder", dir.display()))?;
    let path = dir.join(LOCK_FILE);
    // a holder that exits removes the file; a file opened just before that removal is locked
    // but no longer the one at `path`: then open again
    for _ in 0..100 {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("{}: cannot open the lock file", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                remove_created(&created);
                bail!("{} is in use by {}", dir.display(), holder(&mut file));
            }
            Err(TryLockError::Error(e)) => {
                remove_created(&created);
                bail!("{}: cannot lock: {e}", path.display());
            }
        }
        if !same_inode(&file, &path) {
            continue;
        }
        let me = format!("{} {} {}\n", std::process::id(), hostname(), command_line());
        file.set_len(0)
            .and_then(|_| file.write_all(me.as_bytes()))
            .with_context(|| format!("{}: cannot write the lock file", path.display()))?;
        return Ok(DirLock {
            file,
            path,
            created,
        });
    }
    bail!("{}: the lock file keeps being replaced", path.display())
}

impl Drop for DirLock {
    fn drop(&mut self) {
        // removed while still locked, so no other process can be holding this file
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
        remove_created(&self.created);
    }
}

/// Remove the folders in `created` (innermost first) that are empty.
fn remove_created(created: &[PathBuf]) {
    for d in created {
        if std::fs::remove_dir(d).is_err() {
            break;
        }
    }
}

fn same_inode(file: &File, path: &Path) -> bool {
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// `pid N on host H (<command>)` from a held lock file; the holder writes it right after it
/// takes the lock, so an empty file is read again for up to a second.
fn holder(file: &mut File) -> String {
    let t0 = Instant::now();
    loop {
        let mut text = String::new();
        let _ = file.rewind().and_then(|_| file.read_to_string(&mut text));
        let mut parts = text.trim_end().splitn(3, ' ');
        if let (Some(pid), Some(host)) = (parts.next().filter(|p| !p.is_empty()), parts.next()) {
            return format!("pid {pid} on host {host} ({})", parts.next().unwrap_or("?"));
        }
        if t0.elapsed() > Duration::from_secs(1) {
            return "another process (its lock file names no holder)".into();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// This machine's host name (`?` when the system gives none).
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it
    let r = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    match r {
        0 if end > 0 => String::from_utf8_lossy(&buf[..end]).into_owned(),
        _ => "?".into(),
    }
}

/// `pdcast <arguments>` of this process, on one line.
fn command_line() -> String {
    let mut args = std::env::args();
    let prog = args
        .next()
        .and_then(|a| {
            Path::new(&a)
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
        })
        .unwrap_or_else(|| "pdcast".into());
    std::iter::once(prog)
        .chain(args)
        .collect::<Vec<_>>()
        .join(" ")
        .replace(['\n', '\r'], " ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_naming_the_holder_and_release_cleans_up() {
        let base = std::env::temp_dir().join(format!("pdcast-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let dir = base.join("run").join("sub");
        let lock = lock_dir(&dir).unwrap();
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert!(text.starts_with(&format!("{} {} ", std::process::id(), hostname())));
        // flock conflicts between two open files of one process too
        let e = format!("{:#}", lock_dir(&dir).unwrap_err());
        let want = format!(
            "{} is in use by pid {} on host {} (",
            dir.display(),
            std::process::id(),
            hostname()
        );
        assert!(e.starts_with(&want), "{e}");
        drop(lock);
        // the folders the lock created went with it
        assert!(!base.exists());
        // a lock file left by a killed holder (no lock on it) does not block
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(LOCK_FILE), "1 elsewhere pdcast train\n").unwrap();
        let again = lock_dir(&dir).unwrap();
        drop(again);
        assert!(dir.is_dir() && !dir.join(LOCK_FILE).exists());
        std::fs::remove_dir_all(&base).unwrap();
    }
}
