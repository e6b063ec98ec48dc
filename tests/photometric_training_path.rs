//! The training path of the photometric loss with the *exact* geometry of a synthetic KITTI-360
//! tree: each horizon target's depth from the generator's `synthetic_exact_depth/` sidecar (cut,
//! zoomed and flipped as the sample was) and T_{target→source} = inv(C_s)·C_t from the batch's
//! `cam_to_world`, read by pdcast's own batch pipeline (training role, with and without crops /
//! zoom / flips / jitter).
//!
//! Checked: `ForecastTask::photometric_terms` of the smoke run's task (all horizons in one
//! grouped loss, as `ForecastTask::losses_of` runs it; zero automask noise) equals one
//! `multiscale_photometric_loss` per horizon, and with exact depth + pose it is well below the
//! same loss with the poses of `ForecastTask::poses` (PoseNet at init); the model's disparity →
//! depth range is the one assumed here (0.1–100 m).
//! Printed (the facts behind the automask and the disparity range): the exact target depth's
//! sky / beyond-range / near shares and quantiles, the ego translation and the texture of the
//! clean targets, and, per depth bin and per class, where pdcast's exact warp beats the identity
//! (what the automask keeps), its flow and its min pe. That the exact geometry is right is
//! `photometric_geometry`'s, that it beats wrong geometry `photometric_wrong_geometry`'s.
//! Trees: rendered at 64×192; rendered at 256×768 and resized to 64×192 by the reader
//! (antialiased); 192×704 with `PDCAST_PHOTO_FULL=1`.
//! Run: `make test-one T=photometric_training_path F=--nocapture` (about 40 s on 2
//! cores; 40 s more with `PDCAST_PHOTO_FULL=1`).
// index loops over (sample, channel, row, column) read more plainly than iterator chains here
#![allow(clippy::needless_range_loop)]
mod common;
mod photometric;

use pdcast::data::labels::LabelSet;
use pdcast::model::task::ForecastTask;
use photometric::*;
use std::collections::BTreeMap;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The smoke run's task (configs/smoke.yaml: PDCast + PoseNet at init, default loss settings),
/// whose `poses` / `photometric_terms` are what `ForecastTask::losses_of` trains with.
fn smoke_task(root: &Path, (h, w): (usize, usize)) -> ForecastTask {
    let cfg = pdcast::config::Config::load(
        &common::repo("configs/smoke.yaml"),
        &[
            format!("data.root={}", root.display()),
            format!("data.resize=[{h}, {w}]"),
        ],
    )
    .unwrap();
    tch::manual_seed(0);
    pdcast::run::build_task(&cfg).unwrap()
}

/// Depth bins (metres; 0 = sky) for the automask and parallax breakdown of the exact warp.
const BINS: [(f32, f32, &str); 7] = [
    (0.0, 0.0, "sky"),
    (0.0, 5.0, "0-5 m"),
    (5.0, 10.0, "5-10 m"),
    (10.0, 20.0, "10-20 m"),
    (20.0, 40.0, "20-40 m"),
    (40.0, 100.0, "40-100 m"),
    (100.0, f32::INFINITY, "> 100 m"),
];

fn bin_of(d: f32) -> usize {
    if d <= 0.0 {
        return 0;
    }
    BINS.iter()
        .skip(1)
        .position(|&(lo, hi, _)| d > lo && d <= hi)
        .map_or(6, |i| i + 1)
}

/// Per depth bin: pixels, where the exact warp beats the identity, flow to t+Δ−1 (px), flow < 0.5 px.
#[derive(Default, Clone, Copy)]
struct Bin {
    n: f64,
    wins: f64,
    flow: f64,
    small: f64,
}

/// Facts about the exact depth of the targets and the exact warp.
#[derive(Default)]
struct Facts {
    n: f64,
    sky: f64,
    beyond_max: f64,
    below_min: f64,
    all: Vec<f32>,
    /// per-frame ego translation |t| of T_{target→source} (metres)
    trans: Vec<f64>,
    grad_x: f64,
    grad_n: f64,
    bins: [Bin; 7],
    /// per codeps14 class: pixels, warp wins, min pe warped, min pe identity
    classes: BTreeMap<i64, (f64, f64, f64, f64)>,
}

impl Facts {
    /// The exact depth of the targets and the ego translation.
    fn add_depth(&mut self, hz: &Horizon) {
        for &v in hz.depth.iter().flatten() {
            self.n += 1.0;
            if v <= 0.0 {
                self.sky += 1.0;
            } else {
                self.all.push(v);
                if v as f64 > MAX_DEPTH {
                    self.beyond_max += 1.0;
                }
                if (v as f64) < MIN_DEPTH {
                    self.below_min += 1.0;
                }
            }
        }
        self.trans
            .extend(hz.exact.iter().flatten().map(translation_norm));
    }

    /// Texture: mean |∂x I| of the clean target.
    fn add_texture(&mut self, step: &Step, k: usize) {
        let (h, w) = (step.h, step.w);
        let tgt_img = to_vec(&step.batch.target_image(k));
        for j in 0..step.b {
            for c in 0..3 {
                for y in 0..h {
                    for x in 0..w - 1 {
                        let i = ((j * 3 + c) * h + y) * w + x;
                        self.grad_x += (tgt_img[i + 1] - tgt_img[i]).abs() as f64;
                        self.grad_n += 1.0;
                    }
                }
            }
        }
    }

    /// pdcast's exact warp per class and per depth bin: where it beats the identity, its flow
    /// and its min pe.
    fn add_warp(&mut self, step: &Step, hz: &Horizon) {
        let wp = Warp {
            disp: &hz.disp,
            poses: poses_tensor(&hz.exact),
            k: &step.batch.k,
            inv_k: &step.batch.inv_k,
        };
        let t = tch::no_grad(|| reprojection_terms(&step.batch, hz.k, &wp, &mut Acc::default()));
        let (wins, flow) = (to_vec(&t.wins), to_vec(&t.flow));
        let (min_w, min_i) = (to_vec(&t.min_w), to_vec(&t.min_i));
        let panoptic = step.batch.targets[hz.k].panoptic.as_ref().unwrap();
        let sem = Vec::<i64>::try_from(&panoptic.semantic.contiguous().view([-1])).unwrap();
        for (p, &c) in sem.iter().enumerate() {
            let e = self.classes.entry(c).or_default();
            e.0 += 1.0;
            e.1 += wins[p] as f64;
            e.2 += min_w[p] as f64;
            e.3 += min_i[p] as f64;
        }
        for j in 0..step.b {
            for (i, &d) in hz.depth[j].iter().enumerate() {
                let bin = &mut self.bins[bin_of(d)];
                let p = j * step.h * step.w + i;
                bin.n += 1.0;
                bin.wins += wins[p] as f64;
                bin.flow += flow[p] as f64;
                bin.small += (flow[p] < 0.5) as u8 as f64;
            }
        }
    }

    fn print(&mut self) {
        let mut all = std::mem::take(&mut self.all);
        all.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| quantile(&all, p);
        println!(
            "target depth: sky {:.1} %, > {MAX_DEPTH} m {:.2} %, < {MIN_DEPTH} m {:.2} %; non-sky quantiles 1/10/50/90/99 %: {:.1} {:.1} {:.1} {:.1} {:.1} m (max {:.1})",
            100.0 * self.sky / self.n,
            100.0 * self.beyond_max / self.n,
            100.0 * self.below_min / self.n,
            q(0.01), q(0.1), q(0.5), q(0.9), q(0.99), all[all.len() - 1]
        );
        let mut tr = self.trans.clone();
        tr.sort_by(|a, b| a.total_cmp(b));
        println!(
            "|t| of exact T_target->source: median {:.3} m (min {:.3}, max {:.3}); mean |dI/dx| of the clean targets {:.4}",
            tr[tr.len() / 2], tr[0], tr[tr.len() - 1],
            self.grad_x / self.grad_n
        );
        println!("exact warp by target depth: share of pixels / warp beats identity (automask keeps) / mean flow to t+D-1 / flow < 0.5 px");
        let total: f64 = self.bins.iter().map(|b| b.n).sum();
        for (bn, (_, _, label)) in self.bins.iter().zip(BINS) {
            if bn.n > 0.0 {
                println!(
                    "  {label:>9}: {:>5.1} % of pixels, warp wins {:>5.1} %, flow {:>5.2} px, < 0.5 px {:>5.1} %",
                    100.0 * bn.n / total,
                    100.0 * bn.wins / bn.n,
                    bn.flow / bn.n,
                    100.0 * bn.small / bn.n
                );
            }
        }
        println!("exact warp by class: share / warp beats identity / min pe warped vs identity");
        let names = LabelSet::Codeps14.classes();
        let total: f64 = self.classes.values().map(|c| c.0).sum();
        for (c, (n, wn, pw, pi)) in &self.classes {
            let label = names.get(*c as usize).map_or("ignore", |i| i.name);
            println!(
                "  {label:>12}: {:>5.1} % of pixels, warp wins {:>5.1} %, min pe {:.4} vs identity {:.4}",
                100.0 * n / total,
                100.0 * wn / n,
                pw / n,
                pi / n
            );
        }
    }
}

/// The training path's sums: the largest grouped-vs-per-horizon difference, the photo loss of
/// exact depth + pose and of exact depth + the task's PoseNet, per horizon.
#[derive(Default)]
struct Training {
    diff: f64,
    exact_photo: f64,
    posenet_photo: f64,
    n: f64,
}

/// `ForecastTask::photometric_terms` (all horizons in one grouped loss, as `losses_of` runs it)
/// with exact depth (`disps`, 4 scales per horizon) + exact pose (`exact`), vs one
/// `multiscale_photometric_loss` per horizon; and with `ForecastTask::poses` (PoseNet).
fn training_step(
    task: &ForecastTask,
    step: &Step,
    disps: &[Vec<Tensor>],
    exact: &[Vec<Tensor>],
    t: &mut Training,
) {
    let batch = &step.batch;
    let ks: Vec<usize> = (0..batch.targets.len()).collect();
    let n_src = batch.targets[0].sources.len() as i64;
    let (b, h, w) = (step.b as i64, step.h as i64, step.w as i64);
    let zeros = |g: i64| -> Vec<Tensor> {
        (0..4)
            .map(|_| Tensor::zeros([g * b, n_src, h, w], (Kind::Float, Device::Cpu)))
            .collect()
    };
    let disp_refs: Vec<&[Tensor]> = disps.iter().map(|d| d.as_slice()).collect();
    let noise = zeros(ks.len() as i64);
    let (photo_g, _) =
        tch::no_grad(|| task.photometric_terms(batch, &ks, &disp_refs, exact, Some(&noise)))
            .unwrap();
    let posenet = tch::no_grad(|| task.poses(batch, true));
    let (photo_p, _) =
        tch::no_grad(|| task.photometric_terms(batch, &ks, &disp_refs, &posenet, Some(&noise)))
            .unwrap();
    for &k in &ks {
        let kk = (&batch.k, &batch.inv_k);
        let one =
            tch::no_grad(|| multiscale_photo(batch, k, &disps[k], &exact[k], kk, Some(&zeros(1))))
                .photo
                .double_value(&[]);
        let g = photo_g.double_value(&[k as i64]);
        t.diff = t.diff.max((g - one).abs());
        t.exact_photo += g;
        t.posenet_photo += photo_p.double_value(&[k as i64]);
        t.n += 1.0;
    }
}

fn training_path_case(case: &Case, task: &ForecastTask) {
    assert_eq!(
        task.model.depth_range(),
        (MIN_DEPTH, MAX_DEPTH),
        "the model's disparity -> depth range"
    );
    let (mut facts, mut t) = (Facts::default(), Training::default());
    case.for_each_batch(|step| {
        // per horizon: exact 4-scale disparities and exact poses
        let (mut disps, mut exact) = (Vec::new(), Vec::new());
        for k in 0..step.batch.targets.len() {
            let hz = case.horizon(step, k);
            facts.add_depth(&hz);
            facts.add_texture(step, k);
            facts.add_warp(step, &hz);
            disps.push(four_scales(&hz.disp));
            exact.push(poses_tensor(&hz.exact));
        }
        training_step(task, step, &disps, &exact, &mut t);
    });
    println!("\n=== {} ===", case.title());
    facts.print();
    println!(
        "training path (ForecastTask::photometric_terms, all horizons grouped, zero automask noise): exact depth + pose photo {:.4} per horizon (per-horizon multiscale_photometric_loss differs by {:.1e}); with ForecastTask::poses (PoseNet at init) {:.4}",
        t.exact_photo / t.n,
        t.diff,
        t.posenet_photo / t.n
    );
    assert!(
        t.diff < 1e-5,
        "grouped training loss vs per-horizon: {}",
        t.diff
    );
    assert!(t.exact_photo < 0.75 * t.posenet_photo);
}

fn training_path(spec: &'static TreeSpec) {
    let tree = spec.generate();
    let task = smoke_task(&tree.root, spec.feed);
    for case in tree.cases() {
        training_path_case(&case, &task);
    }
    tree.remove();
}

#[test]
fn grouped_training_loss_64x192() {
    training_path(&RENDERED_64X192);
}

/// Rendered at 4× and resized to 64×192 by the reader (antialiased images).
#[test]
fn grouped_training_loss_64x192_from_4x_render() {
    training_path(&FROM_4X_256X768);
}

#[test]
fn grouped_training_loss_192x704() {
    if full_requested() {
        training_path(&FULL_192X704);
    }
}
