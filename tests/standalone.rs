//! The repository stands alone: no tracked file points to documents a user of pdcast does not
//! have (the development notes the project was specified from). What the code implements is in
//! `docs/`; upstream facts are cited by their public source.
use std::path::{Path, PathBuf};
use std::process::Command;

/// Text that only a reference to those notes would contain, split so that this file does not
/// match itself.
fn forbidden() -> Vec<String> {
    let mut f = vec![
        ["../", "shared/"].concat(),
        ["SPEC ", "§"].concat(),
        ["STYLE ", "§"].concat(),
        ["reference ", "§"].concat(),
    ];
    for note in [
        "swin_monodepth2",
        "metrics_datasets",
        "codeps_panopticdeeplab",
        "rust_ecosystem",
    ] {
        f.push(format!("{note}.md"));
    }
    f.push(["dpc", ".md"].concat());
    f
}

/// Tracked files (git ls-files), or every file outside build and data folders without git.
fn files(root: &Path) -> Vec<PathBuf> {
    if let Ok(out) = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["ls-files", "-z"])
        .output()
    {
        if out.status.success() && !out.stdout.is_empty() {
            return out
                .stdout
                .split(|&b| b == 0)
                .filter(|p| !p.is_empty())
                .map(|p| root.join(String::from_utf8_lossy(p).as_ref()))
                .collect();
        }
    }
    let mut all = vec![];
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if p.is_dir() {
                if ![".git", "target", ".venv", "data", "checkpoints", "out"]
                    .contains(&name.as_str())
                {
                    stack.push(p);
                }
            } else {
                all.push(p);
            }
        }
    }
    all
}

#[test]
fn no_tracked_file_refers_outside_the_repository() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bad = forbidden();
    let mut hits = vec![];
    let list = files(root);
    assert!(list.len() > 50, "only {} files found", list.len());
    for p in list {
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue; // binary (PNG fixtures)
        };
        for (i, line) in text.lines().enumerate() {
            if bad.iter().any(|b| line.contains(b.as_str())) {
                let rel = p.strip_prefix(root).unwrap_or(&p);
                hits.push(format!("{}:{}: {}", rel.display(), i + 1, line.trim()));
            }
        }
    }
    assert!(
        hits.is_empty(),
        "{} lines refer to documents outside the repository:\n{}",
        hits.len(),
        hits.join("\n")
    );
}
