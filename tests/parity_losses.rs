//! Parity of `pdcast::loss` with the PyTorch implementations in `tools/reference/losses.py`
//! (written from nianticlabs/monodepth2 @ b676244 `layers.py`, `trainer.py` and
//! bowenc0221/panoptic-deeplab @ cf8e20b, CoDEPS @ 555c306): every scalar loss within 1e-5
//! relative, every intermediate map (SSIM, reprojection, back-projection, grid, warp) within 1e-5
//! of its scale. The auto-masking noise is drawn from torch's generator after the same seed on
//! both sides, and also passed explicitly.
mod common;
use anyhow::{ensure, Result};
use pdcast::loss::photometric::{reprojection_loss, ssim, warp, BackprojectDepth, Project3D};
use pdcast::loss::{
    bootstrapped_cross_entropy, center_loss, edge_aware_smoothness, multiscale_photometric_loss,
    offset_loss, supervised_depth_loss, HardPixelMining, PhotometricConfig, PhotometricInputs,
    SupervisedDepthKind,
};
use pdcast::model::depth_decoder::disp_to_depth;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use tch::{Device, Tensor};

/// 1e-5 relative (84 ulp): the losses are elementwise maps and means whose only reorderings are
/// the reductions (SSIM's 3×3 pools, the means); the comparisons do not depend on the thread
/// count, and `make test-isa` measures them uncapped and capped (docs/benchmarks.md,
/// "Tolerances from measured floors": the largest is far below 1e-5 on both).
const REL: f64 = 1e-5;
/// `torch.manual_seed` before the reference's multi-scale loss (tools/reference/losses.py).
const NOISE_SEED: i64 = 123;

fn python() -> String {
    std::env::var("PDCAST_PYTHON")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin/python").to_string())
}

/// The reference values, generated once per test binary and read by each test.
fn fixture() -> HashMap<String, Tensor> {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    let file = FILE.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("parity_losses");
        let out = Command::new(python())
            .args(["tools/reference/losses.py", "--out"])
            .arg(&dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("running tools/reference/losses.py");
        assert!(
            out.status.success(),
            "losses.py: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir.join("losses.safetensors")
    });
    pdcast::tensor_io::read(file)
        .expect("reading the loss fixture")
        .tensors
}

fn record(what: &str, rel: f64) {
    common::measured(&format!("parity_losses/{what}"), rel, f64::NAN, REL);
}

fn scalar(what: &str, got: &Tensor, want: &Tensor) -> Result<()> {
    ensure!(got.dim() == 0, "{what}: not 0-d but {:?}", got.size());
    let (g, w) = (got.double_value(&[]), want.double_value(&[]));
    let rel = (g - w).abs() / w.abs().max(1e-12);
    println!("{what}: rust {g:.8} reference {w:.8} rel {rel:.2e}");
    record(what, rel);
    ensure!(
        rel <= REL,
        "{what}: {g} vs {w} (relative {rel:.3e} > {REL})"
    );
    Ok(())
}

fn map(what: &str, got: &Tensor, want: &Tensor) -> Result<()> {
    ensure!(
        got.size() == want.size(),
        "{what}: shape {:?} vs {:?}",
        got.size(),
        want.size()
    );
    let d = (got - want).abs().max().double_value(&[]);
    let scale = want.abs().max().double_value(&[]).max(1e-12);
    println!(
        "{what} {:?}: max |diff| {d:.2e} (max |ref| {scale:.3})",
        got.size()
    );
    record(what, d / scale);
    ensure!(
        d <= REL * scale,
        "{what}: max |diff| {d:.3e} > {REL}·{scale}"
    );
    Ok(())
}

#[test]
fn ssim_reprojection_and_warping() -> Result<()> {
    let f = &fixture();
    let (src, target) = (&f["source0"], &f["target"]);
    map("ssim", &ssim(src, target), &f["ssim"])?;
    map(
        "reprojection",
        &reprojection_loss(src, target, 0.85),
        &f["reprojection"],
    )?;
    let (h, w) = (target.size()[2], target.size()[3]);
    let disp = f["disp0"].upsample_bilinear2d([h, w], false, None, None);
    let depth = disp_to_depth(&disp, 0.1, 100.0).1;
    map("depth", &depth, &f["depth0"])?;
    let cam = BackprojectDepth::new(h, w, Device::Cpu).forward(&depth, &f["inv_k"]);
    map("cam_points", &cam, &f["cam_points"])?;
    let grid = Project3D::new(h, w).forward(&cam, &f["k"], &f["pose0"]);
    map("grid", &grid, &f["grid"])?;
    map("warped", &warp(src, &grid, true), &f["warped"])
}

#[test]
fn edge_aware_smoothness_matches() -> Result<()> {
    let f = &fixture();
    scalar(
        "smoothness scale 1",
        &edge_aware_smoothness(&f["disp1"], &f["target_scaled1"])?,
        &f["smooth_scale1"],
    )
}

#[test]
fn multiscale_photometric_with_automasking() -> Result<()> {
    let f = &fixture();
    let disps: Vec<Tensor> = (0..4)
        .map(|s| f[&format!("disp{s}")].shallow_clone())
        .collect();
    let scaled: Vec<Tensor> = (0..4)
        .map(|s| f[&format!("target_scaled{s}")].shallow_clone())
        .collect();
    let sources = [f["source0"].shallow_clone(), f["source1"].shallow_clone()];
    let poses = [f["pose0"].shallow_clone(), f["pose1"].shallow_clone()];
    let inp = PhotometricInputs {
        disps: &disps,
        target: &f["target"],
        target_scaled: &scaled,
        sources: &sources,
        poses: &poses,
        k: &f["k"],
        inv_k: &f["inv_k"],
        min_depth: 0.1,
        max_depth: 100.0,
    };
    let cfg = PhotometricConfig::default();
    // noise from torch's generator, seeded as the reference seeds it
    tch::manual_seed(NOISE_SEED);
    let out = multiscale_photometric_loss(&inp, &cfg, None)?;
    scalar("photo (seeded noise)", &out.photo, &f["photo"])?;
    scalar("smooth", &out.smooth, &f["smooth"])?;
    let selected: Vec<f64> = out
        .identity_selection
        .iter()
        .map(|s| s.to_kind(tch::Kind::Float).sum(None).double_value(&[]))
        .collect();
    let want: Vec<f64> = (0..4).map(|s| f["selected"].double_value(&[s])).collect();
    ensure!(
        selected == want,
        "identity selection counts {selected:?} vs {want:?}"
    );
    // the same noise twice gives the same loss
    tch::manual_seed(NOISE_SEED);
    let again = multiscale_photometric_loss(&inp, &cfg, None)?;
    ensure!(
        again.photo.equal(&out.photo),
        "seeded noise is not deterministic"
    );
    let noise: Vec<Tensor> = (0..4)
        .map(|s| f[&format!("noise{s}")].shallow_clone())
        .collect();
    let given = multiscale_photometric_loss(&inp, &cfg, Some(&noise))?;
    scalar("photo (given noise)", &given.photo, &f["photo_given_noise"])?;
    let plain = PhotometricConfig {
        automask: false,
        ..cfg
    };
    scalar(
        "photo (no automask)",
        &multiscale_photometric_loss(&inp, &plain, None)?.photo,
        &f["photo_no_automask"],
    )?;
    // bad input is an error, not a panic
    let short = PhotometricInputs {
        poses: &poses[..1],
        ..inp
    };
    ensure!(multiscale_photometric_loss(&short, &cfg, None).is_err());
    Ok(())
}

#[test]
fn bootstrapped_cross_entropy_matches() -> Result<()> {
    let f = &fixture();
    let (logits, labels, sw) = (&f["logits"], &f["labels"], &f["semantic_weights"]);
    let m = HardPixelMining::default();
    scalar(
        "bce top 20%",
        &bootstrapped_cross_entropy(logits, labels, Some(sw), &m)?,
        &f["bce_top20"],
    )?;
    let all = HardPixelMining {
        top_k_ratio: 1.0,
        ..m.clone()
    };
    scalar(
        "bce all pixels",
        &bootstrapped_cross_entropy(logits, labels, None, &all)?,
        &f["bce_all"],
    )?;
    let min50 = HardPixelMining {
        min_pixels: 50,
        ..m.clone()
    };
    scalar(
        "bce min 50 pixels",
        &bootstrapped_cross_entropy(logits, labels, Some(sw), &min50)?,
        &f["bce_min50"],
    )?;
    let probs = logits.softmax(1, tch::Kind::Float);
    scalar(
        "bce on probabilities (CoDEPS)",
        &bootstrapped_cross_entropy(&probs, labels, Some(sw), &m)?,
        &f["bce_probs"],
    )?;
    let bad = labels.ones_like() * 7; // class 7 of 5
    ensure!(
        bootstrapped_cross_entropy(logits, &bad, None, &m).is_err(),
        "out-of-range labels must be an error"
    );
    Ok(())
}

#[test]
fn center_and_offset_losses_match() -> Result<()> {
    let f = &fixture();
    let (cp, cg, cw) = (&f["center_pred"], &f["center_gt"], &f["center_weights"]);
    let (op, og, ow) = (&f["offset_pred"], &f["offset_gt"], &f["offset_weights"]);
    scalar(
        "center plain",
        &center_loss(cp, cg, None)?,
        &f["center_plain"],
    )?;
    scalar(
        "center weighted",
        &center_loss(cp, cg, Some(cw))?,
        &f["center_weighted"],
    )?;
    scalar(
        "offset plain",
        &offset_loss(op, og, None)?,
        &f["offset_plain"],
    )?;
    scalar(
        "offset weighted",
        &offset_loss(op, og, Some(ow))?,
        &f["offset_weighted"],
    )
}

#[test]
fn supervised_depth_losses_match() -> Result<()> {
    let f = &fixture();
    let (p, g) = (&f["pred_depth"], &f["gt_depth"]);
    scalar(
        "depth L1",
        &supervised_depth_loss(p, g, SupervisedDepthKind::L1)?,
        &f["depth_l1"],
    )?;
    scalar(
        "depth SILog",
        &supervised_depth_loss(p, g, SupervisedDepthKind::Silog)?,
        &f["depth_silog"],
    )
}

/// The photometric and smoothness terms are differentiable with respect to the disparities and
/// the pose parameters (grid_sample, back-projection), with finite, non-zero gradients.
#[test]
fn photometric_gradients_reach_disparity_and_pose() -> Result<()> {
    use pdcast::model::pose::transformation_from_parameters;
    let f = &fixture();
    let disps: Vec<Tensor> = (0..4)
        .map(|s| f[&format!("disp{s}")].copy().set_requires_grad(true))
        .collect();
    let scaled: Vec<Tensor> = (0..4)
        .map(|s| f[&format!("target_scaled{s}")].shallow_clone())
        .collect();
    let aa =
        (Tensor::ones([2, 1, 3], (tch::Kind::Float, Device::Cpu)) * 0.01).set_requires_grad(true);
    let t =
        (Tensor::ones([2, 1, 3], (tch::Kind::Float, Device::Cpu)) * 0.1).set_requires_grad(true);
    let poses = [
        transformation_from_parameters(&aa, &t, false),
        f["pose1"].shallow_clone(),
    ];
    let sources = [f["source0"].shallow_clone(), f["source1"].shallow_clone()];
    let inp = PhotometricInputs {
        disps: &disps,
        target: &f["target"],
        target_scaled: &scaled,
        sources: &sources,
        poses: &poses,
        k: &f["k"],
        inv_k: &f["inv_k"],
        min_depth: 0.1,
        max_depth: 100.0,
    };
    let out = multiscale_photometric_loss(&inp, &PhotometricConfig::default(), None)?;
    (&out.photo + &out.smooth * 1e-3).backward();
    for (what, g) in [
        ("disp0", disps[0].grad()),
        ("disp3", disps[3].grad()),
        ("axisangle", aa.grad()),
        ("translation", t.grad()),
    ] {
        let finite = g.isfinite().all().int64_value(&[]) == 1;
        let norm = g.norm().double_value(&[]);
        println!("d loss / d {what}: norm {norm:.3e}");
        ensure!(
            finite && norm > 0.0,
            "{what}: gradient finite {finite}, norm {norm}"
        );
    }
    Ok(())
}
