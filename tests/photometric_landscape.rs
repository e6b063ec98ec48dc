//! The model-free check of the self-supervised depth signal: on a few frames of a synthetic
//! KITTI-360 tree (the benchmark's layout and scene statistics, 64×192), pdcast's own photometric
//! loss — `ForecastTask::photometric_terms` as training calls it: clean frames, sources t±1,
//! four scales upsampled to full resolution, per-pixel minimum, auto-masking, smoothness — fed
//! the tree's exact poses (`ForecastTask::exact_poses`) and a candidate depth map must rank the
//! generator's exact depth below every wrong alternative: a smoothed copy, twice and half the
//! depth, one constant (the median) and everything far away. If it did not, no network could
//! learn depth from this data through this loss, whatever its budget.
mod common;
mod photometric;
use pdcast::config::Config;
use pdcast::data::batch::{collate, Batch};
use pdcast::data::io::read_gray16;
use pdcast::data::loader::{Loader, LoaderState};
use pdcast::data::pipeline::{build_shared, loader_options, Role};
use pdcast::model::task::ForecastTask;
use pdcast::run::build_task;
use photometric::{four_scales, gen_tree};
use std::path::Path;
use tch::{Kind, Tensor};

/// The exact depth `[B, 1, H, W]` of each sample's target frame (metres; 0 = sky), from the
/// generator's sidecar (no crop, flip or resize: augmentation is off below).
fn exact_depth(root: &Path, batch: &Batch) -> Tensor {
    let (h, w) = (batch.frames.size()[3], batch.frames.size()[4]);
    let off = batch.frame_offsets[batch.targets[0].frame as usize];
    let maps: Vec<Tensor> = batch
        .names
        .iter()
        .map(|n| {
            let mut p = n.split('/').skip(1);
            let (seq, t): (&str, i64) = (p.next().unwrap(), p.next().unwrap().parse().unwrap());
            let f = root.join(format!(
                "synthetic_exact_depth/{seq}/image_00/{:010}.png",
                t + off
            ));
            let png = read_gray16(&f).unwrap();
            assert_eq!((png.height as i64, png.width as i64), (h, w));
            let v: Vec<f32> = png.data.iter().map(|&d| d as f32 / 256.0).collect();
            Tensor::from_slice(&v).view([1, 1, h, w])
        })
        .collect();
    Tensor::cat(&maps, 0)
}

/// The sigmoid disparity that `disp_to_depth(·, min, max)` maps to `depth` (0 = sky → max).
fn to_disp(depth: &Tensor, (min_d, max_d): (f64, f64)) -> Tensor {
    let far = depth.le(0.0);
    let d = depth
        .clamp(min_d, max_d)
        .where_self(&far.logical_not(), &Tensor::from(max_d));
    ((d.reciprocal() - 1.0 / max_d) / (1.0 / min_d - 1.0 / max_d)).clamp(0.0, 1.0)
}

/// pdcast's photometric + smoothness loss (training weights) of one depth map.
fn loss(task: &ForecastTask, batch: &Batch, depth: &Tensor, noise: &[Tensor]) -> f64 {
    let disps = four_scales(&to_disp(depth, task.model.depth_range()));
    let poses = ForecastTask::exact_poses(batch).unwrap();
    let (photo, smooth) = tch::no_grad(|| {
        task.photometric_terms(batch, &[0], &[disps.as_slice()], &poses, Some(noise))
    })
    .unwrap();
    let w = &task.loss.weights;
    w.photo * photo.double_value(&[0]) + w.smooth * smooth.double_value(&[0])
}

#[test]
fn the_exact_depth_is_the_photometric_minimum() {
    // a synthetic tree in the benchmark's layout: one sequence of 16 frames, seed 11
    let root = gen_tree("landscape", (64, 192), 16, 11);
    let sets = [
        format!("data.root={}", root.display()),
        "data.horizons=[0]".to_string(),
        "data.crop_scale=[1.0, 1.0]".to_string(),
        "data.flip_prob=0".to_string(),
        "data.color_jitter.brightness=0".to_string(),
        "data.color_jitter.contrast=0".to_string(),
        "data.color_jitter.saturation=0".to_string(),
        "data.color_jitter.hue=0".to_string(),
        "data.workers=1".to_string(),
        "model.init=[]".to_string(),
    ];
    let cfg = Config::load(&common::repo("configs/bench/oracle.yaml"), &sets).unwrap();
    let task = build_task(&cfg).unwrap();
    let ds = build_shared(&cfg.data, Role::Train).unwrap();
    let loader = Loader::new(ds, loader_options(&cfg.data, Role::Train, cfg.seed));
    let names = [
        "exact",
        "smoothed (9×9 mean)",
        "×2",
        "×0.5",
        "constant (median)",
        "far (10 km)",
    ];
    let mut sums = [0.0f64; 6];
    let mut batches = 0;
    for samples in loader.epoch(LoaderState::default()).take(4) {
        let batch = collate(&samples.unwrap(), tch::Device::Cpu).unwrap();
        let exact = exact_depth(&root, &batch);
        let sky = exact.le(0.0);
        let valid = exact.masked_select(&sky.logical_not());
        let median = valid.median().double_value(&[]);
        let smoothed = exact.avg_pool2d([9, 9], [1, 1], [4, 4], false, false, None);
        let candidates = [
            exact.shallow_clone(),
            smoothed.where_self(&sky.logical_not(), &Tensor::from(0.0)),
            &exact * 2.0,
            &exact * 0.5,
            exact.ones_like() * median,
            exact.ones_like() * 1e4,
        ];
        // one auto-masking noise draw for every candidate, so that only the depth differs
        let (b, s) = (batch.size() as i64, batch.targets[0].sources.len() as i64);
        let (h, w) = (exact.size()[2], exact.size()[3]);
        tch::manual_seed(batches);
        let noise: Vec<Tensor> = (0..4)
            .map(|_| Tensor::randn([b, s, h, w], (Kind::Float, tch::Device::Cpu)) * 1e-5)
            .collect();
        for (sum, c) in sums.iter_mut().zip(&candidates) {
            *sum += loss(&task, &batch, c, &noise);
        }
        batches += 1;
    }
    assert_eq!(batches, 4, "the tree gives 4 batches of 2 anchors");
    println!("pdcast's photometric loss, exact poses, {batches} batches of 2 anchors at 64x192:");
    for (n, s) in names.iter().zip(&sums) {
        println!(
            "  {n:<22} {:.4}  × exact {:.2}",
            s / batches as f64,
            s / sums[0]
        );
    }
    for (n, s) in names.iter().zip(&sums).skip(1) {
        assert!(
            *s > sums[0],
            "{n}: loss {s:.4} not above the exact depth's {:.4}",
            sums[0]
        );
    }
}
