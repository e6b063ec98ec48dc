//! `train` warns once when the depth map goes flat (train.flat_depth): a run forced into a
//! collapse (smoothness alone at a huge weight and a high learning rate drives the disparity's
//! sigmoid to one end within a few steps) prints the warning, and every step logs the spread to
//! metrics.jsonl and to TensorBoard (`train/depth_spread`).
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
        "train.steps=8",
        "--set",
        "train.log_every=1",
        "--set",
        "train.image_every=0",
        "--set",
        "data.horizons=[0]",
        "--set",
        "data.batch_size=1",
        "--set",
        "loss.weights.photo=0",
        "--set",
        "loss.weights.smooth=1e4",
        "--set",
        "optim.lr=1e-2",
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
    assert_eq!(spreads.len(), 8);
    // the untrained map varies (its spread is above the threshold); the warning names the
    // first step of a run of three flat logged steps
    assert!(spreads[0] > 0.005, "{spreads:?}");
    let since: usize = warnings[0]
        .trim_start_matches("warning: depth map flat since step ")
        .split(' ')
        .next()
        .and_then(|s| s.parse().ok())
        .expect("a step in the warning");
    let flat = |i: usize| spreads[i - 1] < 0.005;
    assert!(
        (since..since + 3).all(flat) && !flat(since - 1),
        "{} vs {spreads:?}",
        warnings[0]
    );
    let tb: Vec<u8> = std::fs::read_dir(run.join("tb"))
        .unwrap()
        .flat_map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    let tag = b"train/depth_spread";
    assert!(tb.windows(tag.len()).any(|w| w == tag), "no TensorBoard scalar");
}
