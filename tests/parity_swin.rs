//! Parity of the Swin-T encoder (`src/model/swin/`) with PyTorch, through the real conversion
//! path: `tools/reference/swin.py` (timm `swin_tiny_patch4_window7_224`, random weights, timm
//! pinned in the Makefile) writes the official-layout `.pth` ({"model": ...}, as
//! microsoft/Swin-Transformer @ f82860bf) and timm's own state dict, plus reference outputs;
//! `tools/convert_weights.py swin` converts both; `weights::load_strict` loads them.
//!
//! - official mode at 224×224 vs timm `forward_intermediates` (raw stage outputs)
//! - dense mode at 192×704 and 102×150 vs a pad-then-roll reference of
//!   Swin-Transformer-Semantic-Segmentation @ 87e6f905 (docs/swin.md)
//! - max |Δ| per stage ≤ 4 × the reference's own floor (the fixtures made again at 1 thread on
//!   the other instruction set, at least 64 ulp), for both key layouts
//! - bad weights through the CLI: `error:` naming file and keys, exit 2, no output written
//!
//! Python: `$PDCAST_PYTHON`, else `.venv/bin/python` in the checkout.
mod common;
use pdcast::model::swin::{SwinConfig, SwinMode, SwinTransformer};
use pdcast::tensor_io;
use pdcast::weights::{load_strict, variable_names};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use tch::{nn, Device, Kind, Tensor};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn python() -> PathBuf {
    std::env::var_os("PDCAST_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join(".venv/bin/python"))
}

fn show(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn run(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"))
}

fn convert(input: &Path, output: &Path) -> Output {
    run(Command::new(python())
        .arg(repo().join("tools/convert_weights.py"))
        .args(["swin", "--input"])
        .arg(input)
        .arg("--output")
        .arg(output))
}

struct Fixtures {
    dir: PathBuf,
    /// converted from the official-layout .pth
    official: PathBuf,
    /// converted from timm's state dict
    timm: PathBuf,
    /// stdout of the official-layout conversion
    official_report: String,
    /// the reference outputs' floor: max |Δ| per `file/tensor` against the same fixtures made
    /// again at 1 thread on the other instruction set (common::fixture_floor)
    floor: HashMap<String, f64>,
}

/// Removes fixture folders left by earlier test processes that are no longer running.
fn clean_stale(root: &Path) {
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let alive = Path::new("/proc").join(&name).exists();
        if name.parse::<u32>().is_ok() && !alive {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

fn fixtures() -> &'static Fixtures {
    static FX: OnceLock<Fixtures> = OnceLock::new();
    FX.get_or_init(|| {
        let root = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("parity_swin");
        clean_stale(&root);
        let dir = root.join(std::process::id().to_string());
        std::fs::create_dir_all(&dir).unwrap();
        let o = run(Command::new(python())
            .arg(repo().join("tools/reference/swin.py"))
            .args(["fixtures", "--out"])
            .arg(&dir));
        assert!(
            o.status.success(),
            "tools/reference/swin.py failed: {}",
            show(&o)
        );
        let floor = common::fixture_floor("tools/reference/swin.py", &["fixtures"], &dir);
        let official = dir.join("official.safetensors");
        let o = convert(&dir.join("swin_official.pth"), &official);
        assert!(o.status.success(), "convert official: {}", show(&o));
        let official_report = String::from_utf8_lossy(&o.stdout).into_owned();
        let timm = dir.join("timm.safetensors");
        let o = convert(&dir.join("swin_timm.pth"), &timm);
        assert!(o.status.success(), "convert timm: {}", show(&o));
        Fixtures {
            dir,
            official,
            timm,
            official_report,
            floor,
        }
    })
}

fn read(path: &Path) -> HashMap<String, Tensor> {
    tensor_io::read(path)
        .unwrap_or_else(|e| panic!("{e:#}"))
        .tensors
}

fn model(mode: SwinMode) -> (nn::VarStore, SwinTransformer) {
    let vs = nn::VarStore::new(Device::Cpu);
    let m = SwinTransformer::new(vs.root(), &SwinConfig::tiny().with_mode(mode));
    (vs, m)
}

/// Max |Δ| per stage between the outputs and stage `prefix + "stage{i}"` of the reference file
/// `file`. Tolerance per stage: 4 × the reference's own floor on that stage (timm at 1 thread
/// on the other instruction set), at least 4 × 64 ulp of the stage's magnitude — pdcast and timm
/// run the same fp32 ops in another order (dense-mode padding, fused attention), a reordering
/// like the floor run's. Measured in docs/benchmarks.md ("Tolerances from measured floors").
fn compare(outs: &[Tensor], file: &str, prefix: &str, what: &str) -> Vec<f64> {
    let fx = fixtures();
    let reference = read(&fx.dir.join(file));
    assert_eq!(outs.len(), 4);
    let mut diffs = vec![];
    for (i, o) in outs.iter().enumerate() {
        let key = format!("{prefix}stage{}", i + 1);
        let r = &reference[&key];
        assert_eq!(o.size(), r.size(), "{what}: {key} shape");
        assert_eq!(o.kind(), Kind::Float);
        let d = f64::try_from((o - r).abs().max()).unwrap();
        let floor = fx.floor[&format!("{file}/{key}")];
        let scale = f64::try_from(r.abs().max()).unwrap();
        let tol = common::tol_from_floor(floor, 4.0, 64.0, scale);
        common::measured(&format!("parity_swin/{what} {key}"), d, floor, tol);
        assert!(
            d <= tol,
            "{what}: {key} max |diff| {d:e} > {tol:e} (floor {floor:e})"
        );
        diffs.push(d);
    }
    let shown: Vec<String> = diffs.iter().map(|d| format!("{d:.3e}")).collect();
    println!("{what}: max |diff| per stage [{}]", shown.join(", "));
    diffs
}

fn forward(m: &SwinTransformer, input: &Path) -> Vec<Tensor> {
    let x = &read(input)["image"];
    tch::no_grad(|| m.forward_t(x, false))
}

fn official_224(weights: &Path, what: &str) {
    let fx = fixtures();
    let (mut vs, m) = model(SwinMode::Official);
    let r = load_strict(&mut vs, weights, &[]).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(r.loaded.len(), 169);
    assert!(r.missing_allowed.is_empty() && r.converted.is_empty());
    let outs = forward(&m, &fx.dir.join("input_224.safetensors"));
    compare(&outs, "ref_official_224.safetensors", "", what);
}

#[test]
fn official_layout_official_mode_matches_timm_224() {
    official_224(&fixtures().official, "official .pth, official mode 224x224");
}

#[test]
fn timm_layout_official_mode_matches_timm_224() {
    official_224(&fixtures().timm, "timm state dict, official mode 224x224");
}

#[test]
fn both_layouts_convert_to_the_same_file_with_the_models_names() {
    let fx = fixtures();
    let a = read(&fx.official);
    let b = read(&fx.timm);
    let (vs, _m) = model(SwinMode::Official);
    let names: Vec<String> = variable_names(&vs).into_iter().collect();
    let mut file_names: Vec<String> = a.keys().cloned().collect();
    file_names.sort();
    assert_eq!(file_names, names);
    assert_eq!(a.len(), b.len());
    for (k, t) in &a {
        assert!(t.equal(&b[k]), "{k} differs between the two conversions");
    }
    let rep = &fx.official_report;
    for needle in [
        "dropped 21",
        "layers.0.blocks.1.attn_mask (buffer",
        "head.weight (classifier head)",
        "missing in file 8",
        "norm3.bias: dense-mode stage norm, not written",
    ] {
        assert!(
            rep.contains(needle),
            "converter report lacks `{needle}`:\n{rep}"
        );
    }
}

fn dense(weights: &Path, size: &str, normed: bool, what: &str) {
    let fx = fixtures();
    let (mut vs, m) = model(SwinMode::Dense);
    let r = if normed {
        // converted weights + the reference's random norm0..3 in one file, loaded with no allowance
        let mut all: Vec<(String, Tensor)> = read(weights).into_iter().collect();
        all.extend(read(&fx.dir.join("stage_norms.safetensors")));
        let f = fx.dir.join("with_norms.safetensors");
        tensor_io::write(&f, &all, HashMap::new()).unwrap();
        load_strict(&mut vs, &f, &[]).unwrap_or_else(|e| panic!("{e:#}"))
    } else {
        let allow = m.pretrained_allow_missing();
        let r = load_strict(&mut vs, weights, &allow).unwrap_or_else(|e| panic!("{e:#}"));
        assert_eq!(r.missing_allowed.len(), 8);
        r
    };
    assert_eq!(r.loaded.len(), if normed { 177 } else { 169 });
    let outs = forward(&m, &fx.dir.join(format!("input_{size}.safetensors")));
    let file = format!("ref_dense_{size}.safetensors");
    compare(&outs, &file, if normed { "normed_" } else { "" }, what);
}

#[test]
fn official_layout_dense_mode_matches_pad_then_roll_192x704() {
    dense(
        &fixtures().official,
        "192x704",
        false,
        "official .pth, dense 192x704, norm0..3 at init",
    );
}

#[test]
fn timm_layout_dense_mode_matches_pad_then_roll_192x704() {
    dense(
        &fixtures().timm,
        "192x704",
        false,
        "timm state dict, dense 192x704, norm0..3 at init",
    );
}

#[test]
fn dense_mode_with_trained_stage_norms_matches_192x704() {
    dense(
        &fixtures().official,
        "192x704",
        true,
        "dense 192x704, random norm0..3",
    );
}

fn pdcast() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pdcast"))
}

fn inspect(weights: &Path, input: &Path, output: &Path, mode: &str) -> Output {
    run(pdcast()
        .args(["inspect", "swin", "--weights"])
        .arg(weights)
        .arg("--input")
        .arg(input)
        .arg("--output")
        .arg(output)
        .args(["--mode", mode]))
}

#[test]
fn cli_inspect_dense_odd_size_matches_reference() {
    // 102x150: image padded to 104x152, odd maps before merging, a 4x5 last stage (< window)
    let fx = fixtures();
    let out = fx.dir.join("inspect_102x150.safetensors");
    let o = inspect(
        &fx.timm,
        &fx.dir.join("input_102x150.safetensors"),
        &out,
        "dense",
    );
    assert!(o.status.success(), "{}", show(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("kept at their initial values"), "{stdout}");
    let got = read(&out);
    let outs: Vec<Tensor> = (1..=4)
        .map(|i| got[&format!("stage{i}")].shallow_clone())
        .collect();
    compare(
        &outs,
        "ref_dense_102x150.safetensors",
        "",
        "CLI dense 102x150",
    );
}

#[test]
fn cli_rejects_mismatched_weights_with_a_report_and_exit_2() {
    let fx = fixtures();
    let mut t = read(&fx.official);
    t.remove("layers.2.blocks.3.mlp.fc1.bias");
    let w = t.remove("layers.1.blocks.0.attn.qkv.weight").unwrap();
    t.insert(
        "layers.1.blocks.0.attn.qkv.weight".into(),
        w.narrow(0, 0, 100),
    );
    t.insert(
        "head.weight".into(),
        Tensor::zeros([10, 768], (Kind::Float, Device::Cpu)),
    );
    let bad = fx.dir.join("bad.safetensors");
    tensor_io::write(&bad, &t.into_iter().collect::<Vec<_>>(), HashMap::new()).unwrap();
    let out = fx.dir.join("should_not_exist.safetensors");
    let o = inspect(
        &bad,
        &fx.dir.join("input_224.safetensors"),
        &out,
        "official",
    );
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.starts_with("error: "), "{err}");
    for needle in [
        "bad.safetensors",
        "1 missing in file (layers.2.blocks.3.mlp.fc1.bias)",
        "1 unexpected in file (head.weight)",
        "layers.1.blocks.0.attn.qkv.weight: model [576, 192] Float, file [100, 192] Float",
    ] {
        assert!(err.contains(needle), "stderr lacks `{needle}`: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists());

    // official mode refuses sizes it cannot window without padding
    let o = inspect(
        &fx.official,
        &fx.dir.join("input_192x704.safetensors"),
        &out,
        "official",
    );
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("input_192x704.safetensors") && err.contains("--mode dense"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn converter_rejects_bad_checkpoints_with_exit_2() {
    let fx = fixtures();
    // a converted file lacking one tensor and with one wrong shape, fed back to the converter
    let mut t = read(&fx.timm);
    t.remove("layers.0.blocks.0.attn.proj.bias");
    t.insert(
        "layers.3.blocks.1.attn.relative_position_bias_table".into(),
        Tensor::zeros([143, 24], (Kind::Float, Device::Cpu)),
    );
    let bad = fx.dir.join("bad_input.safetensors");
    tensor_io::write(&bad, &t.into_iter().collect::<Vec<_>>(), HashMap::new()).unwrap();
    let out = fx.dir.join("bad_output.safetensors");
    let o = convert(&bad, &out);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error: ") && err.contains("bad_input.safetensors"),
        "{err}"
    );
    assert!(
        err.contains("layers.0.blocks.0.attn.proj.bias: missing"),
        "{err}"
    );
    assert!(
        err.contains("relative_position_bias_table: shape (143, 24), expected (169, 24)"),
        "{err}"
    );
    assert!(!out.exists());

    let o = convert(&fx.dir.join("nothing_here.pth"), &out);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing_here.pth: no such file"));
}
