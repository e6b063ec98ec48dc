//! Small shared helpers: atomic file output and the checks every command makes on its outputs
//! before it starts (docs/formats.md, "Errors"): no output may be one of the command's inputs
//! or a pdcast checkpoint, and every output folder must be creatable and writable.
use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The temporary sibling a file is written to before it is renamed into place.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Run `f`, turning a panic inside it into an error `"{what}: ... panicked: <message>"`, for work
/// done on helper threads (a panic there would otherwise hang or abort the command).
pub fn catch_panic<T>(what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| p.downcast_ref::<&str>().copied())
            .unwrap_or("unknown panic");
        Err(anyhow::anyhow!("{what}: panicked: {why}"))
    })
}

/// Whether `path` is a training checkpoint (a safetensors file whose metadata `format` is
/// `pdcast-checkpoint-1`), whatever its name; false for anything unreadable.
pub fn is_checkpoint(path: &Path) -> bool {
    path.is_file()
        && crate::tensor_io::read_metadata(path).is_ok_and(|m| {
            m.get("format").map(String::as_str) == Some(crate::tensor_io::CHECKPOINT_FORMAT)
        })
}

/// Whether two paths name the same existing file, whatever their spelling (symlinks, `..`,
/// hard links): same device and inode.
pub fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// Refuse to replace `path` when it is a training checkpoint: only the trainer writes those.
pub fn refuse_checkpoint(path: &Path) -> Result<()> {
    if is_checkpoint(path) {
        bail!(
            "{}: refusing to write over a training checkpoint ({}); choose another output path",
            path.display(),
            crate::tensor_io::CHECKPOINT_FORMAT
        );
    }
    Ok(())
}

/// The checks of a command's output file before any work: not one of `inputs` (by identity,
/// not spelling), not a checkpoint, not a folder, and its folder creatable and writable.
pub fn check_output_file(out: &Path, inputs: &[&Path]) -> Result<()> {
    for i in inputs {
        if same_file(out, i) {
            bail!(
                "{}: the output is the input {}; refusing to write over it",
                out.display(),
                i.display()
            );
        }
    }
    refuse_checkpoint(out)?;
    if out.is_dir() {
        bail!("{}: the output file is a folder", out.display());
    }
    match out.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => check_output_dir(dir),
        None => check_output_dir(Path::new(".")),
    }
}

/// Check, before any work, that the output folder `dir` can be created and written (a command
/// must not find out after the work). Folders it had to create for the check are removed again,
/// so a command that fails later leaves nothing behind; the writers create them.
pub fn check_output_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!("{}: output folder is an existing file", dir.display());
    }
    // the folders the check creates, outermost first
    let created: Vec<&Path> = {
        let mut v: Vec<&Path> = dir
            .ancestors()
            .filter(|a| !a.as_os_str().is_empty())
            .take_while(|a| !a.exists())
            .collect();
        v.reverse();
        v
    };
    let res = std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the output folder", dir.display()))
        .and_then(|_| {
            let probe = temp_path(&dir.join("write-check"));
            std::fs::File::create(&probe)
                .and_then(|_| std::fs::remove_file(&probe))
                .with_context(|| format!("{}: cannot write in the output folder", dir.display()))
        });
    for d in created.iter().rev() {
        let _ = std::fs::remove_dir(d);
    }
    res
}

/// Write `bytes` to `path` atomically: temp file, fsync, rename, fsync of the directory.
/// A crash leaves either the old file or the new one, never a half-written one. A training
/// checkpoint is never replaced ([`refuse_checkpoint`]; the trainer uses
/// [`atomic_write_checkpoint`]).
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    refuse_checkpoint(path)?;
    atomic_write_checkpoint(path, bytes)
}

/// [`atomic_write`] that may replace a checkpoint: the trainer's own writes.
pub fn atomic_write_checkpoint(path: &Path, bytes: &[u8]) -> Result<()> {
    write_through(&temp_path(path), path, write_bytes(bytes))
}

/// [`atomic_write`] for writers that take a file name (TorchScript's `save`): `write` fills the
/// temporary file it is given, which is then synced and renamed onto `path`.
pub fn atomic_write_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    refuse_checkpoint(path)?;
    write_through(&temp_path(path), path, write)
}

/// [`atomic_write`] through a temporary name unique to the call (`.<name>.<n>.tmp-<pid>`, still
/// the pattern [`crate::temps::temp_owner`] reads): for files that several threads of
/// one process may write at once, such as the loaders' caches.
pub fn atomic_write_shared(path: &Path, bytes: &[u8]) -> Result<()> {
    refuse_checkpoint(path)?;
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut numbered = path.as_os_str().to_owned();
    numbered.push(format!(".{n}"));
    write_through(&temp_path(Path::new(&numbered)), path, write_bytes(bytes))
}

/// A writer of `bytes` for [`write_through`].
fn write_bytes(bytes: &[u8]) -> impl FnOnce(&Path) -> Result<()> + '_ {
    move |tmp| {
        std::fs::File::create(tmp)?.write_all(bytes)?;
        Ok(())
    }
}

/// The one atomic-write path: `write` fills `tmp`, then fsync, rename onto `path`, fsync of the
/// folder; `tmp` removed on failure.
fn write_through(tmp: &Path, path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating directory {}", dir.display()))?;
    }
    let res = write(tmp).and_then(|()| {
        std::fs::File::open(tmp)?.sync_all()?;
        std::fs::rename(tmp, path)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            // fsync of the directory makes the rename durable; not all filesystems allow it
            if let Ok(d) = std::fs::File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    });
    if res.is_err() {
        let _ = std::fs::remove_file(tmp);
    }
    res.with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("pdcast-util-{}", std::process::id()));
        let p = dir.join("a").join("x.txt");
        atomic_write(&p, b"one").unwrap();
        atomic_write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert!(!temp_path(&p).exists());
        // a write that fails (here: the temp file cannot be created) leaves the old file whole
        std::fs::create_dir_all(temp_path(&p).join("blocker")).unwrap();
        let e = atomic_write(&p, b"three").unwrap_err();
        assert!(format!("{e:#}").contains("x.txt"), "{e:#}");
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        std::fs::remove_dir_all(temp_path(&p)).unwrap();
        // so does one that fails at the rename (the target is a folder): no temp file left
        let q = dir.join("a").join("folder");
        std::fs::create_dir_all(q.join("inside")).unwrap();
        assert!(atomic_write(&q, b"x").is_err());
        assert!(q.join("inside").is_dir() && !temp_path(&q).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn shared_writes_from_many_threads_each_land_whole() {
        let dir = std::env::temp_dir().join(format!("pdcast-util-shared-{}", std::process::id()));
        let p = dir.join("cache.bin");
        let payloads: Vec<Vec<u8>> = (0..8u8).map(|i| vec![i; 4096]).collect();
        std::thread::scope(|s| {
            for b in &payloads {
                let p = &p;
                s.spawn(move || {
                    for _ in 0..20 {
                        atomic_write_shared(p, b).unwrap();
                    }
                });
            }
        });
        // one writer's bytes, whole; no temporary left behind, and its names are the owner's
        assert!(payloads.contains(&std::fs::read(&p).unwrap()));
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert_eq!(left.len(), 1, "{left:?}");
        let probe = temp_path(&p.with_file_name("cache.bin.7"));
        let name = probe.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(
            crate::temps::temp_owner(&name),
            Some(std::process::id() as i32)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn outputs_are_checked_against_inputs_checkpoints_and_unwritable_folders() {
        let dir = std::env::temp_dir().join(format!("pdcast-util-out-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let input = dir.join("in.bin");
        atomic_write(&input, b"input").unwrap();
        // the same file by another spelling
        let spelled = dir.join("sub").join("..").join("in.bin");
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let e = format!("{:#}", check_output_file(&spelled, &[&input]).unwrap_err());
        assert!(e.contains("the output is the input"), "{e}");
        assert!(check_output_file(&dir.join("new.bin"), &[&input]).is_ok());
        // a checkpoint is refused by name-independent content, by atomic_write too
        let ck = dir.join("weights.bin");
        let meta = std::collections::HashMap::from([(
            "format".to_string(),
            crate::tensor_io::CHECKPOINT_FORMAT.to_string(),
        )]);
        let t = tch::Tensor::zeros([1], tch::kind::FLOAT_CPU);
        crate::tensor_io::write_checkpoint(&ck, &[("model.x".into(), t)], meta).unwrap();
        assert!(is_checkpoint(&ck) && !is_checkpoint(&input));
        let e = format!("{:#}", atomic_write(&ck, b"x").unwrap_err());
        assert!(
            e.contains("refusing to write over a training checkpoint"),
            "{e}"
        );
        assert!(is_checkpoint(&ck));
        // a folder under a file cannot be created; the check leaves no folder behind
        let under = input.join("a").join("b");
        let e = format!("{:#}", check_output_dir(&under).unwrap_err());
        assert!(e.contains("cannot create the output folder"), "{e}");
        let fresh = dir.join("x").join("y");
        check_output_dir(&fresh).unwrap();
        assert!(!dir.join("x").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
