//! `tools/convert_weights.py codeps` on a CoDEPS checkpoint fabricated by
//! `tools/reference/codeps_fixture.py` in the layout CoDEPS saves (robot-learning-freiburg/CoDEPS
//! @ 555c306 `io_utils/io_utils.py` `save_checkpoint`): the report
//! and the `error:` / exit 2 paths, strict loading into CoDEPS(+), into PDCast's decoders through
//! `model.init` (the paper's protocol) and into the two [Depth + PS](+) branches, and the outputs
//! against the PyTorch modules that hold the same weights (tools/reference/heads.py, torchvision).
use pdcast::config::Config;
use pdcast::model::depth_decoder::{DepthDecoder, DepthDecoderConfig};
use pdcast::model::panoptic_decoder::{PanopticDecoder, PanopticDecoderConfig};
use pdcast::model::task::ForecastTask;
use pdcast::run::build_task;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use tch::{nn, Device, Tensor};

mod common;

const R101: [i64; 5] = [64, 256, 512, 1024, 2048];
/// fp32 through ResNet-101 and a decoder, relative to 1 + the output's magnitude: the bound
/// each comparison may not exceed; below it, each is held to 4 × the reference's own floor
/// (codeps_fixture.py again at 1 thread on the other instruction set), at least 4 × 64 ulp
/// (`check`, docs/benchmarks.md "Tolerances from measured floors").
const TOL: f64 = 1e-4;

/// The reference outputs' floor, per `codeps_io.safetensors/<name>`.
fn floor() -> &'static std::collections::HashMap<String, f64> {
    static FLOOR: OnceLock<std::collections::HashMap<String, f64>> = OnceLock::new();
    FLOOR.get_or_init(|| {
        common::fixture_floor("tools/reference/codeps_fixture.py", &[], &fixture().dir)
    })
}

/// `got` against the reference `io[name]`, relative to 1 + its magnitude.
fn check(name: &str, got: &Tensor, io: &std::collections::HashMap<String, Tensor>) {
    let want = &io[name];
    let d = rel(got, want);
    let scale = 1.0 + want.abs().max().double_value(&[]);
    let fl = floor()[&format!("codeps_io.safetensors/{name}")] / scale;
    let tol = common::tol_from_floor(fl, 4.0, 64.0, 1.0).min(TOL);
    common::measured(&format!("convert_codeps/{name}"), d, fl, tol);
    assert!(
        d <= tol,
        "{name}: relative max diff {d} > {tol} (floor {fl})"
    );
}

/// Converted files and the outputs of every converter run, made once per test process.
struct Fixture {
    dir: PathBuf,
    all: Output,
    untrusted: Output,
    bad: Output,
    bad_only: Output,
}

fn convert(dir: &Path, args: &[&str]) -> Output {
    Command::new(common::python())
        .arg(common::repo("tools/convert_weights.py"))
        .arg("codeps")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("running tools/convert_weights.py")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "convert_weights.py codeps failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("convert_codeps");
        let _ = std::fs::remove_dir_all(&dir);
        common::run_py(
            "tools/reference/codeps_fixture.py",
            &["--out", dir.to_str().unwrap()],
        );
        let ck = ["--input", "codeps_checkpoint.pth", "--trust-pickle"];
        let all = convert(&dir, &[&ck[..], &["--output", "all.safetensors"]].concat());
        for (only, out) in [
            ("decoders", "decoders.safetensors"),
            ("depth_head", "depth_head.safetensors"),
            ("semantic_head,instance_head", "panoptic.safetensors"),
        ] {
            ok(&convert(
                &dir,
                &[&ck[..], &["--only", only, "--output", out]].concat(),
            ));
        }
        let untrusted = convert(
            &dir,
            &[
                "--input",
                "codeps_checkpoint.pth",
                "--output",
                "untrusted.safetensors",
            ],
        );
        let bad = convert(
            &dir,
            &[
                "--input",
                "codeps_bad.pth",
                "--trust-pickle",
                "--output",
                "bad.safetensors",
            ],
        );
        let bad_only = convert(
            &dir,
            &[
                "--input",
                "codeps_bad.pth",
                "--trust-pickle",
                "--only",
                "depth",
                "--output",
                "bad.safetensors",
            ],
        );
        // the 300 MB checkpoint has served its purpose
        let _ = std::fs::remove_file(dir.join("codeps_checkpoint.pth"));
        Fixture {
            dir,
            all,
            untrusted,
            bad,
            bad_only,
        }
    })
}

fn read(path: &Path) -> HashMap<String, Tensor> {
    pdcast::tensor_io::read(path)
        .unwrap_or_else(|e| panic!("{e:#}"))
        .tensors
}

fn io() -> HashMap<String, Tensor> {
    read(&fixture().dir.join("codeps_io.safetensors"))
}

fn task(yaml: &str) -> ForecastTask {
    let cfg = Config::from_yaml(yaml, &[]).unwrap_or_else(|e| panic!("{e:#}"));
    build_task(&cfg).unwrap_or_else(|e| panic!("{e:#}"))
}

fn init(file: &str, prefix: &str, allow: &[&str]) -> String {
    let f = fixture().dir.join(file);
    format!(
        "    - file: {}\n      prefix: \"{prefix}\"\n      allow_missing: [{}]\n",
        f.display(),
        allow.join(", ")
    )
}

/// max |a - b| / (1 + max |b|)
fn rel(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size());
    (a - b).abs().max().double_value(&[]) / (1.0 + b.abs().max().double_value(&[]))
}

#[test]
fn converter_reports_and_rejects_bad_input() {
    let f = fixture();
    let report = ok(&f.all);
    assert!(
        report.contains("renamed 748:") && report.contains("wrote 748 tensors"),
        "{report}"
    );
    for line in [
        "backbone_po_depth.encoder.layer3.22.conv3.weight -> encoder.layer3.22.conv3.weight",
        "backbone_pose_sflow.encoder.conv1.weight -> pose.encoder.conv1.weight",
        "pose_head.net.3.bias -> pose.decoder.net.3.bias",
        "instance_head.decoder.net.fuse_0.4.running_var -> instance_head.decoder.net.fuse_0.4.running_var",
        "backbone_po_depth.encoder.fc.weight (classifier",
        "depth_head.upconvs_0.4.0.weight -> depth_head.upconvs_0.4.0.weight",
        "instance_head.decoder.net.project_0.1.num_batches_tracked (BatchNorm counter",
        "instance_head.thing_mask_head.0.net.conv.weight (thing-mask head",
        "module 'flow_head' is None",
        "ignored 5 non-module entries of state_dict",
        "forecast.*: CoDEPS(+)'s forecasting block",
        "kept as metadata `codeps_config`",
    ] {
        assert!(report.contains(line), "report lacks `{line}`:\n{report}");
    }
    // the CoDEPS config (`ckpt["config"]`, YAML) travels with the weights as metadata
    let meta = pdcast::tensor_io::read_metadata(&f.dir.join("all.safetensors")).unwrap();
    assert!(
        meta["codeps_config"].contains("make_depth: true"),
        "{meta:?}"
    );
    assert_eq!(meta["pdcast_converter"], "codeps");
    // every CoDEPS module key is either renamed or dropped: 626 + 122 + 28 + 8 + 22 + 97 tensors
    let n = |what: &str| {
        report.lines().find_map(|l| {
            l.trim()
                .strip_prefix(what)?
                .trim_end_matches(':')
                .parse::<usize>()
                .ok()
        })
    };
    assert_eq!(
        n("renamed ").unwrap() + n("dropped ").unwrap(),
        626 + 122 + 28 + 8 + 22 + 97
    );

    for (out, needles) in [
        (&f.untrusted, &["--trust-pickle"][..]),
        (&f.bad, &["depth_head.upconvs_0.4.0.weight: shape (256, 1024, 3, 3), expected (256, 2048, 3, 3)", "depth_head.dispconvs.2.1.bias: missing", "module semantic_head"][..]),
        (&f.bad_only, &["--only: unknown part 'depth'"][..]),
    ] {
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.starts_with("error: "), "{err}");
        for n in needles {
            assert!(err.contains(n), "stderr lacks `{n}`: {err}");
        }
    }
    assert!(
        !f.dir.join("bad.safetensors").exists() && !f.dir.join("untrusted.safetensors").exists()
    );
}

/// The converted file fills CoDEPS(+) strictly (only the new forecasting block is missing), and
/// at Δ = 0 CoDEPS(+) equals the fabricated CoDEPS network on the current frame.
#[test]
fn codeps_plus_loads_strictly_and_is_codeps_at_delta_0() {
    let yaml = format!(
        "device: cpu\nmodel:\n  name: codeps_plus\n  init:\n{}data:\n  past_frames: 2\n  horizons: [0, 1]\n",
        init("all.safetensors", "", &["forecast."])
    );
    let t = task(&yaml);
    let file = read(&fixture().dir.join("all.safetensors"));
    let vars = t.vs.variables();
    let mut expect: Vec<&String> = vars
        .keys()
        .filter(|k| !k.starts_with("forecast."))
        .collect();
    let mut got: Vec<&String> = file.keys().collect();
    expect.sort();
    got.sort();
    assert_eq!(
        expect, got,
        "converted names = CoDEPS(+) variables outside `forecast.`"
    );
    for (k, v) in &file {
        assert!(vars[k].equal(v), "{k} not loaded");
    }
    let io = io();
    let out = tch::no_grad(|| t.model.forward_t(&io["frames"], &[0, 1], false));
    let o = &out[&0];
    let pairs = [
        ("net_disp0", &o.disp[0]),
        ("net_disp3", &o.disp[3]),
        ("net_semantic", &o.semantic),
        ("net_center", &o.center),
        ("net_offset", &o.offset),
    ];
    for (name, got) in pairs {
        check(name, got, &io);
    }
    // an untrained (zero-initialised) forecasting block forecasts the present
    assert!(rel(&out[&1].semantic, &o.semantic) < 1e-6);
}

/// PDCast's decoders initialised from CoDEPS through `model.init` compute what the PyTorch
/// CoDEPS heads with the same weights compute.
#[test]
fn pdcast_decoders_from_codeps_through_model_init() {
    let allow = ["encoder.", "temporal.", "forecast.", "adapter.", "pose."];
    let yaml = format!(
        "device: cpu\nmodel:\n  name: pdcast\n  encoder:\n    embed_dim: 24\n    num_heads: [1, 2, 4, 8]\n  forecast:\n    embed_dim: 24\n    num_heads: [1, 2, 4, 8]\n  init:\n{}",
        init("decoders.safetensors", "", &allow)
    );
    let t = task(&yaml);
    let file = read(&fixture().dir.join("decoders.safetensors"));
    let vars = t.vs.variables();
    let decoder_vars = vars
        .keys()
        .filter(|k| !allow.iter().any(|a| k.starts_with(a)))
        .count();
    assert_eq!(decoder_vars, file.len());
    for (k, v) in &file {
        assert!(vars[k].equal(v), "{k} not loaded");
    }
    // the decoders PDCast composes, with PDCast's loaded variables
    let mut vs = nn::VarStore::new(Device::Cpu);
    let depth = DepthDecoder::new(
        vs.root() / "depth_head",
        &R101,
        &DepthDecoderConfig::default(),
    );
    let pan = PanopticDecoder::new(vs.root(), &R101, &PanopticDecoderConfig::default());
    tch::no_grad(|| {
        for (k, mut v) in vs.variables() {
            v.copy_(&vars[&k]);
        }
    });
    vs.freeze();
    let io = io();
    let f: Vec<Tensor> = (0..5)
        .map(|i| io[&format!("f{i}")].shallow_clone())
        .collect();
    let (d, p) = tch::no_grad(|| (depth.forward_t(&f, false), pan.forward_t(&f, false)));
    for (name, got) in [
        ("dec_disp0", &d.disp[0]),
        ("dec_disp2", &d.disp[2]),
        ("dec_semantic", &p.semantic),
        ("dec_center", &p.center),
        ("dec_offset", &p.offset),
    ] {
        check(name, got, &io);
    }
}

/// [Depth + PS](+): the depth head file at prefix `depth.`, the panoptic heads at `panoptic.`.
#[test]
fn depth_ps_plus_decoders_from_codeps_parts() {
    let allow = ["encoder.", "temporal.", "forecast.", "adapter."];
    let yaml = format!(
        "device: cpu\nmodel:\n  name: depth_ps_plus\n  encoder:\n    embed_dim: 24\n    num_heads: [1, 2, 4, 8]\n  forecast:\n    embed_dim: 24\n    num_heads: [1, 2, 4, 8]\n  init:\n{}{}",
        init("depth_head.safetensors", "depth.", &allow),
        init("panoptic.safetensors", "panoptic.", &allow)
    );
    let t = task(&yaml);
    let vars = t.vs.variables();
    for (file, prefix) in [
        ("depth_head.safetensors", "depth."),
        ("panoptic.safetensors", "panoptic."),
    ] {
        let tensors = read(&fixture().dir.join(file));
        assert!(!tensors.is_empty());
        for (k, v) in &tensors {
            assert!(
                vars[&format!("{prefix}{k}")].equal(v),
                "{prefix}{k} not loaded"
            );
        }
    }
}
