//! What the long commands print when stderr is not a terminal (a CI log): one plain progress line
//! every 10 % of the work, no per-batch lines from the evaluator; and the demo's closing note.
//! The trainer's lines are checked by tests/smoke_train.rs on its 8-step run.
mod common;
use common::{pdcast, repo, tmpdir};

/// The plain progress lines of job `what` in `stderr`: each line's `N/M (P%)` part.
fn progress_lines(stderr: &str, what: &str, unit: &str) -> Vec<String> {
    let head = format!("{what}: {unit} ");
    stderr
        .lines()
        .filter_map(|l| l.strip_prefix(&head)?.split_once(')'))
        .map(|(share, _)| format!("{share})"))
        .collect()
}

#[test]
fn gen_data_prints_a_line_every_10_percent() {
    let d = tmpdir("progress-gen");
    let extra = [
        "--sequences",
        "2",
        "--frames",
        "20",
        "--height",
        "32",
        "--width",
        "64",
    ];
    let out = d.join("kitti360");
    let mut args = vec!["gen-data", "kitti360", "--out", out.to_str().unwrap()];
    args.extend(extra);
    let o = pdcast(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "gen-data: {err}");
    // 40 frames rendered on the thread pool: a line every 4 frames, none in between
    let want: Vec<String> = (1..=10)
        .map(|k| format!("{}/40 ({}%)", 4 * k, 10 * k))
        .collect();
    assert_eq!(progress_lines(&err, "gen-data", "frame"), want, "{err}");
}

#[test]
fn eval_prints_no_line_per_batch() {
    common::smoke_data();
    let d = tmpdir("progress-eval");
    let run = d.join("run");
    let cfg = repo("configs/smoke.yaml");
    let small = ["--set", "data.batch_size=1", "--set", "data.resize=[32,64]"];
    // the initialisation as a checkpoint (no training step)
    let mut args = vec!["train", "--config", cfg.to_str().unwrap()];
    args.extend(["--run-dir", run.to_str().unwrap(), "--stop-at-step", "0"]);
    args.extend(small);
    let o = pdcast(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "train: {err}");
    assert!(!err.contains("train: step"), "{err}");
    // 2 samples in batches of 1: the plain lines of the whole job, not `eval: 1 samples` ...
    let ckpt = run.join("step-00000000.safetensors");
    let out = d.join("eval");
    let mut args = vec!["eval", "--config", cfg.to_str().unwrap(), "--limit", "2"];
    args.extend(["--checkpoint", ckpt.to_str().unwrap()]);
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(small);
    let o = pdcast(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "eval: {err}");
    let lines = progress_lines(&err, "eval", "sample");
    assert_eq!(lines, ["1/2 (50%)", "2/2 (100%)"], "{err}");
    let per_batch = |l: &str| l.starts_with("eval: ") && l.ends_with(" samples");
    assert!(!err.lines().any(per_batch), "per-batch lines: {err}");
    assert!(
        err.contains("eval: sample 2/2 (100%) pdcast (1/1) · "),
        "{err}"
    );
}

#[test]
fn the_demo_says_what_its_numbers_are_around_the_table() {
    let out = std::process::Command::new("bash")
        .arg(repo("tools/demo.sh"))
        .arg("--note")
        .env("DEMO_STEPS", "40")
        .output()
        .unwrap();
    assert!(out.status.success());
    let note = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "40 steps from random weights",
        "a pipeline check, not a result",
        "`make benchmark`",
        "docs/results.md",
    ] {
        assert!(note.contains(needle), "note lacks `{needle}`: {note}");
    }
    // the script prints it just before `eval` prints the table, and as its last words
    let script = std::fs::read_to_string(repo("tools/demo.sh")).unwrap();
    let lines: Vec<&str> = script.lines().map(str::trim).collect();
    let eval = lines
        .iter()
        .position(|l| l.starts_with("$BIN eval "))
        .expect("the demo runs eval");
    assert_eq!(lines[eval - 1], "note below", "note before the table");
    let last = lines.iter().rev().find(|l| !l.is_empty()).unwrap();
    assert_eq!(*last, "note above", "the demo's last words");
}

#[test]
fn the_benchmark_driver_relays_a_stage_s_progress_lines() {
    let d = tmpdir("progress-relay");
    let log = d.join("stage.log");
    std::fs::write(&log, "train: step 9/9 (100%) of an earlier run\n").unwrap();
    // a stand-in stage: two progress lines and other output on its stderr, then exit 3
    let stage = "echo 'train: step 1/2 (50%) loss 1.0' >&2; echo other; sleep 0.3; \
                 echo 'train: step 2/2 (100%) loss 0.9' >&2; exit 3";
    let code = format!(
        "import sys; sys.path.insert(0, {tools:?}); import stage_progress as s\n\
         print('exit', s.run_logged(['sh', '-c', {stage:?}], {log:?}, '.', 'benchmark: x', False))",
        tools = repo("tools").display().to_string(),
        log = log.display().to_string(),
    );
    let o = std::process::Command::new(common::python())
        .args(["-c", &code])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want =
        "benchmark: x: step 1/2 (50%) loss 1.0\nbenchmark: x: step 2/2 (100%) loss 0.9\nexit 3\n";
    assert_eq!(out, want);
    let logged = std::fs::read_to_string(&log).unwrap();
    assert!(
        logged.ends_with("other\ntrain: step 2/2 (100%) loss 0.9\n"),
        "{logged}"
    );
}
