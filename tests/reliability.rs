//! Issue 45 through the CLI: one process per output folder (a running `train` refuses a second
//! `train` and `eval` / `predict` / `stream` / `export` on its folder; each of those holds the
//! lock while it runs), every command killed part-way (SIGKILL) leaves its previous output whole
//! and the next run leaves no temporary file, the model-mismatch warning, SIGINT, and the
//! photometric loss's finite-grid check.
mod common;
mod data_fixtures;

use common::{pdcast, repo, tmpdir};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts exit `code` and an `error:` line holding every needle; returns stderr.
fn fails(o: &Output, code: i32, needles: &[&str]) -> String {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr {e}");
    assert!(
        e.lines()
            .any(|l| l.starts_with("error: ") && needles.iter().all(|n| l.contains(n))),
        "no `error:` line with {needles:?} in:\n{e}"
    );
    e
}

fn host() -> String {
    pdcast::dir_lock::hostname()
}

/// The small feed every command here runs at (the smoke model, 32×64, batch 1).
const SMALL: [&str; 8] = [
    "--set",
    "data.resize=[32,64]",
    "--set",
    "data.batch_size=1",
    "--set",
    "train.image_every=0",
    "--set",
    "train.checkpoint_every=1000",
];

fn smoke_cfg() -> String {
    repo("configs/smoke.yaml").display().to_string()
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// A step-0 smoke checkpoint at the small feed, made once per test binary.
fn checkpoint() -> &'static PathBuf {
    static CKPT: OnceLock<PathBuf> = OnceLock::new();
    extern "C" fn remove() {
        if let Some(c) = CKPT.get() {
            let _ = std::fs::remove_dir_all(c.parent().unwrap());
        }
    }
    CKPT.get_or_init(|| {
        unsafe { libc::atexit(remove) };
        common::smoke_data();
        let run = tmpdir("reliability-ckpt").keep();
        let mut args: Vec<String> = ["train", "--config", &smoke_cfg(), "--run-dir", &s(&run)]
            .map(String::from)
            .to_vec();
        args.extend(["--stop-at-step", "0"].map(String::from));
        args.extend(SMALL.map(String::from));
        let o = run_args(&args);
        assert!(o.status.success(), "train: {}", stderr(&o));
        run.join("step-00000000.safetensors")
    })
}

/// The first `n` frames of the smoke tree's first sequence.
fn frames(n: usize) -> Vec<String> {
    let dir =
        repo("data/synthetic/kitti360/data_2d_raw/2013_05_28_drive_0000_sync/image_00/data_rect");
    (0..n)
        .map(|i| s(&dir.join(format!("{i:010}.png"))))
        .collect()
}

/// The argument lists of the four commands that write into `--out` (export: `out/model.*`).
fn out_commands(out: &Path, cfg: &str) -> Vec<(&'static str, Vec<String>)> {
    let ck = s(checkpoint());
    let o = s(out);
    let head = |cmd: &str| -> Vec<String> {
        let mut v: Vec<String> = [cmd, "--config", cfg, "--checkpoint", &ck, "--out", &o]
            .map(String::from)
            .to_vec();
        v.extend(SMALL.iter().take(4).map(|a| a.to_string()));
        v
    };
    let mut eval = head("eval");
    eval.extend(["--limit", "2", "--save-predictions"].map(String::from));
    let mut predict = head("predict");
    predict.push("--frames".into());
    predict.extend(frames(4));
    let mut stream = head("stream");
    stream.push("--frames".into());
    stream.extend(frames(6));
    let export = [
        "export",
        "--checkpoint",
        &ck,
        "--format",
        "safetensors",
        "--out",
    ]
    .map(String::from)
    .into_iter()
    .chain([s(&out.join("model.safetensors"))])
    .collect();
    vec![
        ("eval", eval),
        ("predict", predict),
        ("stream", stream),
        ("export", export),
    ]
}

fn run_args(args: &[String]) -> Output {
    pdcast(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// Polls `cond` every millisecond for up to `secs`; false on time-out.
fn wait_for(secs: u64, mut cond: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while !cond() {
        if t0.elapsed() > Duration::from_secs(secs) {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    true
}

/// Every file under `dir` (recursive).
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![];
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            match e.file_type().is_ok_and(|t| t.is_dir()) {
                true => todo.push(e.path()),
                false => out.push(e.path()),
            }
        }
    }
    out
}

/// Every file under `dir` with its bytes.
fn contents(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    files(dir)
        .into_iter()
        .filter_map(|p| std::fs::read(&p).ok().map(|b| (p, b)))
        .collect()
}

/// The temporary files (`.<name>.tmp-<pid>`) under `dir`, of `pid` when given.
fn temps(dir: &Path, pid: Option<u32>) -> Vec<PathBuf> {
    files(dir)
        .into_iter()
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.rsplit_once(".tmp-")
                .is_some_and(|(_, w)| pid.is_none_or(|p| w == p.to_string()))
        })
        .collect()
}

#[test]
fn a_running_train_holds_its_folder_against_every_command_and_sigint_stops_it() {
    let cfg = smoke_cfg();
    checkpoint();
    let d = tmpdir("lock-train");
    let run = d.join("run");
    let mut train: Vec<String> = ["train", "--config", &cfg, "--run-dir", &s(&run)]
        .map(String::from)
        .to_vec();
    train.extend(SMALL.map(String::from));
    let mut long = train.clone();
    long.extend(["--set", "train.steps=1000"].map(String::from));
    let child = Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args(&long)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let lock = run.join(pdcast::dir_lock::LOCK_FILE);
    let mine = format!("{} {} ", child.id(), host());
    assert!(
        wait_for(120, || std::fs::read_to_string(&lock)
            .is_ok_and(|t| t.starts_with(&mine))),
        "no lock file naming the training"
    );
    let holder = format!(
        "{} is in use by pid {} on host {} (pdcast train --config",
        run.display(),
        child.id(),
        host()
    );
    for extra in [&[][..], &["--resume", "auto"]] {
        let mut second = train.clone();
        second.extend(extra.iter().map(|a| a.to_string()));
        fails(&run_args(&second), 2, &[&holder]);
    }
    for (name, args) in out_commands(&run, &cfg) {
        let e = fails(&run_args(&args), 2, &[&holder]);
        assert!(!e.contains("warning"), "{name}: {e}");
    }
    for f in [
        "metrics.json",
        "grid.png",
        "stream.gif",
        "model.safetensors",
        "t+0",
    ] {
        assert!(!run.join(f).exists(), "{f} written into the held folder");
    }
    // SIGINT after the first completed step: a checkpoint, exit 130, the lock gone with it
    let steps = || {
        std::fs::read_to_string(run.join("metrics.jsonl")).map_or(0, |t| t.matches('\n').count())
    };
    assert!(wait_for(300, || steps() > 0), "no step within 300 s");
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let o = child.wait_with_output().unwrap();
    let e = fails(
        &o,
        130,
        &["interrupted by SIGINT after step", "--resume auto"],
    );
    let done = std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .count();
    let ckpt = run.join(format!("step-{done:08}.safetensors"));
    assert!(ckpt.is_file() && e.contains(&s(&ckpt)), "{e}");
    assert!(!lock.exists() && temps(&run, None).is_empty());
    // the folder is free again (the lock went with the process)
    drop(pdcast::dir_lock::lock_dir(&run).unwrap());
}

/// Runs `args` to completion (A), then again (B), killed with SIGKILL as soon as a temporary
/// file of B's appears under `out` (B holds the folder's lock then), then `next` (C). After B
/// every file of A is still A's, byte for byte; after C no temporary file is left. A B that
/// ends before a temporary file is seen is run again. Returns C's stderr.
fn killed_part_way(name: &str, out: &Path, args: &[String], next: &[String]) -> String {
    let a = run_args(args);
    assert!(a.status.success(), "{name} A: {}", stderr(&a));
    let before = contents(out);
    assert!(!before.is_empty(), "{name} wrote nothing");
    let lock_file = out.join(pdcast::dir_lock::LOCK_FILE);
    let (pid, lock) = (0..5)
        .find_map(|_| {
            let mut child = Command::new(env!("CARGO_BIN_EXE_pdcast"))
                .args(args)
                .stderr(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .unwrap();
            let pid = child.id();
            // an output's temporary, not the probe of the folder check made before the lock
            let writing = || {
                let t = temps(out, Some(pid));
                t.iter()
                    .any(|p| !p.to_string_lossy().contains(".write-check.tmp-"))
            };
            let seen = wait_for(120, || writing() || child.try_wait().unwrap().is_some());
            assert!(seen, "{name}: B neither wrote nor ended");
            let lock = std::fs::read_to_string(&lock_file).unwrap_or_default();
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
            // None: killed; Some(0): it had finished, try again
            (child.wait().unwrap().code().is_none()).then_some((pid, lock))
        })
        .unwrap_or_else(|| panic!("{name}: B ended five times before a temporary file was seen"));
    assert!(
        lock.starts_with(&format!("{pid} ")),
        "{name}: B did not hold the lock: {lock:?}"
    );
    let after = contents(out);
    for (p, bytes) in &before {
        assert!(
            after.get(p) == Some(bytes),
            "{name}: {} is not A's after the kill",
            p.display()
        );
    }
    let c = run_args(next);
    let e = stderr(&c);
    assert!(c.status.success(), "{name} C: {e}");
    let left = temps(out, None);
    assert!(left.is_empty(), "{name}: {left:?} left after the next run");
    e
}

/// `args` with the value of `--config` replaced by `cfg` and `extra` appended.
fn with_config(args: &[String], cfg: &Path, extra: &[String]) -> Vec<String> {
    let mut v = args.to_vec();
    if let Some(i) = v.iter().position(|a| a == "--config") {
        v[i + 1] = s(cfg);
    }
    v.extend_from_slice(extra);
    v
}

/// [`killed_part_way`] for `name` of [`out_commands`] into a fresh folder; `eval` and `predict`
/// run C with a config that names the Oracle (warned, not refused: docs/formats.md), and `eval`
/// C reads a LiDAR cache that holds what a killed writer left.
fn command_killed_part_way(name: &str) {
    let d = tmpdir(&format!("killed-{name}"));
    let smoke = smoke_cfg();
    let oracle = d.join("oracle.yaml");
    let text = std::fs::read_to_string(&smoke).unwrap();
    std::fs::write(&oracle, text.replacen("name: pdcast", "name: oracle", 1)).unwrap();
    let cache = d.join("cache");
    let stale = cache
        .join("depth/kitti360")
        .join(format!(".x.depth.0.tmp-{}", 0x7fff_fff0));
    let out = d.join("out");
    let (_, args) = out_commands(&out, &smoke)
        .into_iter()
        .find(|(n, _)| *n == name)
        .unwrap();
    let next = match name {
        "eval" => {
            std::fs::create_dir_all(stale.parent().unwrap()).unwrap();
            std::fs::write(&stale, b"half").unwrap();
            let set = format!("data.cache_dir={}", s(&cache));
            with_config(&args, &oracle, &["--set".into(), set])
        }
        "predict" => with_config(&args, &oracle, &[]),
        _ => args.clone(),
    };
    let e = killed_part_way(name, &out, &args, &next);
    let warning = "warning: the checkpoint holds pdcast; the config's model section \
                   (oracle) is not used";
    let warned = matches!(name, "eval" | "predict");
    assert_eq!(e.contains(warning), warned, "{name}: {e}");
    if name == "eval" {
        assert!(
            !stale.exists(),
            "the LiDAR cache's stale temporary file is left"
        );
    }
}

#[test]
fn eval_killed_part_way_then_warned_of_the_configs_model_and_the_lidar_cache_cleaned() {
    command_killed_part_way("eval");
}

#[test]
fn predict_killed_part_way_then_warned_of_the_configs_model() {
    command_killed_part_way("predict");
}

/// Not in `make test` (CI budget): `stream` takes its lock and removes its temporaries through
/// the code `predict` shares with it (`cli/forecast_io.rs`), which the test above covers.
#[test]
#[ignore]
fn stream_killed_part_way() {
    command_killed_part_way("stream");
}

#[test]
fn export_killed_part_way() {
    command_killed_part_way("export");
}

#[test]
fn gen_data_killed_part_way_leaves_no_tree_and_the_next_run_no_temporary() {
    let d = tmpdir("killed-gen");
    // gen-data: the killed run leaves no tree at --out, the next one no <out>.tmp-<pid>
    let gen = |out: &Path| -> Vec<String> {
        [
            "gen-data",
            "kitti360",
            "--sequences",
            "1",
            "--frames",
            "40",
            "--height",
            "64",
        ]
        .map(String::from)
        .into_iter()
        .chain(["--width", "192", "--threads", "1", "--out", &s(out)].map(String::from))
        .collect()
    };
    let first = d.join("gen").join("a");
    let o = run_args(&gen(&first));
    assert!(o.status.success(), "{}", stderr(&o));
    let whole = contents(&first);
    let out = d.join("gen").join("b");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args(gen(&out))
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let tmp = d.join("gen").join(format!("b.tmp-{}", child.id()));
    assert!(
        wait_for(60, || tmp.join("data_2d_raw").exists()),
        "gen-data wrote no tree"
    );
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    child.wait().unwrap();
    assert!(!out.exists() && tmp.exists());
    let o = run_args(&gen(&out));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("removed 1 stale temporary folder(s)"),
        "{}",
        stderr(&o)
    );
    assert!(!tmp.exists() && out.join("synthetic_manifest.json").is_file());
    assert_eq!(contents(&first), whole);
}

#[test]
fn a_pose_that_sends_every_pixel_to_infinity_stops_training_with_an_error() {
    use data_fixtures::SEQ;
    let d = tmpdir("infinite-grid");
    let root = d.join("k360");
    data_fixtures::kitti360(&root);
    // translations of ±3e38 m, alternating: finite in f32, their differences are not
    let poses = root.join(format!("data_poses/{SEQ}/poses.txt"));
    let text: String = std::fs::read_to_string(&poses)
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: Vec<String> = l.split_whitespace().map(String::from).collect();
            let f: i64 = v[0].parse().unwrap();
            v[4] = if f % 2 == 0 { "3e38" } else { "-3e38" }.into();
            v.join(" ") + "\n"
        })
        .collect();
    std::fs::write(&poses, text).unwrap();
    let cfg = d.join("cfg.yaml");
    let smoke = std::fs::read_to_string(repo("configs/smoke.yaml")).unwrap();
    std::fs::write(
        &cfg,
        smoke.replace(
            "root: data/synthetic/kitti360",
            &format!("root: {}", s(&root)),
        ),
    )
    .unwrap();
    let run = d.join("run");
    let mut args: Vec<String> = ["train", "--config", &s(&cfg), "--run-dir", &s(&run)]
        .map(String::from)
        .to_vec();
    args.extend(SMALL.map(String::from));
    args.extend(
        [
            "--set",
            "loss.photometric.poses=exact",
            "--set",
            "train.steps=2",
        ]
        .map(String::from),
    );
    let o = run_args(&args);
    fails(
        &o,
        2,
        &[
            "photometric loss: the warp grid at scale 0 is not finite",
            "poses",
        ],
    );
    assert!(!run.join("step-00000001.safetensors").exists());
}
