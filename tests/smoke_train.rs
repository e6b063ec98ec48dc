//! The CI smoke training (issue 5): PDCast at full architecture with the small config on a
//! synthetic KITTI-360 tree, through the CLI. Checks the loss falls, every loss term is finite
//! and logged, checkpoints are written and reload, resume through the CLI is exact, and the
//! exports (safetensors, TorchScript: the whole forward and the streaming split) load in Python
//! and reproduce the Rust forward at batch sizes other than the traced one.
mod common;
use std::path::Path;

fn metrics(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Trains through the CLI; returns its stderr.
fn train(data: &Path, run: &Path, extra: &[&str]) -> String {
    let root = format!("data.root={}", data.display());
    let mut args = vec![
        "train",
        "--config",
        concat!(env!("CARGO_MANIFEST_DIR"), "/configs/smoke.yaml"),
        "--run-dir",
        run.to_str().unwrap(),
        "--set",
        &root,
        "--set",
        "train.steps=8",
        "--set",
        "train.checkpoint_every=4",
        "--set",
        "train.image_every=4",
    ];
    args.extend_from_slice(extra);
    let out = common::pdcast(&args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "train {extra:?} failed: {err}");
    err
}

#[test]
fn smoke_training_resume_and_export() {
    let dir = common::tmpdir("smoke");
    let data = dir.join("kitti360");
    let gen = common::pdcast(&[
        "gen-data",
        "kitti360",
        "--out",
        data.to_str().unwrap(),
        "--sequences",
        "2",
        "--frames",
        "30",
        "--height",
        "64",
        "--width",
        "192",
        "--seed",
        "3",
    ]);
    assert!(
        gen.status.success(),
        "{}",
        String::from_utf8_lossy(&gen.stderr)
    );

    // 8 steps straight
    let a = dir.join("straight");
    let log = train(
        &data,
        &a,
        &[
            "--set",
            "train.val_every=8",
            "--set",
            "train.val_samples=2",
            "--set",
            "train.best_metric=val_pdcq",
        ],
    );
    let ma = metrics(&a);
    assert_eq!(ma.len(), 8);
    // stderr is no terminal: a plain progress line every 10 % of the run (each of its 8 steps),
    // with the loss; the validation's evaluator prints no line per batch
    let lines: Vec<&str> = log
        .lines()
        .filter(|l| l.starts_with("train: step "))
        .collect();
    assert_eq!(lines.len(), 8, "{log}");
    for (i, l) in lines.iter().enumerate() {
        let share = format!("train: step {}/8 ({}%) loss ", i + 1, (i + 1) * 100 / 8);
        assert!(l.starts_with(&share) && l.contains(", eta "), "{l}");
    }
    assert!(
        log.contains("step 8: validation") && !log.contains("eval:"),
        "{log}"
    );
    // validation at the last step: PDC-Q in percent, also per horizon
    let v = ma[7]["val_pdcq"].as_f64().expect("val_pdcq logged");
    assert!((0.0..=100.0).contains(&v), "{v}");
    assert!(ma[7]["val_pdcq_t+3"].is_number() && ma[3].get("val_pdcq").is_none());
    for m in &ma {
        for k in [
            "loss",
            "lr",
            "samples_per_s",
            "loss_photo",
            "loss_smooth",
            "loss_sem",
            "loss_center",
            "loss_offset",
        ] {
            let v = m[k]
                .as_f64()
                .unwrap_or_else(|| panic!("{k} missing or not finite in {m}"));
            assert!(v.is_finite(), "{k} = {v}");
        }
        assert!(m["loss_photo"].as_f64().unwrap() > 0.0 && m["loss_sem"].as_f64().unwrap() > 0.0);
    }
    let loss: Vec<f64> = ma.iter().map(|m| m["loss"].as_f64().unwrap()).collect();
    let (first, last) = (
        loss[..3].iter().sum::<f64>() / 3.0,
        loss[5..].iter().sum::<f64>() / 3.0,
    );
    assert!(last < first, "loss did not fall: {loss:?}");
    assert!(
        std::fs::read_dir(a.join("tb")).unwrap().count() > 0,
        "no TensorBoard events"
    );

    // 4 + resume 4 = the same per-step losses, bit for bit
    let b = dir.join("split");
    train(&data, &b, &["--stop-at-step", "4"]);
    assert_eq!(metrics(&b).len(), 4);
    train(&data, &b, &["--resume", "auto"]);
    let mb = metrics(&b);
    let key = |v: &Vec<serde_json::Value>| {
        v.iter()
            .map(|m| (m["step"].clone(), m["loss"].to_string()))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        key(&ma),
        key(&mb),
        "resumed run differs from the straight run"
    );

    // `loss.depth_first_steps: 2`: the first two steps' loss is the depth terms alone, the
    // third adds the panoptic ones at the paper's weights (1, 10, 0.1)
    let c = dir.join("depth_first");
    train(
        &data,
        &c,
        &["--stop-at-step", "3", "--set", "loss.depth_first_steps=2"],
    );
    for m in metrics(&c) {
        let t = |k: &str| m[k].as_f64().unwrap();
        let depth = t("loss_photo") + 1e-3 * t("loss_smooth");
        let panoptic = t("loss_sem") + 10.0 * t("loss_center") + 0.1 * t("loss_offset");
        let want = if m["step"].as_u64() <= Some(2) {
            depth
        } else {
            depth + panoptic
        };
        assert!(
            panoptic > 0.0 && (t("loss") - want).abs() <= 1e-5 * want,
            "{m}"
        );
    }

    // `loss.panoptic_horizon_weights`: panoptic terms off at every horizon, depth terms at
    // `horizon_weights` 2, 1, 1, 1 → the loss is the depth terms alone and the logged panoptic
    // terms are 0; the same run with panoptic weights 0, 1, 0, 0 logs them again
    for (pan, zero) in [("[0,0,0,0]", true), ("[0,1,0,0]", false)] {
        let d = dir.join(format!("panoptic_weights_{zero}"));
        let set = format!("loss.panoptic_horizon_weights={pan}");
        train(
            &data,
            &d,
            &[
                "--stop-at-step",
                "1",
                "--set",
                &set,
                "--set",
                "loss.horizon_weights=[2,1,1,1]",
            ],
        );
        let m = &metrics(&d)[0];
        let t = |k: &str| m[k].as_f64().unwrap();
        let depth = t("loss_photo") + 1e-3 * t("loss_smooth");
        let panoptic = t("loss_sem") + 10.0 * t("loss_center") + 0.1 * t("loss_offset");
        assert_eq!(panoptic == 0.0, zero, "{m}");
        assert!(
            (t("loss") - depth - panoptic).abs() <= 1e-5 * t("loss"),
            "{m}"
        );
    }

    // the checkpoint reloads; exports load in Python and match the Rust forward
    let ckpt = a.join("step-00000008.safetensors");
    let (cfg, task) = pdcast::run::load_checkpoint_task(&ckpt, &[]).unwrap();
    let fixture = dir.join("io.safetensors");
    {
        // the Rust forward at batch 1 and 3; the modules are traced at batch 2
        let _g = tch::no_grad_guard();
        tch::manual_seed(5);
        let [h, w] = cfg.data.resize;
        let (lo, hi) = task.model.depth_range();
        let mut io = vec![];
        for b in [1i64, 3] {
            let x = tch::Tensor::rand(
                [b, 4, 3, h as i64, w as i64],
                (tch::Kind::Float, tch::Device::Cpu),
            );
            let out = task.model.forward_t(&x, &cfg.data.horizons, false);
            let packed = pdcast::cli::export::pack_outputs(&out, &cfg.data.horizons, lo, hi);
            io.push((format!("frames_b{b}"), x));
            io.push((format!("outputs_b{b}"), packed));
        }
        pdcast::tensor_io::write(&fixture, &io, Default::default()).unwrap();
    }
    let ts = dir.join("model.pt");
    let st = dir.join("model.safetensors");
    for (fmt, path) in [("torchscript", &ts), ("safetensors", &st)] {
        let out = common::pdcast(&[
            "export",
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--format",
            fmt,
            "--out",
            path.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "export {fmt}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let report = common::run_py(
        "tools/reference/check_export.py",
        &[
            ts.to_str().unwrap(),
            st.to_str().unwrap(),
            fixture.to_str().unwrap(),
            ckpt.to_str().unwrap(),
        ],
    );
    let v: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
    // the whole module and the streaming split (encoder per frame, forecaster on the window's
    // features), each at batch 1 and 3
    // 1e-3 absolute: TorchScript's graph fuses and reorders the same fp32 ops (a reordering
    // like another thread count or vector width, measured ~1e-5 here and capped, make test-isa)
    for key in ["whole_b1", "whole_b3", "split_b1", "split_b3"] {
        let d = v["max_abs_diff"][key].as_f64().unwrap();
        common::measured(&format!("smoke_train/export {key}"), d, f64::NAN, 1e-3);
        assert!(d < 1e-3, "{key}: {v}");
    }
    assert_eq!(v["model"], "pdcast");
    assert!(v["tensors"].as_u64().unwrap() > 100 && !v["has_pose"].as_bool().unwrap());
    // every exported tensor equals the checkpoint's, and none of the network's is left out
    assert_eq!(v["differing"], serde_json::json!([]), "{v}");
    assert_eq!(v["missing"], serde_json::json!([]), "{v}");
    let bad = common::pdcast(&[
        "export",
        "--checkpoint",
        dir.join("nope").to_str().unwrap(),
        "--format",
        "safetensors",
        "--out",
        "x",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    std::fs::remove_dir_all(dir).unwrap();
}
