//! Bad input through the CLI (issue 21): every case of the census that corrupted, crashed or
//! passed silently, and other spellings and values of the same class. Each test asserts the exit
//! code, the message and that nothing was written or changed.
mod common;
mod data_fixtures;

use common::{pdcast, repo, tmpdir};
use std::collections::BTreeMap;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Asserts exit `code` and one `error:` line holding every needle; returns stderr.
fn fails(o: &Output, code: i32, needles: &[&str]) -> String {
    let e = stderr(o);
    assert_eq!(
        o.status.code(),
        Some(code),
        "stdout {}\nstderr {e}",
        stdout(o)
    );
    assert!(
        e.lines()
            .any(|l| l.starts_with("error: ") && needles.iter().all(|n| l.contains(n))),
        "no `error:` line with {needles:?} in:\n{e}"
    );
    e
}

/// Every file under `dir` with (inode, size, mtime): a write, a replacement (new inode) or a new
/// file changes it.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, (u64, u64, i64)> {
    let mut out = BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let m = std::fs::symlink_metadata(e.path()).unwrap();
            if m.is_dir() {
                todo.push(e.path());
            }
            out.insert(
                e.path(),
                (m.ino(), m.len(), m.mtime_nsec() + m.mtime() * 1_000_000_000),
            );
        }
    }
    out
}

fn smoke_cfg() -> String {
    repo("configs/smoke.yaml").display().to_string()
}

/// A step-0 smoke checkpoint, made once per test binary by `train --resume auto --stop-at-step
/// 0` in a run directory holding a stale temporary file of a killed run; with that run's stderr.
fn smoke_run() -> &'static (PathBuf, String) {
    static RUN: OnceLock<(PathBuf, String)> = OnceLock::new();
    // the shared run (a 150 MB checkpoint) goes when the test binary exits
    extern "C" fn remove_run() {
        if let Some((run, _)) = RUN.get() {
            let _ = std::fs::remove_dir_all(run);
        }
    }
    RUN.get_or_init(|| {
        unsafe { libc::atexit(remove_run) };
        common::smoke_data();
        let run = tmpdir("bad-input-run");
        // pid 0x7fff_fff0 is above any pid_max: its writer is certainly gone
        let stale = run.join(format!(".step-00000007.safetensors.tmp-{}", 0x7fff_fff0));
        std::fs::write(stale, vec![7u8; 1000]).unwrap();
        let o = pdcast(&[
            "train",
            "--config",
            &smoke_cfg(),
            "--run-dir",
            run.to_str().unwrap(),
            "--resume",
            "auto",
            "--stop-at-step",
            "0",
        ]);
        assert!(o.status.success(), "train: {}", stderr(&o));
        (run.keep(), stderr(&o))
    })
}

/// A small file that is a checkpoint by its metadata.
fn fake_checkpoint(p: &Path) {
    let meta = [("format", "pdcast-checkpoint-1"), ("state", "{}")]
        .map(|(k, v)| (k.to_string(), v.to_string()));
    let t = tch::Tensor::zeros([2], tch::kind::FLOAT_CPU);
    pdcast::tensor_io::write_checkpoint(p, &[("model.x".into(), t)], meta.into_iter().collect())
        .unwrap();
}

fn smoke_checkpoint() -> PathBuf {
    smoke_run().0.join("step-00000000.safetensors")
}

/// `pdcast eval` of the smoke checkpoint on `cfg` into `out`, with extra flags.
fn eval_smoke(cfg: &Path, out: &Path, extra: &[&str]) -> Output {
    let ckpt = smoke_checkpoint();
    let mut args = vec![
        "eval",
        "--config",
        cfg.to_str().unwrap(),
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    pdcast(&args)
}

#[test]
fn stale_temporaries_are_removed_and_a_fresh_start_is_announced() {
    let (run, err) = smoke_run();
    assert!(
        err.contains(&format!(
            "no checkpoint in {}: starting fresh",
            run.display()
        )),
        "{err}"
    );
    assert!(
        err.contains("removed 1 stale temporary file(s)") && err.contains("(1000 bytes freed)"),
        "{err}"
    );
    let left: Vec<_> = std::fs::read_dir(run)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn export_never_writes_over_its_input_or_a_checkpoint() {
    let ckpt = smoke_checkpoint();
    let run = ckpt.parent().unwrap().to_path_buf();
    let d = tmpdir("export-over");
    // other spellings of the same file: `..`, a symlink, a hard link
    let dotdot = run
        .join("..")
        .join(run.file_name().unwrap())
        .join("step-00000000.safetensors");
    let link = d.join("link.safetensors");
    std::os::unix::fs::symlink(&ckpt, &link).unwrap();
    let hard = run.join("hard.safetensors");
    std::fs::hard_link(&ckpt, &hard).unwrap();
    // and other runs' checkpoints, under any name (`format` = pdcast-checkpoint-1): one as the
    // output, one where the TorchScript export's streaming half `<stem>.encoder.pt` goes
    let (other, enc) = (d.join("other.pt"), d.join("split.encoder.pt"));
    for p in [&other, &enc] {
        fake_checkpoint(p);
    }
    let before = (snapshot(&run), snapshot(&d));
    let same = "the output is the input";
    let over = "refusing to write over a training checkpoint";
    for (format, out, why) in [
        ("safetensors", ckpt.clone(), same),
        ("safetensors", dotdot, same),
        ("safetensors", link.clone(), same),
        ("torchscript", hard.clone(), same),
        ("safetensors", other.clone(), over),
        ("torchscript", other.clone(), over),
        ("torchscript", d.join("split.pt"), over),
    ] {
        let o = pdcast(&[
            "export",
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--format",
            format,
            "--out",
            out.to_str().unwrap(),
        ]);
        fails(&o, 2, &[why]);
    }
    std::fs::remove_file(&hard).unwrap();
    let mut after_run = snapshot(&run);
    let mut before_run = before.0;
    before_run.remove(&hard);
    after_run.remove(&hard);
    assert_eq!(before_run, after_run, "the run directory changed");
    assert_eq!(before.1, snapshot(&d), "the export folder changed");
    std::fs::remove_dir_all(d).unwrap();
}

/// The fixture KITTI-360 tree (48×64, 12 frames) and a smoke config reading it (the smoke
/// model's 64×192 feed), with the folder's guard.
fn fixture_tree(name: &str) -> (common::TestDir, PathBuf, PathBuf) {
    let d = tmpdir(name);
    let root = d.join("k360");
    data_fixtures::kitti360(&root);
    let cfg = d.join("cfg.yaml");
    let smoke = std::fs::read_to_string(repo("configs/smoke.yaml")).unwrap();
    let text = smoke.replace(
        "root: data/synthetic/kitti360",
        &format!("root: {}", root.display()),
    );
    assert_ne!(text, smoke);
    std::fs::write(&cfg, text).unwrap();
    (d, root, cfg)
}

fn check_data(cfg: &Path) -> Output {
    pdcast(&["check-data", "--config", cfg.to_str().unwrap()])
}

/// Asserts check-data exits 2 with a `problem:` line naming `file` and `what`.
fn has_problem(cfg: &Path, file: &str, what: &str) {
    let o = check_data(cfg);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(2), "{out}\n{}", stderr(&o));
    assert!(
        out.lines()
            .any(|l| l.starts_with("problem: ") && l.contains(file) && l.contains(what)),
        "no problem `{what}` for {file} in:\n{out}"
    );
}

#[test]
fn bad_intrinsics_and_poses_are_errors_everywhere() {
    use data_fixtures::{CX, CY, FX, H, SEQ, W};
    let (_dir, root, cfg) = fixture_tree("calib");
    let persp = root.join("calibration/perspective.txt");
    let good = std::fs::read_to_string(&persp).unwrap();
    let p_rect = |fx: f64, fy: f64, cx: f64| {
        format!("P_rect_00: {fx} 0 {cx} 0 0 {fy} {CY} 0 0 0 1 0\nR_rect_00: 1 0 0 0 1 0 0 0 1\nS_rect_00: {W} {H}\n")
    };
    for (text, what) in [
        (p_rect(0.0, FX, CX), "focal lengths must be > 0"),
        (p_rect(FX, -3.0, CX), "focal lengths must be > 0"),
        (p_rect(FX, FX, 500.0), "principal point"),
        (
            good.replace(
                "R_rect_00: 1 0 0 0 1 0 0 0 1",
                "R_rect_00: 2 0 0 0 1 0 0 0 1",
            ),
            "not orthonormal",
        ),
        (
            good.replace("P_rect_00: 40", "P_rect_00: nan"),
            "not a number",
        ),
    ] {
        std::fs::write(&persp, &text).unwrap();
        has_problem(&cfg, "calibration", what);
    }
    std::fs::write(&persp, &good).unwrap();
    let poses = root.join(format!("data_poses/{SEQ}/poses.txt"));
    let good_poses = std::fs::read_to_string(&poses).unwrap();
    std::fs::write(
        &poses,
        good_poses.replacen(" 1 0 0 0 0 1 0 0 0 0 1 ", " 1 0 0 0 0 1 0 0 0 0 3 ", 1),
    )
    .unwrap();
    has_problem(
        &cfg,
        "poses.txt",
        "line 1 (frame 0): rotation is not orthonormal",
    );
    std::fs::write(&poses, &good_poses).unwrap();

    // fx = 0 (the census case): check-data, train and eval all stop with the key, no signal
    std::fs::write(&persp, p_rect(0.0, FX, CX)).unwrap();
    has_problem(&cfg, "perspective.txt", "P_rect_00");
    let run = tmpdir("calib-run");
    let o = pdcast(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--run-dir",
        run.to_str().unwrap(),
    ]);
    fails(
        &o,
        2,
        &["perspective.txt", "P_rect_00", "focal lengths must be > 0"],
    );
    assert_eq!(
        snapshot(&run).len(),
        0,
        "train wrote into its run directory"
    );
    let out = run.join("eval");
    let o = eval_smoke(&cfg, &out, &[]);
    fails(
        &o,
        2,
        &["perspective.txt", "P_rect_00", "focal lengths must be > 0"],
    );
    assert!(!out.exists());
    for d in [root.parent().unwrap(), &run] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn semantic_ids_outside_the_label_table_are_reported_and_warned_once() {
    use data_fixtures::{k360_semantic, kitti360_semantic_path, save_gray8, FRAMES, H, W};
    let (_dir, root, cfg) = fixture_tree("semantic");
    // raw id 200 in a 3×2 corner of every label map (ids 0..=44 and 255 are in the tables)
    for f in 0..FRAMES {
        save_gray8(&kitti360_semantic_path(&root, f), W, H, |x, y| {
            if x < 3 && y < 2 {
                200
            } else {
                k360_semantic(f, x, y)
            }
        });
    }
    has_problem(
        &cfg,
        "semantic/0000000003.png",
        "raw id 200 on 6 pixels not in the label table",
    );
    let out = tmpdir("semantic-eval");
    let o = eval_smoke(&cfg, &out, &["--limit", "1"]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    let warned: Vec<&str> = e
        .lines()
        .filter(|l| l.contains("raw id 200 on 6 pixels"))
        .collect();
    assert!(!warned.is_empty(), "{e}");
    for w in &warned {
        assert!(
            w.starts_with("warning: ") && w.contains("read as ignore"),
            "{w}"
        );
        assert_eq!(
            warned.iter().filter(|v| v == &w).count(),
            1,
            "warned twice: {w}"
        );
    }
    for d in [root.parent().unwrap(), &out] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn eval_refuses_a_reading_term() {
    let out = tmpdir("reading-term-eval");
    let cfg = PathBuf::from(smoke_cfg());
    let o = eval_smoke(&cfg, &out, &["--set", "data.horizons=[-1,0,1]"]);
    fails(&o, 2, &["data.horizons", "Δ = -1 is a reading term"]);
    assert!(
        std::fs::read_dir(&out).map_or(true, |mut d| d.next().is_none()),
        "a refused eval wrote into --out"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn eval_names_a_missing_input_frame() {
    let (_dir, root, cfg) = fixture_tree("missing-frame");
    std::fs::remove_file(data_fixtures::kitti360_image_path(&root, 7)).unwrap();
    let out = tmpdir("missing-frame-eval");
    let o = eval_smoke(&cfg, &out, &["--limit", "1"]);
    let e = stderr(&o);
    assert!(
        e.lines()
            .any(|l| (l.starts_with("warning: ") || l.starts_with("error: "))
                && l.contains("data_rect/0000000007.png")
                && l.contains("missing frame 7")),
        "{e}"
    );
    for d in [root.parent().unwrap(), &out] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn config_values_and_keys_are_checked() {
    let d = tmpdir("config-values");
    let run = d.join("run");
    let cfg = smoke_cfg();
    let train = |sets: &[&str]| {
        let mut a = vec![
            "train",
            "--config",
            &cfg,
            "--run-dir",
            run.to_str().unwrap(),
        ];
        for s in sets {
            a.extend(["--set", s]);
        }
        pdcast(&a)
    };
    for (set, needles) in [
        (
            "data.horizons=[0,1,1,5]",
            &["data.horizons", "horizon 1 is listed twice"][..],
        ),
        (
            "data.horizons=[-4,0,1]",
            &[
                "data.horizons",
                "horizon -4 is before the oldest past frame t-3",
            ][..],
        ),
        (
            "data.horizons=[-2,-1]",
            &["data.horizons", "at least one forecast horizon"][..],
        ),
        (
            "data.photometric_offsets=[-1,1,-1]",
            &["offset -1 is listed twice"],
        ),
        ("threads=-1", &["key `threads`", "must be >= 0"]),
        ("data.workers=0", &["data.workers", "at least 1"]),
        ("data.prefetch=0", &["data.prefetch", "at least 1"]),
        (
            "data.size_multiple=0",
            &["data.size_multiple", "at least 1"],
        ),
        ("train.steps=-1", &["train.steps"]),
        (
            "data.intrinsics=[100,100,5000,10]",
            &["data.intrinsics", "principal point"],
        ),
        (
            "model.init.3.file=x",
            &["index 3 is out of range", "model.init"],
        ),
    ] {
        fails(&train(&[set]), 2, needles);
    }
    fails(
        &train(&["model.init=[]", "model.init.0.file=x"]),
        2,
        &["index 0 is out of range: `model.init` has 0 entries"],
    );
    assert!(!run.exists(), "a refused config created the run directory");
    // unsorted horizons stay allowed, and so do reading terms down to −(k−1)
    let c = pdcast::config::Config::from_yaml("data:\n  horizons: [5, 0, 3]\n", &[]).unwrap();
    assert_eq!(c.data.horizons, vec![5, 0, 3]);
    let c = pdcast::config::Config::from_yaml("data:\n  horizons: [-3, 0, 1]\n", &[]).unwrap();
    assert_eq!(c.data.forecast_horizons(), vec![0, 1]);
    assert_eq!(c.data.forecasts_only().horizons, vec![0, 1]);
    assert!(c.data.check_forecast_horizons().is_err());
    // an empty file (or one of comments only) is named as such
    for (name, text) in [
        ("empty.yaml", ""),
        ("comments.yaml", "# nothing\n\n  # here\n"),
    ] {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        for cmd in ["train", "check-data"] {
            fails(
                &pdcast(&[cmd, "--config", p.to_str().unwrap()]),
                2,
                &[name, "the file is empty"],
            );
        }
    }
    std::fs::remove_dir_all(d).unwrap();
}

fn png16(path: &Path, data: &[u16]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 2, data.to_vec())
        .unwrap()
        .save(path)
        .unwrap();
}

#[test]
fn score_refuses_two_folders_for_one_horizon_on_either_side() {
    let d = tmpdir("score-dup");
    for side in ["gt", "pred"] {
        png16(
            &d.join(side).join("t+1/a_panoptic.png"),
            &[0, 0, 11001, 11001],
        );
        png16(&d.join(side).join("t+1/a_depth.png"), &[256; 4]);
    }
    let out = d.join("m.json");
    let score = || {
        pdcast(&[
            "score",
            "--gt",
            d.join("gt").to_str().unwrap(),
            "--pred",
            d.join("pred").to_str().unwrap(),
            "--labels",
            "codeps14",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    assert!(score().status.success());
    std::fs::remove_file(&out).unwrap();
    std::fs::remove_file(d.join("report.md")).unwrap();
    for side in ["pred", "gt"] {
        let extra = d.join(side).join("t+01");
        std::fs::create_dir_all(&extra).unwrap();
        fails(
            &score(),
            2,
            &["t+01", "two folders for the same horizon t+1"],
        );
        assert!(!out.exists());
        std::fs::remove_dir(&extra).unwrap();
    }
    // `t+01` alone on the prediction side names the same horizon as GT `t+1`
    std::fs::rename(d.join("pred/t+1"), d.join("pred/t+01")).unwrap();
    assert!(score().status.success());
    // `--out` onto a scored PNG is an input too
    let png = d.join("gt/t+1/a_depth.png");
    let before = std::fs::read(&png).unwrap();
    let o = pdcast(&[
        "score",
        "--gt",
        d.join("gt").to_str().unwrap(),
        "--pred",
        d.join("pred").to_str().unwrap(),
        "--labels",
        "codeps14",
        "--out",
        png.to_str().unwrap(),
    ]);
    fails(&o, 2, &["is a file of the --gt folder"]);
    assert_eq!(std::fs::read(&png).unwrap(), before);
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn outputs_that_cannot_be_written_fail_before_the_work() {
    let d = tmpdir("unwritable");
    let blocker = d.join("blocker");
    std::fs::write(&blocker, b"a file, not a folder").unwrap();
    let under = blocker.join("sub");
    let ckpt = smoke_checkpoint();
    let (c, cfg) = (ckpt.to_str().unwrap(), smoke_cfg());
    let frames: Vec<String> = (10..14)
        .map(|i| {
            repo(&format!(
                "data/synthetic/kitti360/data_2d_raw/2013_05_28_drive_0000_sync/image_00/data_rect/{i:010}.png"
            ))
            .display()
            .to_string()
        })
        .collect();
    let u = under.to_str().unwrap();
    let json = under.join("m.json");
    let st = under.join("m.safetensors");
    let mut predict = vec![
        "predict",
        "--config",
        &cfg,
        "--checkpoint",
        c,
        "--out",
        u,
        "--frames",
    ];
    predict.extend(frames.iter().map(String::as_str));
    let cases: Vec<Vec<&str>> = vec![
        vec!["eval", "--config", &cfg, "--checkpoint", c, "--out", u],
        predict,
        vec![
            "score",
            "--gt",
            u,
            "--pred",
            u,
            "--labels",
            "codeps14",
            "--out",
            json.to_str().unwrap(),
        ],
        vec![
            "export",
            "--checkpoint",
            c,
            "--format",
            "safetensors",
            "--out",
            st.to_str().unwrap(),
        ],
        vec!["train", "--config", &cfg, "--run-dir", u],
    ];
    for args in cases {
        let t0 = std::time::Instant::now();
        let o = pdcast(&args);
        fails(&o, 2, &["blocker/sub", "cannot create the output folder"]);
        // refused up front, not after a forward pass over the data
        assert!(
            t0.elapsed().as_secs_f64() < 20.0,
            "{args:?} took {:?}",
            t0.elapsed()
        );
    }
    assert_eq!(std::fs::read(&blocker).unwrap(), b"a file, not a folder");
    assert_eq!(snapshot(&d).len(), 1);
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn resuming_with_another_config_lists_the_differing_keys() {
    let run = smoke_run().0.clone();
    let o = pdcast(&[
        "train",
        "--config",
        &smoke_cfg(),
        "--run-dir",
        run.to_str().unwrap(),
        "--resume",
        "auto",
        "--stop-at-step",
        "0",
        "--set",
        "optim.lr=0.001",
        "--set",
        "train.log_every=3",
    ]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("in 2 key(s): optim.lr, train.log_every"), "{e}");
}

fn losses(run: &Path) -> Vec<(u64, String)> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (v["step"].as_u64().unwrap(), v["loss"].to_string())
        })
        .collect()
}

#[test]
fn sigterm_stops_training_with_a_checkpoint_and_resume_continues_exactly() {
    common::smoke_data();
    let d = tmpdir("sigterm");
    let args = |run: &Path| -> Vec<String> {
        [
            "train",
            "--config",
            &smoke_cfg(),
            "--run-dir",
            run.to_str().unwrap(),
            "--set",
            "train.steps=3",
            "--set",
            "train.checkpoint_every=100",
            "--set",
            "train.image_every=0",
            "--set",
            "data.batch_size=1",
            "--set",
            "data.resize=[32,64]",
        ]
        .map(String::from)
        .to_vec()
    };
    let straight = d.join("straight");
    let o = pdcast(
        &args(&straight)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", stderr(&o));

    let run = d.join("interrupted");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args(args(&run))
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // after the first completed step (the handler is installed long before)
    let t0 = std::time::Instant::now();
    // complete lines only: the file may be read in the middle of a write
    let steps_done = || {
        std::fs::read_to_string(run.join("metrics.jsonl")).map_or(0, |t| t.matches('\n').count())
    };
    while steps_done() == 0 {
        assert!(t0.elapsed().as_secs() < 300, "no step within 300 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let o = child.wait_with_output().unwrap();
    let e = fails(
        &o,
        143,
        &["interrupted by SIGTERM after step", "--resume auto"],
    );
    let done = losses(&run).len() as u64;
    assert!((1..3).contains(&done), "{done} steps before stopping: {e}");
    let ckpt = run.join(format!("step-{done:08}.safetensors"));
    assert!(e.contains(&ckpt.display().to_string()), "{e}");
    assert!(ckpt.is_file());
    let names: Vec<String> = std::fs::read_dir(&run)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.contains(".tmp-")), "{names:?}");

    let mut resume = args(&run);
    resume.extend(["--resume".into(), "auto".into()]);
    let o = pdcast(&resume.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(losses(&run), losses(&straight), "the resumed run differs");
    std::fs::remove_dir_all(d).unwrap();
}
