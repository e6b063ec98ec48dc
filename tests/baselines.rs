//! The paper's baselines and oracle through the engine: each trains a 2-step smoke run with
//! `pdcast train` (exit 0, finite losses in metrics.jsonl, a checkpoint that
//! `registry::load_checkpoint_task` rebuilds and runs); [Depth + PS](+) trained apart freezes the
//! other branch; `pdcast eval` gives each its rows (model and last seen frame); the Oracle is
//! refused by `predict`; and the full-size parameter counts of every model (docs/benchmarks.md).
use pdcast::config::Config;
use pdcast::model::task::{ForecastTask, FrameInput};
use pdcast::run::{build_task, load_checkpoint_task};
use std::collections::BTreeMap;
use std::path::Path;
use tch::{Device, Kind, Tensor};

mod common;

/// `pdcast train --config configs/<config> --set train.steps=<steps> <sets>` in a fresh run
/// directory, from the repository root; returns the run directory and stderr.
fn train(config: &str, name: &str, steps: u64, sets: &[&str]) -> (common::TestDir, String) {
    common::smoke_data();
    let run = common::tmpdir(name);
    let mut args = vec![
        "train".to_string(),
        "--config".into(),
        common::repo(&format!("configs/{config}"))
            .display()
            .to_string(),
    ];
    args.extend(["--run-dir".into(), run.display().to_string()]);
    for s in [format!("train.steps={steps}")]
        .into_iter()
        .chain(sets.iter().map(|s| s.to_string()))
    {
        args.extend(["--set".into(), s]);
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args(&args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("running pdcast train");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "pdcast train {config}: {err}");
    (run, err)
}

/// Every line of metrics.jsonl: `loss` and each `loss_*` term finite; returns the lines.
fn finite_metrics(run: &Path, steps: usize) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(run.join("metrics.jsonl")).expect("metrics.jsonl");
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("metrics line"))
        .collect();
    assert_eq!(lines.len(), steps, "{text}");
    for l in &lines {
        let terms: Vec<(&String, f64)> = l
            .as_object()
            .expect("object")
            .iter()
            .filter(|(k, _)| k.starts_with("loss"))
            .map(|(k, v)| (k, v.as_f64().expect("number")))
            .collect();
        for key in [
            "loss",
            "loss_photo",
            "loss_smooth",
            "loss_sem",
            "loss_center",
            "loss_offset",
        ] {
            assert!(terms.iter().any(|(k, _)| *k == key), "{key} missing: {l}");
        }
        assert!(
            terms.iter().all(|(_, v)| v.is_finite()),
            "non-finite loss: {l}"
        );
    }
    lines
}

/// The checkpoint of step `step` rebuilt through the registry, and its forward on random frames.
fn reload(run: &Path, step: u64, model: &str) -> (Config, ForecastTask) {
    let ck = run.join(format!("step-{step:08}.safetensors"));
    assert!(ck.is_file(), "no checkpoint {}", ck.display());
    let (cfg, task) = load_checkpoint_task(&ck, &[]).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(cfg.model.name, model);
    let [h, w] = cfg.data.resize;
    let (h, w) = (h as i64, w as i64);
    let horizons = cfg.data.horizons.clone();
    let t = match task.model.input() {
        FrameInput::Past => cfg.data.past_frames as i64,
        FrameInput::Targets => horizons.len() as i64,
    };
    let frames = Tensor::rand([1, t, 3, h, w], (Kind::Float, Device::Cpu));
    let out = tch::no_grad(|| task.model.forward_t(&frames, &horizons, false));
    assert_eq!(out.keys().copied().collect::<Vec<_>>(), horizons);
    for o in out.values() {
        assert_eq!(o.semantic.size(), [1, 14, h, w]);
        assert_eq!(o.offset.size(), [1, 2, h, w]);
        assert_eq!(o.disp[0].size(), [1, 1, h, w]);
        for x in [&o.semantic, &o.center, &o.offset, &o.disp[0]] {
            assert!(x.isfinite().all().int64_value(&[]) == 1);
        }
    }
    (cfg, task)
}

/// `pdcast eval` of the step-`step` checkpoint on 2 samples: the model's row and the
/// last-seen-frame row, every horizon of the config, and the report naming the model.
fn eval_rows(config: &str, run: &Path, step: u64, model: &str) -> serde_json::Value {
    let out = run.join("eval");
    let ck = run.join(format!("step-{step:08}.safetensors"));
    let cfg = common::repo(&format!("configs/{config}"));
    let j = common::eval_json(&cfg, &[&ck], &out, 2, &[]);
    assert_eq!(j["model"], model);
    let horizons = Config::load(&cfg, &[]).unwrap().data.horizons;
    for row in [&j, &j["last_seen_frame"]] {
        let got: Vec<&String> = row["horizons"].as_object().unwrap().keys().collect();
        assert_eq!(got.len(), horizons.len(), "{model}: {got:?}");
        for h in &horizons {
            let x = &row["horizons"][format!("t+{h}")];
            assert_eq!(x["frames"], 2, "{model} t+{h}");
            let p = x["pdcq"].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&p), "{model} t+{h}: pdcq {p}");
            assert!(x["depth"]["rmse"].as_f64().unwrap() > 0.0);
        }
    }
    assert_eq!(
        j["horizons"]["t+0"],
        j["last_seen_frame"]["horizons"]["t+0"]
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains(&format!("| {model} |")), "{md}");
    j
}

#[test]
fn codeps_plus_trains_reloads_and_evaluates() {
    // with CoDEPS's own conventions (plain-mean centre/offset, jittered photometric images,
    // ImageNet-normalised PoseNet input)
    let sets = [
        "loss.instance_reduction=mean",
        "loss.photometric_images=augmented",
        "model.pose_input=imagenet",
        // and scale augmentation: crops of 0.5..1 of the frame zoomed back to the feed size
        "data.crop_scale=[0.5, 1.0]",
        "data.crop_resize=true",
        // the TensorBoard forecast pictures of a non-PDCast model
        "train.image_every=1",
    ];
    let (run, _) = train("codeps_plus_smoke.yaml", "codeps_plus", 2, &sets);
    let events: u64 = std::fs::read_dir(run.join("tb"))
        .expect("tb/")
        .map(|e| e.unwrap().metadata().unwrap().len())
        .sum();
    assert!(
        events > 10_000,
        "pictures make the event file large, got {events} bytes"
    );
    finite_metrics(&run, 2);
    let (cfg, task) = reload(&run, 2, "codeps_plus");
    assert_eq!(task.model.past_frames(), 2);
    assert_eq!(cfg.data.past_frames, 3);
    eval_rows("codeps_plus_smoke.yaml", &run, 2, "codeps_plus");
    // its ResNet-101 checkpoints are about 1 GB: do not leave them in the temp folder
    std::fs::remove_dir_all(&run).unwrap();
}

#[test]
fn oracle_trains_reloads_and_evaluates() {
    let (run, _) = train("oracle_smoke.yaml", "oracle", 2, &[]);
    finite_metrics(&run, 2);
    let (_, task) = reload(&run, 2, "oracle");
    assert_eq!(task.model.input(), FrameInput::Targets);
    assert!(task
        .vs
        .variables()
        .keys()
        .all(|k| !k.starts_with("temporal.") && !k.starts_with("forecast.")));
    // evaluated on the target frames themselves, so its rows differ from the last seen frame's
    let j = eval_rows("oracle_smoke.yaml", &run, 2, "oracle");
    let differs = ["t+1", "t+3", "t+5"]
        .iter()
        .any(|h| j["horizons"][h] != j["last_seen_frame"]["horizons"][h]);
    assert!(differs, "the oracle's future rows equal its t+0 copy");
    // predict has no target frames to give it: a clear error, nothing written
    let dir =
        common::smoke_data().join("data_2d_raw/2013_05_28_drive_0000_sync/image_00/data_rect");
    let frames: Vec<String> = (10..14)
        .map(|i| dir.join(format!("{i:010}.png")).display().to_string())
        .collect();
    let out = run.join("predict");
    let ck = run.join("step-00000002.safetensors");
    let cfg = common::repo("configs/oracle_smoke.yaml");
    let mut args = vec![
        "predict",
        "--config",
        cfg.to_str().unwrap(),
        "--checkpoint",
        ck.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--frames",
    ];
    args.extend(frames.iter().map(String::as_str));
    let o = common::pdcast(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("error:") && err.contains("pdcast eval"),
        "{err}"
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&run).unwrap();
}

#[test]
fn depth_ps_plus_trains_together_and_apart() {
    let (run, _) = train("depth_ps_plus_smoke.yaml", "depth_ps_plus", 2, &[]);
    finite_metrics(&run, 2);
    reload(&run, 2, "depth_ps_plus");
    eval_rows("depth_ps_plus_smoke.yaml", &run, 2, "depth_ps_plus");
    std::fs::remove_dir_all(&run).unwrap();

    // apart: only the depth branch (and PoseNet) learns; the panoptic branch keeps its init
    let (run, err) = train(
        "depth_ps_plus_smoke.yaml",
        "depth_ps_plus_apart",
        1,
        &["model.depth_ps_plus.train=depth"],
    );
    finite_metrics(&run, 1);
    let (cfg, trained) = reload(&run, 1, "depth_ps_plus");
    let fresh = build_task(&cfg).unwrap_or_else(|e| panic!("{e:#}"));
    let (a, b) = (trained.vs.variables(), fresh.vs.variables());
    let trainable = a.values().filter(|v| v.requires_grad()).count();
    assert!(
        err.contains(&format!("{trainable} trainable tensors")),
        "{err}"
    );
    let grad = |prefix: &str| {
        a.iter()
            .filter(|(k, v)| k.starts_with(prefix) && v.requires_grad())
            .count()
    };
    assert_eq!(grad("panoptic."), 0, "the panoptic branch is not frozen");
    assert_eq!(grad("depth.") + grad("pose."), trainable);
    let changed = |prefix: &str| {
        a.iter()
            .filter(|(k, v)| k.starts_with(prefix) && !v.equal(&b[*k]))
            .count()
    };
    assert_eq!(changed("panoptic."), 0, "a frozen branch changed");
    assert!(changed("depth.") > 0 && changed("pose.") > 0);
    std::fs::remove_dir_all(&run).unwrap();
}

/// Trainable parameters of every model at full size (Swin-T, ResNet-101, CoDEPS decoders,
/// PoseNet), grouped by top-level prefix; the table in docs/benchmarks.md comes from this output
/// (`make test-one T=baselines F=parameter_counts -- --nocapture`).
#[test]
fn parameter_counts_at_full_size() {
    let count = |name: &str| -> BTreeMap<String, i64> {
        let cfg =
            Config::from_yaml(&format!("device: cpu\nmodel:\n  name: {name}\n"), &[]).unwrap();
        let t = build_task(&cfg).unwrap_or_else(|e| panic!("{e:#}"));
        let mut groups = BTreeMap::new();
        for (k, v) in t.vs.variables() {
            if v.requires_grad() {
                let top = k.split('.').next().unwrap_or("").to_string();
                *groups.entry(top).or_insert(0) += v.numel() as i64;
                *groups.entry("total".to_string()).or_insert(0) += v.numel() as i64;
            }
        }
        eprintln!("{name}: {groups:?}");
        groups
    };
    let (pd, cp, dp, or) = (
        count("pdcast"),
        count("codeps_plus"),
        count("depth_ps_plus"),
        count("oracle"),
    );
    // CoDEPS parts (docs/benchmarks.md): ResNet-101 without fc, decoders, PoseNet without fc
    assert_eq!(cp["encoder"], 44_549_160 - 2_049_000);
    assert_eq!(cp["depth_head"], 9_014_100);
    assert_eq!(cp["semantic_head"], 9_042_190);
    assert_eq!(cp["instance_head"], 784_403);
    assert_eq!(cp["pose"], 11_698_920 - 513_000 + 1_314_572);
    let decoders = cp["depth_head"] + cp["semantic_head"] + cp["instance_head"];
    for m in [&pd, &or] {
        assert_eq!(
            m["depth_head"] + m["semantic_head"] + m["instance_head"],
            decoders
        );
    }
    // [Depth + PS](+) = PDCast + one more trunk; the Oracle = PDCast without temporal/forecast
    let trunk = pd["encoder"] + pd["temporal"] + pd["forecast"] + pd["adapter"];
    assert_eq!(dp["depth"] + dp["panoptic"], 2 * trunk + decoders);
    assert_eq!(or["total"], pd["total"] - pd["temporal"] - pd["forecast"]);
}
