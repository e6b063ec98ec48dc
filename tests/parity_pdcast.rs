//! The whole PDCast task against an independent eager PyTorch peer (tools/reference/pdcast.py) at
//! the smoke config (64x192, batch 2, horizons [0, 1, 3, 5], drop-path off): eval-mode outputs of
//! every horizon, the train-mode loss terms, every gradient, the BatchNorm running statistics
//! after the train-mode forward and the weights after one optimiser step.
//!
//! The Rust side writes a pdcast checkpoint of the freshly built model (BatchNorm statistics and
//! the constant-initialised biases / norm weights randomised, so that eval-mode BN and every bias
//! path are exercised), one collated training batch and its own results to a temporary folder;
//! pdcast.py rebuilds the network from the checkpoint's config and weights, recomputes everything
//! and reports the differences as JSON, which are judged here and printed (docs/benchmarks.md).
mod common;
use pdcast::config::Config;
use pdcast::data::batch::collate;
use pdcast::data::loader::{Loader, LoaderState};
use pdcast::data::pipeline::{build_shared, loader_options, Role};
use pdcast::model::registry::build_task;
use pdcast::train::checkpoint::{self, TrainState};
use pdcast::train::optim::Optimizer;
use serde_json::Value;
use std::collections::HashMap;
use tch::{Device, Kind, Tensor};

/// Seed of torch's generator right before the train-mode loss: the auto-masking tie-break noise
/// (randn·1e-5) is its only random draw, which pdcast.py replays in the same layout (`--noise
/// grouped`). Zero noise instead moves the gradients by ~1e-4 on the smoke data and by up to
/// 6e-3 on random frames, where identity and reprojection losses tie often.
const NOISE_SEED: i64 = 1234;

/// Running statistics and the constant-initialised affine parameters (BN/LN weight 1, biases 0)
/// perturbed, so that a swapped weight/bias, a missing bias or train/eval statistics show; and
/// mostly-zero weights (an identity-like init) too, so that no part is switched off.
fn randomise(vs: &tch::nn::VarStore) {
    tch::manual_seed(77);
    let _g = tch::no_grad_guard();
    // sorted: `variables()` is a HashMap, whose order (and so each tensor's draw) varies per run
    let vars: std::collections::BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
    for (name, mut t) in vars {
        let opts = (Kind::Float, Device::Cpu);
        let shape = t.size();
        if name.ends_with("running_mean") {
            t.copy_(&(Tensor::randn(shape.as_slice(), opts) * 0.1));
        } else if name.ends_with("running_var") {
            t.copy_(&(Tensor::rand(shape.as_slice(), opts) + 0.5));
        } else if t.requires_grad() && t.numel() > 0 {
            let (lo, hi) = (t.min().double_value(&[]), t.max().double_value(&[]));
            let zeros = t.eq(0.0).sum(Kind::Int64).int64_value(&[]) as f64 / t.numel() as f64;
            if lo == hi && (lo == 0.0 || lo == 1.0) {
                let noise = Tensor::randn(shape.as_slice(), opts) * 0.05;
                t.copy_(&(noise + lo));
            } else if zeros > 0.5 {
                // mostly-zero initialisations (the forecast `proj_out` "copy" init: Swin half
                // zero, skip half the identity) would hide the parts they switch off
                let noise = Tensor::randn(shape.as_slice(), opts) * 0.02;
                let w = t.copy();
                t.copy_(&(noise + w));
            }
        }
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn pdcast_matches_the_pytorch_peer() {
    let t0 = std::time::Instant::now();
    let data = common::smoke_data();
    let dir = common::tmpdir("parity-pdcast");
    let sets = [
        format!("data.root={}", data.display()),
        "model.encoder.drop_path_rate=0".to_string(),
    ];
    let cfg = Config::load(&common::repo("configs/smoke.yaml"), &sets).unwrap();
    let task = build_task(&cfg).unwrap();
    randomise(&task.vs);
    checkpoint::save(
        &dir.join("checkpoint.safetensors"),
        &task.vs,
        vec![],
        &TrainState::default(),
        &cfg.to_yaml(),
    )
    .unwrap();

    // one training batch (colour jitter on: the photometric loss reads the clean frames)
    let ds = build_shared(&cfg.data, Role::Train).unwrap();
    let loader = Loader::new(ds, loader_options(&cfg.data, Role::Train, cfg.seed));
    let samples = loader
        .epoch(LoaderState::default())
        .next()
        .expect("a batch")
        .unwrap();
    let batch = collate(&samples, Device::Cpu).unwrap();
    batch.save(&dir.join("batch.safetensors")).unwrap();

    let mut res: Vec<(String, Tensor)> = vec![];
    // eval-mode outputs of every horizon
    let out = tch::no_grad(|| task.forward(&batch, false)).unwrap();
    assert_eq!(out.keys().copied().collect::<Vec<_>>(), cfg.data.horizons);
    for (h, o) in &out {
        for (s, d) in o.disp.iter().enumerate() {
            res.push((format!("eval.{h}.disp{s}"), d.shallow_clone()));
        }
        res.push((format!("eval.{h}.semantic"), o.semantic.shallow_clone()));
        res.push((format!("eval.{h}.center"), o.center.shallow_clone()));
        res.push((format!("eval.{h}.offset"), o.offset.shallow_clone()));
    }
    drop(out);

    // train mode: losses, gradients, one optimiser step (as the trainer does it)
    let mut opt = Optimizer::new(&task.vs, &cfg.optim).unwrap();
    opt.zero_grad().unwrap();
    tch::manual_seed(NOISE_SEED);
    let (losses, _) = task.losses(&batch, true).unwrap();
    losses.total.backward();
    res.push(("loss.total".into(), losses.total.detach()));
    for (n, v) in &losses.terms {
        res.push((format!("loss.{n}"), v.detach()));
    }
    let vars = task.vs.variables();
    for (n, v) in &vars {
        if v.requires_grad() {
            let g = v.grad();
            if g.defined() {
                res.push((format!("grad.{n}"), g.copy()));
            }
        }
    }
    if cfg.train.clip_grad_norm > 0.0 {
        opt.clip_grad_norm(cfg.train.clip_grad_norm);
    }
    opt.step(cfg.schedule.lr_at(cfg.optim.lr, 0, cfg.train.steps));
    for (n, v) in &vars {
        res.push((format!("after.{n}"), v.detach().copy()));
    }
    pdcast::tensor_io::write(&dir.join("rust.safetensors"), &res, HashMap::new()).unwrap();
    drop(res);
    let t_rust = t0.elapsed().as_secs_f64();

    let json_path = dir.join("python.json");
    common::run_py(
        "tools/reference/pdcast.py",
        &[
            "parity",
            "--dir",
            dir.to_str().unwrap(),
            "--out",
            json_path.to_str().unwrap(),
            "--noise",
            "grouped",
            "--seed",
            &NOISE_SEED.to_string(),
            // the same thread count: the same reduction partitioning in the shared kernels
            "--threads",
            &tch::get_num_threads().to_string(),
        ],
    );
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    eprintln!(
        "parity_pdcast: rust {t_rust:.1}s, total {:.1}s; report {}",
        t0.elapsed().as_secs_f64(),
        json_path.display()
    );

    // 1. eval-mode outputs: fp32, same kernels underneath; 1e-4 absolute on every output
    let mut fails = vec![];
    for (h, row) in r["eval"].as_object().unwrap() {
        let mut line = format!("  eval {h:>4}:");
        for (name, v) in row.as_object().unwrap() {
            let d = f(&v["max_abs_diff"]);
            line += &format!(" {name} {d:.1e} (|x|≤{:.2})", f(&v["max_abs"]));
            if d > 1e-4 {
                fails.push(format!("eval {h} {name}: max |Δ| {d:.3e}"));
            }
        }
        eprintln!("{line}");
    }
    assert_eq!(
        r["eval"].as_object().unwrap().len(),
        cfg.data.horizons.len()
    );

    // 2. loss terms: relative 1e-4 (absolute 1e-6 for a term near 0)
    for (name, v) in r["loss"].as_object().unwrap() {
        let (a, rel) = (f(&v["abs"]), f(&v["rel"]));
        eprintln!(
            "  {name:<12} rust {:.7} python {:.7} |Δ| {a:.2e} rel {rel:.2e}",
            f(&v["rust"]),
            f(&v["python"])
        );
        if rel > 1e-4 && a > 1e-6 {
            fails.push(format!("{name}: |Δ| {a:.3e} rel {rel:.3e}"));
        }
    }
    assert_eq!(r["loss"].as_object().unwrap().len(), 6, "{}", r["loss"]);

    // 3. gradients: every trainable variable on both sides. The kernels are the same, but pdcast
    // runs the instance head channels-last (the peer does not) and a gradient that is a
    // near-cancelling sum (BN parameters feeding another BN, the DPC units) amplifies any change
    // of reduction order: against a float64 evaluation of the peer, both fp32 sides are up to
    // 3e-2 off on such tensors (1e-3 pdcast / 1e-4 peer over all gradients), and the peer at 1
    // instead of 2 threads moves them by 1.2e-3. Measured pdcast vs peer: 3.4e-3 per tensor at
    // most, 9.3e-4 over all. Hence ‖Δg‖/‖g‖ ≤ 1e-2 per tensor and ≤ 3e-3 over all gradients
    // together; a wrong skip, shift, dilation, frame pair, pose inversion, align-corners or BN
    // batch moves the affected tensors by ≥ 5e-2 (checked by mutating the peer).
    let g = &r["grad"];
    eprintln!(
        "  gradients: {} tensors, all together ‖Δg‖/‖g‖ {:.2e}, max per tensor {:.2e} ({}), {} above 1e-4; top {}",
        g["tensors"],
        f(&g["global_rel_l2"]),
        f(&g["max_rel_l2"]),
        g["worst"],
        g["over_1e-4"],
        g["top"]
    );
    let missing = (
        g["missing_in_python"].as_array().unwrap().len(),
        g["missing_in_rust"].as_array().unwrap().len(),
    );
    if missing != (0, 0) {
        fails.push(format!(
            "gradient names differ: missing in python {}, in rust {}",
            g["missing_in_python"], g["missing_in_rust"]
        ));
    }
    let n_train = vars.values().filter(|v| v.requires_grad()).count() as u64;
    assert_eq!(
        g["tensors"].as_u64(),
        Some(n_train),
        "every trainable variable has a gradient on both sides"
    );
    if f(&g["max_rel_l2"]) > 1e-2 {
        fails.push(format!(
            "gradient {}: ‖Δg‖/‖g‖ {:.3e}",
            g["worst"],
            f(&g["max_rel_l2"])
        ));
    }
    if f(&g["global_rel_l2"]) > 3e-3 {
        fails.push(format!(
            "gradients: ‖Δg‖/‖g‖ {:.3e} over all",
            f(&g["global_rel_l2"])
        ));
    }

    // 4. the optimiser step, two ways.
    // (a) End to end, each side with its own gradient. Adam's first update is -lr·g/(|g|+eps)
    // ≈ -lr·sign(g): blind to |g|, so an element whose |g| sits at the gradient's rounding noise
    // may legitimately flip (a 2·lr difference), and for |g| ~ eps the update is linear in g.
    // The update is therefore compared where |g| ≥ 1e-3 of its tensor's max |g| and ≥ 1e3·eps
    // (there a gradient error δ moves it by ≤ 1e-3·δ·lr; measured up to 1.8e-3·lr), less the
    // rounding of w + update: it must agree to 1e-2·lr (a wrong lr, bias correction, beta, group
    // or sign is ≥ 0.1·lr);
    // those elements must be at least half the model; and at most 1e-3 of all elements may
    // differ by more than lr/2 (measured: 2e-6..7e-5, more with other thread counts).
    // (b) torch.optim on the Rust gradients must reproduce the Rust weights to rounding on every
    // element (no flips possible: same g).
    let a = &r["adam"];
    eprintln!(
        "  adam (lr {}): checked {:.1}% of {} elements, max |Δupdate|/lr {:.2e}, {} flipped ({:.1e}); \
         on the Rust gradients max excess/lr {:.2e}",
        a["lr"],
        100.0 * f(&a["checked_fraction"]),
        a["elements"],
        f(&a["masked_max_update_diff_over_lr"]),
        a["flipped_elements"],
        f(&a["flipped_fraction"]),
        f(&a["same_grad_max_excess_over_lr"])
    );
    if f(&a["masked_max_update_diff_over_lr"]) > 1e-2 {
        fails.push(format!(
            "adam update: {:.3e}·lr",
            f(&a["masked_max_update_diff_over_lr"])
        ));
    }
    if f(&a["checked_fraction"]) < 0.5 {
        fails.push(format!(
            "adam: only {:.3} of the elements checked",
            f(&a["checked_fraction"])
        ));
    }
    if f(&a["flipped_fraction"]) > 1e-3 {
        fails.push(format!(
            "adam: {} elements differ by > lr/2",
            a["flipped_elements"]
        ));
    }
    if f(&a["same_grad_max_excess_over_lr"]) > 1e-3 {
        fails.push(format!(
            "adam on the same gradients: {:.3e}·lr beyond rounding",
            f(&a["same_grad_max_excess_over_lr"])
        ));
    }
    if !a["missing_in_rust"].as_array().unwrap().is_empty() {
        fails.push(format!(
            "variables missing in rust: {}",
            a["missing_in_rust"]
        ));
    }

    // 5. BatchNorm running statistics after the train-mode forward (which batch each BN saw:
    // all horizons at once in the decoders, all frame pairs at once in PoseNet)
    let b = &r["buffers"];
    eprintln!(
        "  BN running stats: max |Δ|/max|x| {:.2e} ({})",
        f(&b["max_rel_diff"]),
        b["worst"]
    );
    if f(&b["max_rel_diff"]) > 1e-4 {
        fails.push(format!(
            "BN statistics {}: {:.3e}",
            b["worst"],
            f(&b["max_rel_diff"])
        ));
    }
    assert!(
        fails.is_empty(),
        "PDCast differs from the PyTorch peer:\n{}",
        fails.join("\n")
    );
    // the ~0.5 GB of tensors go on success (unless PDCAST_KEEP_PARITY=1, e.g. to rerun
    // `pdcast.py parity` or `bench` on them); the report (and everything on failure) stays
    if std::env::var_os("PDCAST_KEEP_PARITY").is_none() {
        for name in ["checkpoint", "batch", "rust"] {
            let _ = std::fs::remove_file(dir.join(format!("{name}.safetensors")));
        }
    }
}
