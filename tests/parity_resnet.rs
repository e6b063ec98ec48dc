//! Parity of `model::resnet` with torchvision (pytorch/vision v0.26 `torchvision/models/resnet.py`)
//! through `tools/convert_weights.py resnet`: `tools/reference/resnet.py` writes randomly
//! initialised torchvision ResNet-18 / ResNet-101 checkpoints (BN statistics randomised) and
//! their Monodepth2 `ResnetEncoder` features; the converter turns the `.pth` files into pdcast
//! names; the Rust networks load them with the strict loader and must reproduce the five features
//! within 4 × the reference's own floor (resnet.py again at 1 thread on the other
//! instruction set), in eval mode (running statistics) and train mode (batch statistics and the
//! running-statistic update), including the 6-channel PoseNet encoder whose conv1 the converter
//! adapts as Monodepth2 does (`cat([w, w], 1) / 2`).
mod common;
use anyhow::{ensure, Context, Result};
use pdcast::model::resnet::{adapt_conv1_weight, ResNet, ResNetDepth};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use tch::{nn, Device, Tensor};

fn python() -> String {
    std::env::var("PDCAST_PYTHON")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin/python").to_string())
}

fn run(args: &[&str]) -> Result<String> {
    let out = Command::new(python())
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .with_context(|| format!("running {} {args:?}", python()))?;
    ensure!(
        out.status.success(),
        "{args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Fixture directory, generated once per test binary; the converted weights beside it.
fn fixtures() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("parity_resnet");
        let d = dir.to_str().expect("utf-8 tmp dir");
        run(&["tools/reference/resnet.py", "--out", d]).expect("tools/reference/resnet.py");
        for (src, dst, n) in [
            ("resnet18.pth", "resnet18.safetensors", "1"),
            ("resnet101.pth", "resnet101.safetensors", "1"),
            ("resnet18.pth", "posenet.safetensors", "2"),
        ] {
            let (src, dst) = (dir.join(src), dir.join(dst));
            let report = run(&[
                "tools/convert_weights.py",
                "resnet",
                "--input",
                src.to_str().unwrap(),
                "--output",
                dst.to_str().unwrap(),
                "--num-input-images",
                n,
            ])
            .expect("tools/convert_weights.py resnet");
            assert!(report.contains("dropped"), "converter report: {report}");
        }
        // the converted files are all the tests read; the .pth files are 225 MB
        for pth in ["resnet18.pth", "resnet101.pth"] {
            std::fs::remove_file(dir.join(pth)).expect("removing a converted .pth");
        }
        dir
    })
}

/// The reference outputs' floor (common::fixture_floor): resnet.py again at 1 thread on the
/// other instruction set; max |Δ| per `file/tensor`.
fn floor() -> &'static HashMap<String, f64> {
    static FLOOR: OnceLock<HashMap<String, f64>> = OnceLock::new();
    FLOOR.get_or_init(|| common::fixture_floor("tools/reference/resnet.py", &[], fixtures()))
}

fn read(name: &str) -> Result<HashMap<String, Tensor>> {
    Ok(pdcast::tensor_io::read(&fixtures().join(name))?.tensors)
}

fn build(depth: ResNetDepth, n: i64, weights: &str) -> Result<(nn::VarStore, ResNet)> {
    let mut vs = nn::VarStore::new(Device::Cpu);
    let net = ResNet::new(vs.root(), depth, n);
    let report = pdcast::weights::load_strict(&mut vs, &fixtures().join(weights), &[])?;
    ensure!(
        report.missing_allowed.is_empty() && report.is_ok(),
        "{report}"
    );
    Ok((vs, net))
}

fn max_diff(a: &Tensor, b: &Tensor) -> Result<f64> {
    ensure!(
        a.size() == b.size(),
        "shapes {:?} vs {:?}",
        a.size(),
        b.size()
    );
    Ok((a - b).abs().max().double_value(&[]))
}

/// Compares the five features with `{mode}_f{i}` of the reference file `file`, printing the
/// worst difference. Tolerance: 4 × the reference's own floor on that feature, at least 4 × 64
/// ulp of its magnitude (docs/benchmarks.md, "Tolerances from measured floors").
fn check_features(
    net: &ResNet,
    io: &HashMap<String, Tensor>,
    file: &str,
    mode: &str,
    what: &str,
) -> Result<()> {
    let train = mode == "train";
    let feats = tch::no_grad(|| net.forward_t(&io["input"], train));
    for (i, f) in feats.iter().enumerate() {
        let key = format!("{mode}_f{i}");
        let r = &io[&key];
        let d = max_diff(f, r)?;
        let scale = r.abs().max().double_value(&[]);
        let fl = floor()[&format!("{file}/{key}")];
        let tol = common::tol_from_floor(fl, 4.0, 64.0, scale);
        common::measured(&format!("parity_resnet/{what} {key}"), d, fl, tol);
        println!(
            "{what} {mode} f{i} {:?}: max |diff| {d:.3e} (max |ref| {scale:.3}, floor {fl:.3e})",
            f.size()
        );
        ensure!(
            d <= tol,
            "{what} {mode} f{i}: max |diff| {d} > {tol} (floor {fl})"
        );
    }
    Ok(())
}

fn check_running_stats(vs: &nn::VarStore, io: &HashMap<String, Tensor>) -> Result<()> {
    let vars = vs.variables();
    for name in ["bn1", "layer4.1.bn2"] {
        for stat in ["running_mean", "running_var"] {
            let k = format!("{name}.{stat}");
            let key = format!("after_train.{k}");
            let d = max_diff(&vars[&k], &io[&key])?;
            // the same rule as the features: 4 × the reference's floor, at least 4 × 64 ulp
            let scale = io[&key].abs().max().double_value(&[]);
            let fl = floor()[&format!("resnet18_io.safetensors/{key}")];
            let tol = common::tol_from_floor(fl, 4.0, 64.0, scale);
            common::measured(
                &format!("parity_resnet/{k} after one train step"),
                d,
                fl,
                tol,
            );
            ensure!(
                d <= tol,
                "{k} after one train step: max |diff| {d} > {tol} (floor {fl})"
            );
        }
    }
    Ok(())
}

#[test]
fn resnet18_matches_torchvision() -> Result<()> {
    let io = read("resnet18_io.safetensors")?;
    let (vs, net) = build(ResNetDepth::R18, 1, "resnet18.safetensors")?;
    check_features(&net, &io, "resnet18_io.safetensors", "eval", "resnet18")?;
    check_features(&net, &io, "resnet18_io.safetensors", "train", "resnet18")?;
    check_running_stats(&vs, &io)
}

#[test]
fn resnet101_matches_torchvision() -> Result<()> {
    let io = read("resnet101_io.safetensors")?;
    let (_vs, net) = build(ResNetDepth::R101, 1, "resnet101.safetensors")?;
    check_features(&net, &io, "resnet101_io.safetensors", "eval", "resnet101")
}

#[test]
fn posenet_encoder_matches_monodepth2_multi_image_resnet() -> Result<()> {
    let io = read("posenet_io.safetensors")?;
    let (vs, net) = build(ResNetDepth::R18, 2, "posenet.safetensors")?;
    // the converter's conv1 adaptation equals Monodepth2's and the Rust function's
    let w = &vs.variables()["conv1.weight"];
    ensure!(
        max_diff(w, &io["conv1_weight"])? == 0.0,
        "converted conv1 differs"
    );
    let w3 = &read("resnet18.safetensors")?["conv1.weight"];
    ensure!(
        max_diff(&adapt_conv1_weight(w3, 2)?, &io["conv1_weight"])? == 0.0,
        "adapt_conv1_weight differs"
    );
    check_features(
        &net,
        &io,
        "posenet_io.safetensors",
        "eval",
        "posenet encoder",
    )?;
    check_features(
        &net,
        &io,
        "posenet_io.safetensors",
        "train",
        "posenet encoder",
    )
}

#[test]
fn converter_refuses_mismatched_conv1() -> Result<()> {
    let dir = fixtures();
    let out = Command::new(python())
        .args(["tools/convert_weights.py", "resnet", "--input"])
        .arg(dir.join("posenet.safetensors"))
        .arg("--output")
        .arg(dir.join("bad.safetensors"))
        .args(["--num-input-images", "3"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()?;
    ensure!(out.status.code() == Some(2), "exit {:?}", out.status.code());
    let err = String::from_utf8_lossy(&out.stderr);
    ensure!(err.contains("6 input channels"), "stderr: {err}");
    ensure!(
        !dir.join("bad.safetensors").exists(),
        "nothing may be written on error"
    );
    Ok(())
}

/// `--prefix encoder.` writes Monodepth2/CoDEPS `ResnetEncoder` names; converting that file again
/// strips `encoder.` and gives back the torchvision names and the same tensors.
#[test]
fn converter_round_trips_the_monodepth2_prefix() -> Result<()> {
    let dir = fixtures();
    let (plain, md2, back) = (
        dir.join("resnet18.safetensors"),
        dir.join("resnet18_md2.safetensors"),
        dir.join("resnet18_back.safetensors"),
    );
    let p = |x: &PathBuf| x.to_str().unwrap().to_string();
    let r1 = run(&[
        "tools/convert_weights.py",
        "resnet",
        "--input",
        &p(&plain),
        "--output",
        &p(&md2),
        "--prefix",
        "encoder.",
    ])?;
    ensure!(
        r1.contains("conv1.weight -> encoder.conv1.weight"),
        "report: {r1}"
    );
    let r2 = run(&[
        "tools/convert_weights.py",
        "resnet",
        "--input",
        &p(&md2),
        "--output",
        &p(&back),
    ])?;
    ensure!(r2.contains("stripped prefix 'encoder.'"), "report: {r2}");
    let a = pdcast::tensor_io::read(&plain)?.tensors;
    let m = pdcast::tensor_io::read(&md2)?.tensors;
    let b = pdcast::tensor_io::read(&back)?.tensors;
    ensure!(
        m.keys().all(|k| k.starts_with("encoder.")) && m.len() == a.len(),
        "prefixed names"
    );
    ensure!(a.len() == b.len(), "{} vs {} tensors", a.len(), b.len());
    for (k, t) in &a {
        let u = b
            .get(k)
            .with_context(|| format!("{k} missing after the round trip"))?;
        ensure!(t.equal(u), "{k} changed in the round trip");
    }
    std::fs::remove_file(md2)?;
    std::fs::remove_file(back)?;
    Ok(())
}
