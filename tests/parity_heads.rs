//! Parity of the decoders with the PyTorch implementations in `tools/reference/heads.py`
//! (written from nianticlabs/monodepth2 @ b676244 `networks/depth_decoder.py`, `pose_decoder.py`,
//! `layers.py` and robot-learning-freiburg/CoDEPS @ 555c306 `models/*_head.py`). Each module is
//! full size (real channel counts) on random encoder features of a 64×96 image; weights load
//! through the strict loader, so the variable names and shapes must equal the PyTorch state dict
//! exactly; outputs must agree within 4× the reference's own floor (heads.py at 1 thread on the other
//! instruction set), in eval and, for the BN heads, train mode.
//! `parameter_counts_at_full_size` checks the counts against hand counts of the CoDEPS modules and
//! torchvision's published ResNet counts (docs/benchmarks.md).
mod common;
use anyhow::{ensure, Context, Result};
use pdcast::model::depth_decoder::{DecoderLayout, DepthDecoder, DepthDecoderConfig};
use pdcast::model::panoptic_decoder::{
    InstanceHead, PanopticDecoder, PanopticDecoderConfig, SemanticHead,
};
use pdcast::model::pose::{
    get_translation_matrix, rot_from_axisangle, transformation_from_parameters, PoseDecoder,
    PoseNet,
};
use pdcast::model::resnet::{ResNet, ResNetDepth};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use tch::{nn, Device, Tensor};

const R18: [i64; 5] = [64, 64, 128, 256, 512];
const R101: [i64; 5] = [64, 256, 512, 1024, 2048];

fn python() -> String {
    std::env::var("PDCAST_PYTHON")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin/python").to_string())
}

fn fixtures() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("parity_heads");
        let out = Command::new(python())
            .args(["tools/reference/heads.py", "--out"])
            .arg(&dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("running tools/reference/heads.py");
        assert!(
            out.status.success(),
            "heads.py: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
}

/// The io tensors of fixture `name`, and a store loaded strictly from its weights by `build`.
fn load<T>(name: &str, build: impl FnOnce(nn::Path) -> T) -> Result<(nn::VarStore, T, Io)> {
    let mut vs = nn::VarStore::new(Device::Cpu);
    let module = build(vs.root());
    let file = fixtures().join(format!("{name}_weights.safetensors"));
    let report = pdcast::weights::load_strict(&mut vs, &file, &[])?;
    ensure!(
        report.is_ok() && report.missing_allowed.is_empty(),
        "{report}"
    );
    let t = pdcast::tensor_io::read(&fixtures().join(format!("{name}_io.safetensors")))?.tensors;
    let io = Io {
        name: name.to_string(),
        t,
    };
    Ok((vs, module, io))
}

fn feats(io: &Io) -> Vec<Tensor> {
    (0..5)
        .map(|i| io[&format!("f{i}")].shallow_clone())
        .collect()
}

/// One fixture's io tensors and their floor: heads.py again at 1 thread on the other instruction
/// set (common::fixture_floor), max |Δ| per tensor.
struct Io {
    name: String,
    t: HashMap<String, Tensor>,
}

impl std::ops::Index<&str> for Io {
    type Output = Tensor;
    fn index(&self, k: &str) -> &Tensor {
        &self.t[k]
    }
}

fn floor() -> &'static HashMap<String, f64> {
    static FLOOR: OnceLock<HashMap<String, f64>> = OnceLock::new();
    FLOOR.get_or_init(|| common::fixture_floor("tools/reference/heads.py", &[], fixtures()))
}

/// `got` against `io[key]`. Tolerance: 4 × the reference's own floor on that tensor, at least
/// 4 × 64 ulp of its magnitude (docs/benchmarks.md, "Tolerances from measured floors").
fn check(what: &str, got: &Tensor, io: &Io, key: &str) -> Result<()> {
    let want = &io[key];
    ensure!(
        got.size() == want.size(),
        "{what}: shape {:?} vs {:?}",
        got.size(),
        want.size()
    );
    let d = (got - want).abs().max().double_value(&[]);
    let scale = want.abs().max().double_value(&[]);
    let fl = floor()[&format!("{}_io.safetensors/{key}", io.name)];
    let tol = common::tol_from_floor(fl, 4.0, 64.0, scale);
    common::measured(&format!("parity_heads/{what}"), d, fl, tol);
    println!(
        "{what} {:?}: max |diff| {d:.3e} (max |ref| {scale:.3}, floor {fl:.3e})",
        got.size()
    );
    ensure!(d <= tol, "{what}: max |diff| {d} > {tol} (floor {fl})");
    Ok(())
}

fn check_depth(name: &str, layout: DecoderLayout, enc: &[i64; 5]) -> Result<()> {
    let cfg = DepthDecoderConfig {
        layout,
        ..Default::default()
    };
    let (_vs, dec, io) = load(name, |p| DepthDecoder::new(p, enc, &cfg))?;
    let out = tch::no_grad(|| dec.forward_t(&feats(&io), false));
    for (s, d) in out.disp.iter().enumerate() {
        check(&format!("{name} disp{s}"), d, &io, &format!("disp{s}"))?;
    }
    Ok(())
}

#[test]
fn monodepth2_depth_decoder() -> Result<()> {
    check_depth("depth_md2", DecoderLayout::Monodepth2, &R18)
}

#[test]
fn codeps_depth_head() -> Result<()> {
    check_depth("depth_codeps", DecoderLayout::Codeps, &R101)
}

#[test]
fn codeps_semantic_head() -> Result<()> {
    let (_vs, head, io) = load("semantic", |p| SemanticHead::new(p, &R101, 14))?;
    let logits = tch::no_grad(|| head.forward_t(&feats(&io), false));
    check("semantic logits", &logits, &io, "semantic")
}

#[test]
fn codeps_instance_head_eval_and_train() -> Result<()> {
    let (vs, head, io) = load("instance", |p| InstanceHead::new(p, &R101, true))?;
    for mode in ["eval", "train"] {
        let out = tch::no_grad(|| head.forward_t(&feats(&io), mode == "train"));
        check(
            &format!("{mode} center"),
            &out.center,
            &io,
            &format!("{mode}_center"),
        )?;
        check(
            &format!("{mode} offset"),
            &out.offset,
            &io,
            &format!("{mode}_offset"),
        )?;
        let tm = out.thing_mask.context("thing mask head was built")?;
        check(
            &format!("{mode} thing_mask"),
            &tm,
            &io,
            &format!("{mode}_thing_mask"),
        )?;
    }
    let k = "decoder.net.fuse_0.1.running_mean";
    check(
        "running mean after train",
        &vs.variables()[k],
        &io,
        &format!("after_train.{k}"),
    )
}

#[test]
fn pose_decoder_and_transforms() -> Result<()> {
    let (_vs, dec, io) = load("pose_decoder", |p| PoseDecoder::new(p, 512, 1, 2))?;
    let out = tch::no_grad(|| dec.forward_t(&[io["last"].shallow_clone()], false));
    check("axisangle", &out.axisangle, &io, "axisangle")?;
    check("translation", &out.translation, &io, "translation")?;
    let (aa, t) = (&io["aa_big"], &io["t_big"]);
    check(
        "rot_from_axisangle",
        &rot_from_axisangle(aa),
        &io,
        "rot_big",
    )?;
    check(
        "get_translation_matrix",
        &get_translation_matrix(t),
        &io,
        "trans_big",
    )?;
    check(
        "T·R",
        &transformation_from_parameters(aa, t, false),
        &io,
        "m_big",
    )?;
    check(
        "Rᵀ·T(−t)",
        &transformation_from_parameters(aa, t, true),
        &io,
        "m_big_inv",
    )
}

#[test]
fn posenet_predicts_monodepth2_poses() -> Result<()> {
    let (_vs, net, io) = load("posenet", PoseNet::new)?;
    let (tgt, src) = (&io["target"], &io["source"]);
    let past = tch::no_grad(|| net.predict_pose(tgt, src, true, false));
    let future = tch::no_grad(|| net.predict_pose(tgt, src, false, false));
    check("T(past source)", &past, &io, "past")?;
    check("T(future source)", &future, &io, "future")
}

fn count(build: impl FnOnce(nn::Path)) -> i64 {
    let vs = nn::VarStore::new(Device::Cpu);
    build(vs.root());
    vs.trainable_variables()
        .iter()
        .map(|t| t.numel() as i64)
        .sum()
}

/// Learnable parameters (BN affine included, running statistics not) of every network at full
/// size; the numbers in docs/benchmarks.md come from this test's output.
#[test]
fn parameter_counts_at_full_size() {
    let codeps = DepthDecoderConfig::default();
    let md2 = DepthDecoderConfig {
        layout: DecoderLayout::Monodepth2,
        ..Default::default()
    };
    let counts = [
        (
            "ResNet-18 (no fc)",
            count(|p| drop(ResNet::new(p, ResNetDepth::R18, 1))),
            11_176_512,
        ),
        (
            "ResNet-101 (no fc)",
            count(|p| drop(ResNet::new(p, ResNetDepth::R101, 1))),
            42_500_160,
        ),
        (
            "PoseNet encoder (ResNet-18, 6-ch)",
            count(|p| drop(ResNet::new(p, ResNetDepth::R18, 2))),
            11_185_920,
        ),
        (
            "PoseDecoder",
            count(|p| drop(PoseDecoder::new(p, 512, 1, 2))),
            1_314_572,
        ),
        ("PoseNet", count(|p| drop(PoseNet::new(p))), 12_500_492),
        (
            "DepthDecoder CoDEPS, R101 channels",
            count(|p| drop(DepthDecoder::new(p, &R101, &codeps))),
            9_014_100,
        ),
        (
            "DepthDecoder Monodepth2, R18 channels",
            count(|p| drop(DepthDecoder::new(p, &R18, &md2))),
            3_152_724,
        ),
        (
            "SemanticHead, R101 channels, 14 classes",
            count(|p| drop(SemanticHead::new(p, &R101, 14))),
            9_042_190,
        ),
        (
            "InstanceHead, R101 channels",
            count(|p| drop(InstanceHead::new(p, &R101, false))),
            784_403,
        ),
        (
            "InstanceHead + thing mask",
            count(|p| drop(InstanceHead::new(p, &R101, true))),
            792_085,
        ),
        (
            "PanopticDecoder, R101 channels, 14 classes",
            count(|p| {
                drop(PanopticDecoder::new(
                    p,
                    &R101,
                    &PanopticDecoderConfig::default(),
                ))
            }),
            9_042_190 + 784_403,
        ),
    ];
    for (name, n, want) in counts {
        println!("| {name} | {n} |");
        assert_eq!(n, want, "{name}");
    }
}
