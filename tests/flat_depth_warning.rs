//! `train` warns once when the depth map is flat (train.flat_depth): a run whose depth range is
//! forced down to [10, 10.05] m (whatever the decoder learns, the log-depth varies by under
//! 0.005 over an image) prints the warning after `logged_steps` logged steps, naming the step
//! the flat run began, and every step logs the spread to metrics.jsonl and to TensorBoard
//! (`train/depth_spread`). A collapse reached by training itself is chaotic (on the same tree
//! it depends on the thread count, docs/results.md), so the test forces the flat map by config.
mod common;
use common::{pdcast, smoke_data, tmpdir};

#[test]
fn a_run_forced_into_a_flat_depth_map_warns_once() {
    let data = smoke_data();
    let dir = tmpdir("flat-depth");
    let run = dir.join("run");
    let root = format!("data.root={}", data.display());
    let out = pdcast(&[
        "train",
        "--config",
        common::repo("configs/smoke.yaml").to_str().unwrap(),
        "--run-dir",
        run.to_str().unwrap(),
        "--set",
        &root,
        "--set",
        "train.steps=5",
        "--set",
        "train.log_every=1",
        "--set",
        "train.image_every=0",
        "--set",
        "data.horizons=[0]",
        "--set",
        "data.batch_size=1",
        "--set",
        "model.depth_decoder.min_depth=10",
        "--set",
        "model.depth_decoder.max_depth=10.05",
        "--set",
        "train.flat_depth.logged_steps=3",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let warnings: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("warning: depth map flat since step"))
        .collect();
    assert_eq!(warnings.len(), 1, "one warning expected:\n{err}");
    let spreads: Vec<f64> = std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["depth_spread"].as_f64().expect("depth_spread logged")
        })
        .collect();
    assert_eq!(spreads.len(), 5);
    assert!(spreads.iter().all(|&s| s < 0.005), "{spreads:?}");
    assert!(
        warnings[0].starts_with("warning: depth map flat since step 1 "),
        "{}",
        warnings[0]
    );
    assert!(
        warnings[0].contains("for 3 logged steps"),
        "{}",
        warnings[0]
    );
    let tb: Vec<u8> = std::fs::read_dir(run.join("tb"))
        .unwrap()
        .flat_map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    let tag = b"train/depth_spread";
    assert!(
        tb.windows(tag.len()).any(|w| w == tag),
        "no TensorBoard scalar"
    );
}
