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
use pdcast::run::build_task;
use pdcast::train::checkpoint::{self, TrainState};
use pdcast::train::optim::Optimizer;
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// Seed of torch's generator right before the train-mode loss: the auto-masking tie-break noise
/// (randn·1e-5) is its only random draw, which pdcast.py replays in the same layout (`--noise
/// grouped`). Zero noise instead moves the gradients by ~1e-4 on the smoke data and by up to
/// 6e-3 on random frames, where identity and reprojection losses tie often.
const NOISE_SEED: i64 = 1234;

/// Every tolerance below is FLOOR_K times the difference between the peer and the peer run
/// again with another thread count and instruction set (its floor, measured in this run).
/// pdcast vs peer reorders the same fp32 sums as the floor run does (different kernels and
/// layouts); measured ratios pdcast/floor are in docs/benchmarks.md ("Tolerances from measured
/// floors"); FLOOR_K leaves room for a machine that reorders more than the floor run.
const FLOOR_K: f64 = 4.0;
/// Where the floor run happens to reorder nothing (the same kernel at 1 and 2 threads), the
/// floor is taken as the rounding of the compared value: this many ulp of its magnitude.
const ROUND_ULPS: f64 = 64.0;
/// The Adam update where |g| is above its floor, in units of lr (see 4. below).
const ADAM_TOL: f64 = 1e-2;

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

/// Record one comparison (common::measured) and keep it as a failure when above `tol`.
fn judge(fails: &mut Vec<String>, name: String, diff: f64, floor: f64, tol: f64) {
    common::measured(&format!("parity_pdcast/{name}"), diff, floor, tol);
    // a NaN difference fails too
    if diff.is_nan() || diff > tol {
        fails.push(format!(
            "{name}: {diff:.3e} > tol {tol:.3e} (floor {floor:.3e})"
        ));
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
    let batch = common::first_train_batch(&cfg, Device::Cpu);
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

    // The floor of every comparison below: the peer run once more with 1 thread and on another
    // instruction set (common::floor_env), dumping its own results. peer vs that run differs only
    // in what differs across machines, so each tolerance is a multiple of that difference.
    let floor_path = dir.join("floor.safetensors");
    let peer = |out: &Path, extra: &[&str], threads: i32, env: &[(&str, Option<String>)]| {
        let mut args = vec![
            "parity".to_string(),
            "--dir".into(),
            dir.display().to_string(),
            "--out".into(),
            out.display().to_string(),
            "--noise".into(),
            "grouped".into(),
            "--seed".into(),
            NOISE_SEED.to_string(),
            "--threads".into(),
            threads.to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        common::run_py_env("tools/reference/pdcast.py", &args, env);
    };
    let other_threads = if tch::get_num_threads() == 1 { 2 } else { 1 };
    peer(
        &dir.join("floor.json"),
        &["--dump", floor_path.to_str().unwrap()],
        other_threads,
        &common::floor_env(),
    );
    let json_path = dir.join("python.json");
    // the same thread count: the same reduction partitioning in the shared kernels
    peer(
        &json_path,
        &["--floor", floor_path.to_str().unwrap()],
        tch::get_num_threads(),
        &[],
    );
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    eprintln!(
        "parity_pdcast: rust {t_rust:.1}s, total {:.1}s; report {}; peer on {} (floor run: {})",
        t0.elapsed().as_secs_f64(),
        json_path.display(),
        r["cpu_capability"],
        common::floor_env()
            .iter()
            .map(|(k, v)| format!("{k}={}", v.as_deref().unwrap_or("unset")))
            .collect::<Vec<_>>()
            .join(" ")
    );
    let mut fails: Vec<String> = vec![];

    // 1. eval-mode outputs, max |Δ| per output. Both sides run the same fp32 kernels, in a
    // different order (pdcast runs the instance head channels-last), so pdcast vs peer is a
    // reordering like the floor run's: tol = FLOOR_K·floor, and never below the rounding of the
    // output itself (ROUND_ULPS ulp of max |x|) where the floor run happens to reorder nothing.
    for (h, row) in r["eval"].as_object().unwrap() {
        for (name, v) in row.as_object().unwrap() {
            let (d, fl, mx) = (f(&v["max_abs_diff"]), f(&v["floor"]), f(&v["max_abs"]));
            let tol = FLOOR_K * fl.max(ROUND_ULPS * f32::EPSILON as f64 * mx);
            judge(&mut fails, format!("eval {h} {name}"), d, fl, tol);
        }
    }
    assert_eq!(
        r["eval"].as_object().unwrap().len(),
        cfg.data.horizons.len()
    );

    // 2. loss terms, relative: the same rule on the scalar.
    for (name, v) in r["loss"].as_object().unwrap() {
        let (rel, fl) = (f(&v["rel"]), f(&v["floor_rel"]));
        eprintln!(
            "  {name:<12} rust {:.7} python {:.7} rel {rel:.2e} floor {fl:.2e}",
            f(&v["rust"]),
            f(&v["python"])
        );
        let tol = FLOOR_K * fl.max(ROUND_ULPS * f32::EPSILON as f64);
        judge(&mut fails, format!("loss {name}"), rel, fl, tol);
    }
    assert_eq!(r["loss"].as_object().unwrap().len(), 6, "{}", r["loss"]);

    // 3. gradients: a gradient that is a near-cancelling sum (BN parameters feeding another
    // BN, the DPC units, biases before a BatchNorm whose true gradient is 0) amplifies any
    // change of reduction order, so its floor is large; all gradients together have a small
    // one. ‖Δg‖/‖g‖ over all gradients ≤ FLOOR_K·(the floor run's over all), and per tensor ≤
    // FLOOR_K·(the largest per-tensor floor). A wrong skip, shift, dilation, frame pair, pose
    // inversion, align-corners or BN batch moves the affected tensors by ≥ 5e-2 (checked by
    // mutating the peer), far above either.
    let g = &r["grad"];
    eprintln!(
        "  gradients: {} tensors, all together ‖Δg‖/‖g‖ {:.2e} (floor {:.2e}), max per tensor {:.2e} ({}); top {}; top floors {}",
        g["tensors"],
        f(&g["global_rel_l2"]),
        f(&g["global_floor"]),
        f(&g["max_rel_l2"]),
        g["worst"],
        g["top"],
        g["top_floor"]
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
    // Per tensor: how far a reordering moves a gradient depends on where the tensor sits, and
    // pdcast reorders in places the floor run does not (the channels-last instance head: its
    // BN-fed tensors move 2e-3 against a floor of 3e-4 there). So each tensor is held to
    // FLOOR_K × the floor of the most sensitive tensor of the floor run (1.0e-3 measured: 4.1e-3),
    // and the worst ratio to its own floor is printed.
    let max_floor = g["top_floor"][0][1].as_f64().unwrap_or(f64::NAN);
    judge(
        &mut fails,
        format!("gradient max per tensor ({})", g["worst"]),
        f(&g["max_rel_l2"]),
        max_floor,
        FLOOR_K * max_floor,
    );
    let mut worst: (String, f64, f64) = (String::new(), 0.0, 0.0);
    for (n, v) in g["per_tensor"].as_object().unwrap() {
        let (rel, fl) = (f(&v[0]), f(&v[1]).max(ROUND_ULPS * f32::EPSILON as f64));
        if worst.0.is_empty() || rel / fl > worst.1 / worst.2 {
            worst = (n.clone(), rel, fl);
        }
    }
    eprintln!(
        "  worst gradient against its own floor: {} {:.2e} (floor {:.2e}, ratio {:.1})",
        worst.0,
        worst.1,
        worst.2,
        worst.1 / worst.2
    );
    let gf = f(&g["global_floor"]);
    judge(
        &mut fails,
        "gradients over all".into(),
        f(&g["global_rel_l2"]),
        gf,
        FLOOR_K * gf,
    );

    // 4. the optimiser step, two ways.
    // (a) End to end, each side with its own gradient. Adam's first update is -lr·g/(|g|+eps)
    // ≈ -lr·sign(g): blind to |g|, so an element whose true gradient is within rounding of 0
    // may legitimately flip (a 2·lr difference). The peer bounds that noise per tensor from its
    // floor run: b_T = FLOOR_K·max|g_peer − g_floor| over T (pdcast.py `--floor-factor`). A
    // flip where |g| < b_T on either side is allowed; a flip above it is an error — no rounding
    // flips a gradient larger than its tensor's noise. (On an AVX-512 Zen 5, 2424 elements
    // flipped, all in tensors whose whole gradient is rounding noise, e.g. biases feeding a
    // BatchNorm: the old bound, 1e-3 of the tensor's max |g|, was below their noise.) Where
    // |g| ≥ b_T and ≥ 1e3·eps the update must agree to ADAM_TOL·lr: a gradient error δ < |g|
    // moves it by ≤ eps·δ/|g|² ≤ 1e-3·lr, while a wrong lr, bias correction, beta, group or
    // sign is ≥ 0.1·lr; at least half the elements must be checked that way.
    // (b) torch.optim on the Rust gradients must reproduce the Rust weights to rounding on every
    // element (no flips possible: same g).
    let a = &r["adam"];
    eprintln!(
        "  adam (lr {}): checked {:.1}% of {} elements, max |Δupdate|/lr {:.2e}, {} flipped ({:.1e}), {} above the floor ({}); \
         on the Rust gradients max excess/lr {:.2e}",
        a["lr"],
        100.0 * f(&a["checked_fraction"]),
        a["elements"],
        f(&a["masked_max_update_diff_over_lr"]),
        a["flipped_elements"],
        f(&a["flipped_fraction"]),
        a["flipped_above_floor"],
        a["worst_flip_above_floor"],
        f(&a["same_grad_max_excess_over_lr"])
    );
    judge(
        &mut fails,
        "adam update where g is above its floor (/lr)".into(),
        f(&a["masked_max_update_diff_over_lr"]),
        f64::NAN,
        ADAM_TOL,
    );
    judge(
        &mut fails,
        "adam flips above the gradient floor".into(),
        f(&a["flipped_above_floor"]),
        f64::NAN,
        0.0,
    );
    if f(&a["checked_fraction"]) < 0.5 {
        fails.push(format!(
            "adam: only {:.3} of the elements checked",
            f(&a["checked_fraction"])
        ));
    }
    // same gradients, same kernels: only the rounding of w + update (2 ulp of w) may differ
    judge(
        &mut fails,
        "adam on the same gradients (excess/lr)".into(),
        f(&a["same_grad_max_excess_over_lr"]),
        f64::NAN,
        1e-3,
    );
    if !a["missing_in_rust"].as_array().unwrap().is_empty() {
        fails.push(format!(
            "variables missing in rust: {}",
            a["missing_in_rust"]
        ));
    }

    // 5. BatchNorm running statistics after the train-mode forward (which batch each BN saw:
    // all horizons at once in the decoders, all frame pairs at once in PoseNet): the worst
    // buffer against FLOOR_K times its floor, and never below its rounding.
    let b = &r["buffers"];
    let bf = f(&b["floor"]);
    judge(
        &mut fails,
        format!("BN running stats ({})", b["worst"]),
        f(&b["max_rel_diff"]),
        bf,
        FLOOR_K * bf.max(ROUND_ULPS * f32::EPSILON as f64),
    );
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
