//! Temporary files of killed commands: every atomic write goes through a temporary name that
//! carries its writer's pid (`.<name>.tmp-<pid>`, [`crate::util::temp_path`]; `gen-data`'s tree
//! `<out>.tmp-<pid>`), so a command at its start removes those whose writer is gone.
use anyhow::Result;
use std::path::Path;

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
    report_removed(remove_stale_temps_tree(dir, 3)?, dir)
}

/// [`clean_output_dir`] of the folder alone, not its subfolders (`export`'s folder, which may
/// be any folder of the user's).
pub fn clean_output_dir_flat(dir: &Path) -> Result<()> {
    report_removed(remove_stale_temps(dir)?, dir)
}

fn report_removed((files, bytes): (usize, u64), dir: &Path) -> Result<()> {
    if files > 0 {
        eprintln!(
            "removed {files} stale temporary file(s) of killed commands from {} ({bytes} bytes freed)",
            dir.display()
        );
    }
    Ok(())
}

/// Remove the temporary trees `<name>.tmp-<pid>` beside `out` whose writer is gone: what a killed
/// `gen-data` leaves ([`crate::data::synth::output::atomic_tree`]). Returns the folders removed.
pub fn remove_stale_temp_trees(out: &Path) -> Result<usize> {
    let (Some(name), parent) = (out.file_name(), out.parent().unwrap_or(Path::new(""))) else {
        return Ok(0);
    };
    let parent = if parent.as_os_str().is_empty() {
        Path::new(".")
    } else {
        parent
    };
    let prefix = format!("{}.tmp-", name.to_string_lossy());
    let Ok(rd) = std::fs::read_dir(parent) else {
        return Ok(0);
    };
    let mut removed = 0;
    for e in rd.flatten() {
        let entry = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = entry
            .strip_prefix(&prefix)
            .and_then(|p| p.parse::<i32>().ok())
        else {
            continue;
        };
        if pid == std::process::id() as i32
            || alive(pid)
            || !e.file_type().is_ok_and(|t| t.is_dir())
        {
            continue;
        }
        std::fs::remove_dir_all(e.path()).map_err(|err| {
            anyhow::anyhow!(
                "{}: cannot remove stale temporary folder: {err}",
                e.path().display()
            )
        })?;
        removed += 1;
    }
    if removed > 0 {
        eprintln!(
            "removed {removed} stale temporary folder(s) of killed commands beside {}",
            out.display()
        );
    }
    Ok(removed)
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
        // a killed gen-data's tree beside its --out goes; a live writer's and other names stay
        let out = d.join("tree");
        let stale = d.join(format!("tree.tmp-{}", 0x7fff_fff0));
        let live = d.join(format!("tree.tmp-{}", std::process::id()));
        let other = d.join(format!("treex.tmp-{}", 0x7fff_fff0));
        for t in [&stale, &live, &other] {
            std::fs::create_dir_all(t.join("sub")).unwrap();
        }
        assert_eq!(remove_stale_temp_trees(&out).unwrap(), 1);
        assert!(!stale.exists() && live.is_dir() && other.is_dir());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
