//! Helpers shared by the integration tests.
#![allow(dead_code)] // each test file uses a different subset
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The project venv's Python (PDCAST_PYTHON, else .venv/bin/python of the checkout).
pub fn python() -> PathBuf {
    std::env::var_os("PDCAST_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin/python")))
}

pub fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// Run a tools/ script with the venv Python; panics with its stderr on failure.
pub fn run_py(script: &str, args: &[&str]) -> String {
    run_py_env(script, args, &[])
}

/// `run_py` with environment changes: `(key, Some(value))` sets, `(key, None)` removes.
pub fn run_py_env(script: &str, args: &[&str], env: &[(&str, Option<String>)]) -> String {
    let mut cmd = Command::new(python());
    cmd.arg(repo(script)).args(args);
    for (k, v) in env {
        match v {
            Some(v) => cmd.env(k, v),
            None => cmd.env_remove(k),
        };
    }
    let out = cmd.output().expect("running python");
    assert!(
        out.status.success(),
        "{script} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Run the pdcast binary.
pub fn pdcast(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args(args)
        .output()
        .expect("running pdcast")
}

/// `pdcast gen-data KIND` (seed 5, 2 threads) into DIR/KIND with `extra` arguments; the root.
pub fn gen_tree(kind: &str, dir: &std::path::Path, extra: &[&str]) -> PathBuf {
    let root = dir.join(kind);
    let r = root.display().to_string();
    let mut args = vec![
        "gen-data",
        kind,
        "--threads",
        "2",
        "--seed",
        "5",
        "--out",
        &r,
    ];
    args.extend_from_slice(extra);
    let o = pdcast(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    root
}

/// A fresh temporary directory for one test, removed when the test passes and kept when it
/// fails (for a look at what the failing run wrote): `tmpdir` hands out the guard.
pub struct TestDir(PathBuf);

impl TestDir {
    /// The path, the folder no longer removed by the guard (for a folder shared past one test).
    pub fn keep(self) -> PathBuf {
        let path = self.0.clone();
        std::mem::forget(self);
        path
    }
}

impl std::ops::Deref for TestDir {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TestDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh temporary directory for one test (see `TestDir`).
pub fn tmpdir(name: &str) -> TestDir {
    let d = std::env::temp_dir().join(format!("pdcast-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TestDir(d)
}

/// The first training batch of `cfg` (its train split, augmentation and seed, as the trainer's
/// loader draws it), collated on `device`.
pub fn first_train_batch(
    cfg: &pdcast::config::Config,
    device: tch::Device,
) -> pdcast::data::batch::Batch {
    use pdcast::data::loader::{Loader, LoaderState};
    use pdcast::data::pipeline::{build_shared, loader_options, Role};
    let ds = build_shared(&cfg.data, Role::Train).unwrap();
    let loader = Loader::new(ds, loader_options(&cfg.data, Role::Train, cfg.seed));
    let samples = loader
        .epoch(LoaderState::default())
        .next()
        .expect("a batch")
        .unwrap();
    pdcast::data::batch::collate(&samples, device).unwrap()
}

/// The synthetic tree `configs/*_smoke.yaml` read (`data/synthetic/kitti360`, the Makefile's
/// `smoke-data` target); generated here with the same arguments when absent.
pub fn smoke_data() -> PathBuf {
    let root = repo("data/synthetic/kitti360");
    if !root.join("synthetic_manifest.json").is_file() {
        let args = [
            "--sequences",
            "2",
            "--frames",
            "40",
            "--height",
            "64",
            "--width",
            "192",
            "--seed",
            "1",
        ];
        let out = Command::new(env!("CARGO_BIN_EXE_pdcast"))
            .args(["gen-data", "kitti360", "--out", root.to_str().unwrap()])
            .args(args)
            .output()
            .expect("running pdcast gen-data");
        assert!(
            out.status.success(),
            "gen-data: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    root
}

/// `pdcast eval --config CONFIG --checkpoint C... --out OUT --limit LIMIT EXTRA...`; asserts
/// success and returns the parsed `OUT/metrics.json`.
pub fn eval_json(
    config: &std::path::Path,
    checkpoints: &[&std::path::Path],
    out: &std::path::Path,
    limit: usize,
    extra: &[&str],
) -> serde_json::Value {
    let mut args: Vec<String> = vec![
        "eval".into(),
        "--config".into(),
        config.display().to_string(),
    ];
    for c in checkpoints {
        args.extend(["--checkpoint".into(), c.display().to_string()]);
    }
    args.extend([
        "--out".into(),
        out.display().to_string(),
        "--limit".into(),
        limit.to_string(),
    ]);
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = pdcast(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        o.status.success(),
        "pdcast {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    // stdout: the report's headline table and where the full report is, not the whole report
    let stdout = String::from_utf8_lossy(&o.stdout);
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    let first_table = md.split("\n## ").nth(1).expect("report.md has a table");
    assert!(
        stdout.contains(first_table.lines().next().unwrap())
            && stdout.contains("| Last seen frame |")
            && stdout.contains("full report")
            && !stdout.contains("## Protocol")
            && stdout.lines().count() < md.lines().count() / 2,
        "eval stdout:\n{stdout}"
    );
    let text = std::fs::read_to_string(out.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).expect("metrics.json is JSON")
}

/// The variables that cap the vector width of libtorch's three CPU back ends: ATen's own
/// kernels, oneDNN (convolutions) and MKL (BLAS).
pub const ISA_VARS: [&str; 3] = [
    "ATEN_CPU_CAPABILITY",
    "ONEDNN_MAX_CPU_ISA",
    "MKL_ENABLE_INSTRUCTIONS",
];

/// The caps one level below this machine's best instruction set (AVX2 on an AVX-512 machine,
/// SSE4 / `default` on an AVX2 one), as the values of `ISA_VARS`.
pub fn isa_caps_one_down() -> [&'static str; 3] {
    let flags = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    if flags.contains(" avx512f") {
        ["avx2", "AVX2", "AVX2"]
    } else {
        ["default", "SSE41", "SSE4_2"]
    }
}

/// The environment of a *floor* run: the same computation on another instruction set than this
/// process uses — capped one level down when this process is uncapped, uncapped when it is
/// capped (`make test-isa`). Two runs of one reference under these two environments (and two
/// thread counts) differ only in what differs across machines; that difference is the floor a
/// tolerance is derived from.
pub fn floor_env() -> Vec<(&'static str, Option<String>)> {
    let capped = ISA_VARS.iter().any(|k| std::env::var_os(k).is_some());
    let caps = isa_caps_one_down();
    ISA_VARS
        .iter()
        .zip(caps)
        .map(|(k, v)| (*k, (!capped).then(|| v.to_string())))
        .collect()
}

/// Report one measured comparison: `measured: NAME diff D floor F tol T` on stderr, and the
/// same line appended to the file `PDCAST_MEASURE_LOG` names (`make test-isa` compares two
/// such logs). `floor` is the measured floor the tolerance was derived from (NaN where the
/// comparison has a fixed derivation written next to it).
pub fn measured(name: &str, diff: f64, floor: f64, tol: f64) {
    let line = format!("measured: {name} diff {diff:.3e} floor {floor:.3e} tol {tol:.3e}");
    eprintln!("{line}");
    if let Some(path) = std::env::var_os("PDCAST_MEASURE_LOG") {
        use std::io::Write;
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
        {
            let _ = writeln!(f, "{line}");
        }
    }
}

/// The thread-count floor of an in-process computation: `f` run at this process's thread count
/// and at another (1, or 2 when it is 1); `diff` of the two results. (The instruction set cannot
/// change inside a process: `make test-isa` covers it by running the whole suite capped.)
pub fn thread_floor<T>(f: impl Fn() -> T, diff: impl Fn(&T, &T) -> f64) -> f64 {
    let n = tch::get_num_threads();
    let a = f();
    tch::set_num_threads(if n == 1 { 2 } else { 1 });
    let b = f();
    tch::set_num_threads(n);
    diff(&a, &b)
}

/// A tolerance from a measured floor: `k` times the floor, and never below `k` times the
/// rounding of the compared values (`ulps` ulp of fp32 at `scale`), where the two runs behind
/// the floor happen to round alike.
pub fn tol_from_floor(floor: f64, k: f64, ulps: f64, scale: f64) -> f64 {
    k * floor.max(ulps * f32::EPSILON as f64 * scale)
}

/// The floor of a Python reference's fixtures: `script ARGS --out DIR/floor` run once more, at
/// 1 thread and on the other instruction set (`floor_env`), beside the run that wrote DIR; for
/// every tensor of every `*.safetensors` file in DIR, the max |Δ| between the two runs, keyed
/// `file/tensor`. Weights are seeded, so the two runs differ only in rounding.
pub fn fixture_floor(
    script: &str,
    args: &[&str],
    dir: &std::path::Path,
) -> std::collections::HashMap<String, f64> {
    let floor_dir = dir.join("floor");
    std::fs::create_dir_all(&floor_dir).unwrap();
    let mut env = floor_env();
    env.push(("OMP_NUM_THREADS", Some("1".into())));
    let mut a: Vec<&str> = args.to_vec();
    let fd = floor_dir.display().to_string();
    a.extend(["--out", fd.as_str()]);
    run_py_env(script, &a, &env);
    let mut out = std::collections::HashMap::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let other = floor_dir.join(&name);
        if !name.ends_with(".safetensors") || !other.is_file() {
            continue;
        }
        let x = pdcast::tensor_io::read(&e.path()).unwrap().tensors;
        let y = pdcast::tensor_io::read(&other).unwrap().tensors;
        for (k, t) in &x {
            if let Some(u) = y.get(k) {
                if t.size() == u.size() && t.kind() == u.kind() && t.is_floating_point() {
                    let d = (t - u).abs().max().double_value(&[]);
                    out.insert(format!("{name}/{k}"), d);
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&floor_dir);
    out
}
