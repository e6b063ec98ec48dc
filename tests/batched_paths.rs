//! The batched step equals the per-horizon one: decoding all horizons in one call, PoseNet on the
//! distinct frame pairs in one call, and the photometric loss of all horizons and sources in one
//! call give the numbers of one call per horizon / pair (eval mode, fixed automask noise).
mod common;
use pdcast::config::Config;
use pdcast::data::batch::{collate, Batch};
use pdcast::data::loader::{Loader, LoaderState};
use pdcast::data::pipeline::{build_shared, loader_options, Role};
use pdcast::model::registry::build_task;
use pdcast::model::task::ForecastTask;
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
    let ds = build_shared(&cfg.data, Role::Train).unwrap();
    let loader = Loader::new(ds, loader_options(&cfg.data, Role::Train, cfg.seed));
    let samples = loader
        .epoch(LoaderState::default())
        .next()
        .unwrap()
        .unwrap();
    let batch = collate(&samples, task.vs.device()).unwrap();
    (cfg, task, batch)
}

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.size(), b.size());
    (a - b).abs().max().double_value(&[])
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
        let all = tch::no_grad(|| task.forward(&batch, false)).unwrap();
        let mut worst: f64 = 0.0;
        for &h in &horizons {
            let frames =
                pdcast::model::task::model_frames(task.model.as_ref(), &batch, &[h]).unwrap();
            let one = tch::no_grad(|| task.model.forward_t(&frames, &[h], false));
            let (a, b) = (&all[&h], &one[&h]);
            for (x, y) in a.disp.iter().zip(&b.disp) {
                worst = worst.max(max_diff(x, y));
            }
            worst = worst
                .max(max_diff(&a.semantic, &b.semantic))
                .max(max_diff(&a.center, &b.center))
                .max(max_diff(&a.offset, &b.offset));
        }
        println!("{model}: stacked vs per-horizon decoding, max |Δ| = {worst:.3e}");
        assert!(worst <= 1e-4, "{model}: {worst}");
    }
}

#[test]
fn batched_poses_and_photometric_loss_equal_per_horizon_calls() {
    let (_, task, batch) = setup("smoke");
    // poses: one call on the distinct pairs vs Monodepth2's predict_pose per (target, source)
    let poses = tch::no_grad(|| task.poses(&batch, false));
    let norm = |x: &Tensor| (x - 0.45) / 0.225;
    let mut worst_pose: f64 = 0.0;
    for (k, t) in batch.targets.iter().enumerate() {
        for (j, &s) in t.sources.iter().enumerate() {
            let past = batch.frame_offsets[s as usize] < batch.frame_offsets[t.frame as usize];
            let one = tch::no_grad(|| {
                task.pose.predict_pose(
                    &norm(&batch.frames.select(1, t.frame)),
                    &norm(&batch.frames.select(1, s)),
                    past,
                    false,
                )
            });
            worst_pose = worst_pose.max(max_diff(&poses[k][j], &one));
        }
    }
    println!("poses: batched distinct pairs vs per pair, max |Δ| = {worst_pose:.3e}");
    assert!(worst_pose <= 1e-5, "{worst_pose}");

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
    let mut worst: f64 = 0.0;
    for &k in &ks {
        let (p1, s1) = tch::no_grad(|| {
            task.photometric_terms(&batch, &[k], &disps[k..=k], &poses, Some(&zeros(1)))
        })
        .unwrap();
        worst = worst
            .max(max_diff(&photo.get(k as i64), &p1.get(0)))
            .max(max_diff(&smooth.get(k as i64), &s1.get(0)));
        assert!(p1.double_value(&[0]) > 0.0);
    }
    println!("photometric: grouped vs per horizon, max |Δ| = {worst:.3e}");
    assert!(worst <= 1e-6, "{worst}");
}
