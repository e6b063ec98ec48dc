//! What the long commands print when stderr is not a terminal (a CI log): one plain progress line
//! per tenth of the work, no per-batch lines from the evaluator; and the demo's closing note.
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
fn train_and_eval_print_a_line_per_tenth_and_no_batch_lines() {
    common::smoke_data();
    let d = tmpdir("progress");
    let run = d.join("run");
    let cfg = repo("configs/smoke.yaml");
    let small = ["--set", "data.batch_size=1", "--set", "data.resize=[32,64]"];
    let mut args = vec![
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--run-dir",
        run.to_str().unwrap(),
        "--set",
        "train.steps=12",
        "--set",
        "train.checkpoint_every=100",
        "--set",
        "train.image_every=0",
        "--set",
        "train.val_every=12",
        "--set",
        "train.val_samples=2",
    ];
    args.extend(small);
    let o = pdcast(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "train: {err}");
    // 12 steps: a line where another tenth is complete, so none at steps 1 and 7
    let want = [
        "2/12 (16%)",
        "3/12 (25%)",
        "4/12 (33%)",
        "5/12 (41%)",
        "6/12 (50%)",
        "8/12 (66%)",
        "9/12 (75%)",
        "10/12 (83%)",
        "11/12 (91%)",
        "12/12 (100%)",
    ];
    assert_eq!(progress_lines(&err, "train", "step"), want, "{err}");
    for l in err.lines().filter(|l| l.starts_with("train: step ")) {
        assert!(l.contains("loss ") && l.contains(", eta "), "{l}");
    }
    // the validation at step 12 ran (its line) without a line of its own per batch
    assert!(err.contains("step 12: validation"), "{err}");
    assert!(
        !err.contains("eval:"),
        "validation printed eval lines: {err}"
    );

    // `eval` of 4 samples in batches of 2: a line at 50 % and at 100 %, no per-batch count
    let ckpt = run.join("step-00000012.safetensors");
    let mut args = vec![
        "eval",
        "--config",
        cfg.to_str().unwrap(),
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--out",
        d.join("eval").to_str().unwrap().to_owned().leak(),
        "--limit",
        "4",
        "--set",
        "data.resize=[32,64]",
    ];
    args.extend(["--set", "data.batch_size=2"]);
    let o = pdcast(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "eval: {err}");
    assert_eq!(
        progress_lines(&err, "eval", "sample"),
        ["2/4 (50%)", "4/4 (100%)"],
        "{err}"
    );
    let per_batch = |l: &str| l.starts_with("eval: ") && l.ends_with(" samples");
    assert!(!err.lines().any(per_batch), "per-batch lines: {err}");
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
