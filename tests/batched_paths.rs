//! The batched step equals the per-horizon one: decoding all horizons in one call, PoseNet on the
//! distinct frame pairs in one call, and the photometric loss of all horizons and sources in one
//! call give the numbers of one call per horizon / pair (eval mode, fixed automask noise).
mod common;
use pdcast::config::Config;
use pdcast::data::batch::Batch;
use pdcast::model::task::ForecastTask;
use pdcast::run::build_task;
use tch::{Kind, Tensor};

fn setup(model: &str) -> (Config, ForecastTask, Batch) {
    let data = common::smoke_data();
    let config = common::repo(&format!("configs/{model}.yaml"));
    let sets = [
        format!("data.root={}", data.display()),
        "data.batch_size=2".to_string(),
    ];
    let cfg = Config::load(&config, &sets).unwrap();
    tch::manual_seed(3);
    let task = build_task(&cfg).unwrap();
    let batch = common::first_train_batch(&cfg, task.vs.device());
    (cfg, task, batch)
}

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size());
    (a - b).abs().max().double_value(&[])
}

fn worst_of(a: &[Tensor], b: &[Tensor]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| max_diff(x, y))
        .fold(0.0, f64::max)
}

/// `got` against `reference()` (the per-horizon / per-pair path), asserted within 4 × the
/// reference's thread-count floor and at least 4 × 64 ulp of `scale` (the largest reference
/// value, or `Some` fixed scale); the measured line is recorded as `name`.
fn assert_within_floor(
    name: &str,
    got: &[Tensor],
    reference: impl Fn() -> Vec<Tensor>,
    scale: Option<f64>,
) {
    let one = reference();
    let worst = worst_of(got, &one);
    let floor = common::thread_floor(&reference, |a, b| worst_of(a, b));
    let scale = scale.unwrap_or_else(|| {
        one.iter()
            .map(|t| t.abs().max().double_value(&[]))
            .fold(0.0, f64::max)
    });
    let tol = common::tol_from_floor(floor, 4.0, 64.0, scale);
    common::measured(&format!("batched_paths/{name}"), worst, floor, tol);
    println!("{name}: max |Δ| = {worst:.3e} (floor {floor:.3e}, tol {tol:.3e})");
    assert!(worst <= tol, "{name}: {worst} > {tol} (floor {floor})");
}

#[test]
fn stacked_decoding_equals_one_horizon_at_a_time() {
    for model in [
        "smoke",
        "codeps_plus_smoke",
        "depth_ps_plus_smoke",
        "oracle_smoke",
    ] {
        let (_, task, batch) = setup(model);
        let horizons = batch.horizons();
        let flat = |o: &pdcast::model::task::HorizonOutputs| {
            let mut v: Vec<Tensor> = o.disp.iter().map(Tensor::shallow_clone).collect();
            v.extend([o.semantic.shallow_clone(), o.center.shallow_clone()]);
            v.push(o.offset.shallow_clone());
            v
        };
        let all = tch::no_grad(|| task.forward(&batch, false)).unwrap();
        let all: Vec<Tensor> = horizons.iter().flat_map(|h| flat(&all[h])).collect();
        // the reference: one horizon at a time
        let per_horizon = || -> Vec<Tensor> {
            let mut v = vec![];
            for &h in &horizons {
                let frames =
                    pdcast::model::task::model_frames(task.model.as_ref(), &batch, &[h]).unwrap();
                let one = tch::no_grad(|| task.model.forward_t(&frames, &[h], false));
                v.extend(flat(&one[&h]));
            }
            v
        };
        // Floor: the reference at another thread count. Stacking horizons changes the batch of
        // every decoder convolution (other kernels, other blocking), a reordering like the one
        // threads cause.
        assert_within_floor(
            &format!("stacked decoding {model}"),
            &all,
            per_horizon,
            None,
        );
    }
}

#[test]
fn batched_poses_and_photometric_loss_equal_per_horizon_calls() {
    let (_, task, batch) = setup("smoke");
    // poses: one call on the distinct pairs vs Monodepth2's predict_pose per (target, source)
    let poses = tch::no_grad(|| task.poses(&batch, false));
    let norm = |x: &Tensor| (x - 0.45) / 0.225;
    let per_pair = || -> Vec<Tensor> {
        let mut v = vec![];
        for t in &batch.targets {
            for &s in &t.sources {
                let past = batch.frame_offsets[s as usize] < batch.frame_offsets[t.frame as usize];
                v.push(tch::no_grad(|| {
                    task.pose.predict_pose(
                        &norm(&batch.frames.select(1, t.frame)),
                        &norm(&batch.frames.select(1, s)),
                        past,
                        false,
                    )
                }));
            }
        }
        v
    };
    let batched: Vec<Tensor> = poses.iter().flatten().map(Tensor::shallow_clone).collect();
    // floor: the per-pair reference at another thread count; poses are 4×4 transforms with
    // entries ≤ ~1, rounding counted at scale 1
    assert_within_floor("poses", &batched, per_pair, Some(1.0));

    // photometric terms: all horizons in one grouped call vs one call per horizon
    let out = tch::no_grad(|| task.forward(&batch, false)).unwrap();
    let ks: Vec<usize> = (0..batch.targets.len()).collect();
    let disps: Vec<&[Tensor]> = batch
        .targets
        .iter()
        .map(|t| out[&t.horizon].disp.as_slice())
        .collect();
    let (b, _, _, h, w) = batch.frames.size5().unwrap();
    let s = batch.targets[0].sources.len() as i64;
    let zeros = |g: i64| -> Vec<Tensor> {
        (0..4)
            .map(|_| Tensor::zeros([g * b, s, h, w], (Kind::Float, batch.frames.device())))
            .collect()
    };
    let (photo, smooth) = tch::no_grad(|| {
        task.photometric_terms(&batch, &ks, &disps, &poses, Some(&zeros(ks.len() as i64)))
    })
    .unwrap();
    assert_eq!(photo.size(), [ks.len() as i64]);
    let per_horizon = || -> Vec<Tensor> {
        let mut v = vec![];
        for &k in &ks {
            let (p1, s1) = tch::no_grad(|| {
                task.photometric_terms(&batch, &[k], &disps[k..=k], &poses, Some(&zeros(1)))
            })
            .unwrap();
            assert!(p1.double_value(&[0]) > 0.0);
            v.extend([p1.get(0), s1.get(0)]);
        }
        v
    };
    let grouped: Vec<Tensor> = ks
        .iter()
        .flat_map(|&k| [photo.get(k as i64), smooth.get(k as i64)])
        .collect();
    // floor: the per-horizon reference at another thread count; the terms are means of
    // per-pixel errors of order 0.1, rounding counted at the largest term
    assert_within_floor("photometric terms", &grouped, per_horizon, None);
}
