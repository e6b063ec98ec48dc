//! The photometric path with the *exact* geometry of a synthetic KITTI-360 tree: each horizon
//! target's depth from the generator's `synthetic_exact_depth/` sidecar (cut, zoomed and flipped
//! as the sample was) and T_{target→source} = inv(C_s)·C_t from the batch's `cam_to_world`, fed
//! through pdcast's own batch pipeline (training role, with and without crops / zoom / flips /
//! jitter) into `BackprojectDepth` → `Project3D` → `warp` → `reprojection_loss` and
//! `multiscale_photometric_loss`, with the batch's K / inv_K and the clean frames and sources that
//! `ForecastTask::losses` uses.
//!
//! Checked independently of pdcast's loss code (plain f64 loops in this file):
//! - the reconstructed exact depth equals the batch's LiDAR depth at every LiDAR pixel (so the
//!   crop / zoom / flip of the sidecar is the one the pipeline applied);
//! - `cam_to_world` equals the tree's `data_poses/<seq>/cam0_to_world.txt` (·diag(−1,1,1,1)
//!   when flipped) and the intrinsics equal P_rect_00 after the same crop / zoom / flip;
//! - geometric consistency: target pixels lifted with exact depth and moved with the exact pose
//!   land on source pixels whose exact depth equals the moved point's z;
//! - pdcast's sampling grid equals the one computed here, and the warped image equals a plain
//!   bilinear (border, align_corners) resampling.
//!
//! Then the warped/unwarped L1 ratio of exact depth + exact pose is compared with wrong poses
//! (inverted, rotation transposed, sources swapped, un-mirrored on flipped samples, identity, a
//! randomly initialised PoseNet) and wrong K, the training path itself
//! (`ForecastTask::photometric_terms`, all horizons grouped, and `ForecastTask::poses`) is checked
//! against the per-horizon loss, and the automask / disparity-range / texture facts are printed
//! (per depth bin and per class). Trees: rendered at 64×192; rendered at 256×768 and resized to
//! 64×192 by the reader (antialiased); 192×704 with `PDCAST_PHOTO_FULL=1`.
//! Run: `make test-one T=photometric_exact F=--nocapture` (about 2 min on 2 cores; 5 min with
//! `PDCAST_PHOTO_FULL=1`).
// index loops over (sample, source, row, column) read more plainly than iterator chains here
#![allow(clippy::needless_range_loop)]
mod common;

use pdcast::data::augment::{resize_nearest, Crop};
use pdcast::data::batch::{collate, Batch};
use pdcast::data::calib::Kitti360Calib;
use pdcast::data::config::{ColorJitterConfig, DataConfig, DatasetKind};
use pdcast::data::io::read_gray16;
use pdcast::data::labels::LabelSet;
use pdcast::data::loader::{Loader, LoaderState};
use pdcast::data::pipeline::{build_shared, loader_options, Role};
use pdcast::data::sample::Sample;
use pdcast::loss::photometric::{
    multiscale_photometric_loss, reprojection_loss, warp, BackprojectDepth, PhotometricConfig,
    PhotometricInputs, Project3D,
};
use pdcast::model::depth_decoder::disp_to_depth;
use pdcast::model::pose::PoseNet;
use pdcast::model::task::ForecastTask;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::{nn, Device, Kind, Tensor};

const MIN_DEPTH: f64 = 0.1;
const MAX_DEPTH: f64 = 100.0;

type M4 = [[f64; 4]; 4];

fn m4(v: &[f64]) -> M4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..16 {
        m[i / 4][i % 4] = v[i];
    }
    m
}

fn mul(a: &M4, b: &M4) -> M4 {
    let mut o = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            o[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    o
}

/// Inverse of [R t; 0 1] with R orthogonal (a proper rotation, or a mirrored one).
fn inv_rigid(m: &M4) -> M4 {
    let mut o = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            o[i][j] = m[j][i];
        }
    }
    for i in 0..3 {
        o[i][3] = -(0..3).map(|k| m[k][i] * m[k][3]).sum::<f64>();
    }
    o[3][3] = 1.0;
    o
}

fn apply(m: &M4, p: [f64; 3]) -> [f64; 3] {
    let mut o = [0.0; 3];
    for (i, v) in o.iter_mut().enumerate() {
        *v = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    }
    o
}

const MIRROR: M4 = [
    [-1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// Generate a synthetic KITTI-360 tree (one sequence: frames 0..80 % train).
fn gen_tree(name: &str, h: usize, w: usize, frames: usize) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pdcast_photo_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let t0 = std::time::Instant::now();
    let out = common::pdcast(&[
        "gen-data",
        "kitti360",
        "--out",
        dir.to_str().unwrap(),
        "--sequences",
        "1",
        "--frames",
        &frames.to_string(),
        "--height",
        &h.to_string(),
        "--width",
        &w.to_string(),
        "--seed",
        "5",
        "--threads",
        "2",
    ]);
    assert!(
        out.status.success(),
        "gen-data: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!(
        "gen-data kitti360 {h}x{w}, {frames} frames: {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    dir
}

/// The augmentation variants of the training role.
#[derive(Debug, Clone, Copy)]
struct Aug {
    name: &'static str,
    crop_scale: [f64; 2],
    crop_resize: bool,
    flip_prob: f64,
    jitter: bool,
}

const AUGS: [Aug; 3] = [
    Aug {
        name: "no augmentation",
        crop_scale: [1.0, 1.0],
        crop_resize: false,
        flip_prob: 0.0,
        jitter: false,
    },
    Aug {
        name: "crops 0.5-1 + flip 0.5 + jitter",
        crop_scale: [0.5, 1.0],
        crop_resize: false,
        flip_prob: 0.5,
        jitter: true,
    },
    Aug {
        name: "zoomed crops 0.5-1 + flip 1.0 + jitter",
        crop_scale: [0.5, 1.0],
        crop_resize: true,
        flip_prob: 1.0,
        jitter: true,
    },
];

fn data_cfg(root: &Path, (h, w): (usize, usize), a: &Aug) -> DataConfig {
    DataConfig {
        kind: DatasetKind::Kitti360,
        root: root.display().to_string(),
        val_split: String::new(),
        resize: [h, w],
        cache_dir: root.join("cache").display().to_string(),
        label_set: LabelSet::Codeps14,
        crop_scale: a.crop_scale,
        crop_resize: a.crop_resize,
        flip_prob: a.flip_prob,
        color_jitter: if a.jitter {
            ColorJitterConfig::default()
        } else {
            ColorJitterConfig {
                brightness: 0.0,
                contrast: 0.0,
                saturation: 0.0,
                hue: 0.0,
            }
        },
        batch_size: 2,
        workers: 1,
        prefetch: 1,
        ..Default::default()
    }
}

/// `kitti360/<seq>/<t>` → (seq, t).
fn seq_anchor(name: &str) -> (String, i64) {
    let mut p = name.split('/').skip(1);
    let seq = p.next().unwrap().to_string();
    (seq, p.next().unwrap().parse().unwrap())
}

/// The tree's exact depth of `frame`, cut / zoomed / flipped like sample `s` (metres, 0 = sky).
/// A tree rendered larger than the feed size is resized nearest first (as the reader resizes labels).
fn exact_depth(
    root: &Path,
    seq: &str,
    frame: i64,
    s: &Sample,
    (native, feed): ((usize, usize), (usize, usize)),
    zoom: bool,
) -> Vec<f32> {
    let p = root.join(format!(
        "synthetic_exact_depth/{seq}/image_00/{frame:010}.png"
    ));
    let png = read_gray16(&p).unwrap();
    assert_eq!((png.height, png.width), native, "{}", p.display());
    let full: Vec<f32> = resize_nearest(&png.data, native, feed)
        .iter()
        .map(|&v| v as f32 / 256.0)
        .collect();
    let c = s.crop;
    let is_full = c
        == Crop {
            y0: 0,
            x0: 0,
            h: feed.0,
            w: feed.1,
        };
    let mut d = if is_full {
        full
    } else {
        c.apply(&full, feed.1, 1)
    };
    if zoom && !is_full {
        d = resize_nearest(&d, (c.h, c.w), feed);
    }
    if s.flipped {
        for row in d.chunks_exact_mut(s.width) {
            row.reverse();
        }
    }
    assert_eq!(d.len(), s.height * s.width);
    d
}

/// Sigmoid disparity that `disp_to_depth(·, 0.1, 100)` maps to `depth` (sky / beyond 100 m → 0,
/// i.e. 100 m; nearer than 0.1 m → 1).
fn depth_to_disp(d: f64) -> f64 {
    if d <= 0.0 {
        return 0.0;
    }
    let (lo, hi) = (1.0 / MAX_DEPTH, 1.0 / MIN_DEPTH);
    ((1.0 / d - lo) / (hi - lo)).clamp(0.0, 1.0)
}

fn disp_depth(disp: f64) -> f64 {
    1.0 / (disp * (1.0 / MIN_DEPTH - 1.0 / MAX_DEPTH) + 1.0 / MAX_DEPTH)
}

/// Plain bilinear sampling of a CHW f32 image at continuous pixel (u, v) with border clamping
/// (grid_sample bilinear, padding border, align_corners=True).
fn bilinear(img: &[f32], h: usize, w: usize, c: usize, u: f64, v: f64) -> f64 {
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let p = |y: usize, x: usize| img[c * h * w + y * w + x] as f64;
    (1.0 - fy) * ((1.0 - fx) * p(y0, x0) + fx * p(y0, x1))
        + fy * ((1.0 - fx) * p(y1, x0) + fx * p(y1, x1))
}

fn to_vec(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(&t.to_kind(Kind::Float).contiguous().view([-1])).unwrap()
}

fn mats_tensor(ms: &[M4]) -> Tensor {
    let v: Vec<f32> = ms
        .iter()
        .flat_map(|m| m.iter().flatten().map(|&x| x as f32))
        .collect();
    Tensor::from_slice(&v).view([ms.len() as i64, 4, 4])
}

/// Per-variant sums over every (sample, horizon, source) pixel.
#[derive(Default, Clone)]
struct Acc {
    n: f64,
    l1_warp: f64,
    l1_id: f64,
    /// pixels whose warp lands inside the source image
    n_in: f64,
    l1_warp_in: f64,
    l1_id_in: f64,
    pe_warp: f64,
    pe_id: f64,
    /// per target pixel (min over sources): count, min-warp, min-identity, warp beat identity
    n_min: f64,
    min_warp: f64,
    min_id: f64,
    warp_wins: f64,
    /// multiscale_photometric_loss (photo, smooth, selection at scale 0) summed per horizon call
    calls: f64,
    photo: f64,
    smooth: f64,
    sel0: f64,
}

impl Acc {
    fn ratio(&self) -> f64 {
        self.l1_warp / self.l1_id
    }
    fn ratio_in(&self) -> f64 {
        self.l1_warp_in / self.l1_id_in
    }
}

/// Geometric consistency sums (plain f64): non-sky target pixels that project into the source.
#[derive(Default, Clone, Copy)]
struct Geo {
    n: f64,
    inside: f64,
    consistent: f64,
}

/// Fraction of target pixels (exact depth > 0) that land in the source at the exact depth of
/// one of the four surrounding source pixels, within 3 % + 5 cm.
fn geo_check(
    t_depth: &[f32],
    s_depth: &[f32],
    (h, w): (usize, usize),
    k: [f64; 4],
    t: &M4,
    g: &mut Geo,
) {
    let [fx, fy, cx, cy] = k;
    for y in 0..h {
        for x in 0..w {
            let d = t_depth[y * w + x] as f64;
            if d <= 0.0 {
                continue;
            }
            g.n += 1.0;
            let p = [d * (x as f64 - cx) / fx, d * (y as f64 - cy) / fy, d];
            let q = apply(t, p);
            if q[2] <= 0.1 {
                continue;
            }
            let (u, v) = (fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy);
            if u < 0.0 || v < 0.0 || u > (w - 1) as f64 || v > (h - 1) as f64 {
                continue;
            }
            g.inside += 1.0;
            // any of the four pixels around (u, v): depth varies fast across a pixel on the
            // ground near the horizon, so rounding to one pixel is not a fair test
            let (x0, y0) = (u.floor() as usize, v.floor() as usize);
            let ok = [(y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1)]
                .iter()
                .any(|&(yy, xx)| {
                    let ds = s_depth[yy.min(h - 1) * w + xx.min(w - 1)] as f64;
                    ds > 0.0 && (q[2] - ds).abs() <= 0.03 * ds + 0.05
                });
            if ok {
                g.consistent += 1.0;
            }
        }
    }
}

/// The disparity at the decoder's 4 scales (area-downsampled), as `HorizonOutputs::disp`.
fn four_scales(disp: &Tensor) -> Vec<Tensor> {
    (0..4)
        .map(|s| {
            let f = 1i64 << s;
            if f == 1 {
                disp.shallow_clone()
            } else {
                disp.avg_pool2d([f, f], [f, f], [0, 0], false, true, None)
            }
        })
        .collect()
}

/// pdcast's reprojection for one horizon and one list of poses (one `[B, 4, 4]` per source);
/// the sums go to `acc`. `disp` `[B, 1, H, W]`.
#[allow(clippy::too_many_arguments)]
fn pdcast_terms(
    batch: &Batch,
    k: usize,
    disp: &Tensor,
    poses: &[Tensor],
    kk: &Tensor,
    inv_k: &Tensor,
    acc: &mut Acc,
) -> (Tensor, Tensor, Tensor, Tensor) {
    let (b, _, h, w) = disp.size4().unwrap();
    let target = batch.target_image(k);
    let sources = batch.source_images(k).unbind(1);
    let (_, depth) = disp_to_depth(disp, MIN_DEPTH, MAX_DEPTH);
    let cam = BackprojectDepth::new(h, w, Device::Cpu).forward(&depth, inv_k);
    let project = Project3D::new(h, w);
    let mut pe_w = Vec::new();
    let mut pe_i = Vec::new();
    let mut flow = None;
    for (src, t) in sources.iter().zip(poses) {
        let grid = project.forward(&cam, kk, t);
        if flow.is_none() {
            // |grid − pixel| in pixels, [B, H, W]
            let id = Project3D::new(h, w).forward(
                &cam,
                kk,
                &Tensor::eye(4, (Kind::Float, Device::Cpu)).expand([b, 4, 4], true),
            );
            let scale = Tensor::from_slice(&[(w - 1) as f32 / 2.0, (h - 1) as f32 / 2.0]);
            flow = Some(
                ((&grid - id) * scale)
                    .square()
                    .sum_dim_intlist(3, false, None)
                    .sqrt(),
            );
        }
        let warped = warp(src, &grid, true);
        let inside = grid
            .abs()
            .amax([3i64].as_slice(), false)
            .le(1.0)
            .to_kind(Kind::Float)
            .unsqueeze(1);
        let l1w = (&warped - &target).abs().mean_dim(1, true, None);
        let l1i = (src - &target).abs().mean_dim(1, true, None);
        acc.n += (b * h * w) as f64;
        acc.l1_warp += l1w.sum(Kind::Double).double_value(&[]);
        acc.l1_id += l1i.sum(Kind::Double).double_value(&[]);
        acc.n_in += inside.sum(Kind::Double).double_value(&[]);
        acc.l1_warp_in += (&l1w * &inside).sum(Kind::Double).double_value(&[]);
        acc.l1_id_in += (&l1i * &inside).sum(Kind::Double).double_value(&[]);
        let pw = reprojection_loss(&warped, &target, 0.85);
        let pi = reprojection_loss(src, &target, 0.85);
        acc.pe_warp += pw.sum(Kind::Double).double_value(&[]);
        acc.pe_id += pi.sum(Kind::Double).double_value(&[]);
        pe_w.push(pw);
        pe_i.push(pi);
    }
    let min_w = Tensor::cat(&pe_w, 1).amin([1i64].as_slice(), false);
    let min_i = Tensor::cat(&pe_i, 1).amin([1i64].as_slice(), false);
    acc.n_min += (b * h * w) as f64;
    acc.min_warp += min_w.sum(Kind::Double).double_value(&[]);
    acc.min_id += min_i.sum(Kind::Double).double_value(&[]);
    let wins = min_w.lt_tensor(&min_i);
    acc.warp_wins += wins.sum(Kind::Double).double_value(&[]);
    // the full loss as ForecastTask::losses calls it (4 scales: area-downsampled disparities)
    let disps: Vec<Tensor> = (0..4)
        .map(|s| {
            let f = 1i64 << s;
            if f == 1 {
                disp.shallow_clone()
            } else {
                disp.avg_pool2d([f, f], [f, f], [0, 0], false, true, None)
            }
        })
        .collect();
    let scaled: Vec<Tensor> = disps
        .iter()
        .map(|d| {
            let s = d.size();
            target.internal_upsample_bilinear2d_aa([s[2], s[3]], false, None, None)
        })
        .collect();
    let inp = PhotometricInputs {
        disps: &disps,
        target: &target,
        target_scaled: &scaled,
        sources: &sources,
        poses,
        k: kk,
        inv_k,
        min_depth: MIN_DEPTH,
        max_depth: MAX_DEPTH,
    };
    let pl = multiscale_photometric_loss(&inp, &PhotometricConfig::default(), None).unwrap();
    acc.calls += 1.0;
    acc.photo += pl.photo.double_value(&[]);
    acc.smooth += pl.smooth.double_value(&[]);
    acc.sel0 += pl.identity_selection[0]
        .to_kind(Kind::Float)
        .mean(Kind::Float)
        .double_value(&[]);
    (wins, flow.unwrap(), min_w, min_i)
}

/// Facts about the exact depth of the targets.
#[derive(Default)]
struct DepthStats {
    n: f64,
    sky: f64,
    beyond_max: f64,
    below_min: f64,
    all: Vec<f32>,
    /// per-frame ego translation |t| of T_{target→source} (metres)
    trans: Vec<f64>,
    grad_x: f64,
    grad_n: f64,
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

struct CaseResult {
    accs: BTreeMap<&'static str, Acc>,
    geo: BTreeMap<&'static str, Geo>,
}

fn run_case(
    root: &Path,
    native: (usize, usize),
    feed: (usize, usize),
    aug: &Aug,
    batches: usize,
    task: &ForecastTask,
) -> CaseResult {
    let (fh, fw) = feed;
    let sizes = (native, feed);
    let cfg = data_cfg(root, feed, aug);
    let ds = build_shared(&cfg, Role::Train).unwrap();
    let loader = Loader::new(ds, loader_options(&cfg, Role::Train, 11));
    let calib = Kitti360Calib::load(&root.join("calibration")).unwrap();
    let native_k = calib.intrinsics();
    assert_eq!(calib.size, Some(native), "S_rect_00 is the rendered size");
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("synthetic_manifest.json")).unwrap(),
    )
    .unwrap();
    let cam = &manifest["sequences"][0]["camera"];
    let man_k = ["fx", "fy", "cx", "cy"].map(|c| cam[c].as_f64().unwrap());
    for i in 0..4 {
        assert!(
            (man_k[i] - native_k[i]).abs() < 1e-5,
            "manifest {man_k:?} vs calib {native_k:?}"
        );
    }
    let (nh, nw) = native;
    let expect_k = [
        552.554261 * nw as f64 / 1408.0,
        552.554261 * nh as f64 / 376.0,
        682.049453 * nw as f64 / 1408.0,
        238.769549 * nh as f64 / 376.0,
    ];
    for i in 0..4 {
        assert!(
            (expect_k[i] - native_k[i]).abs() < 1e-4 * expect_k[i].abs().max(1.0),
            "P_rect_00 {native_k:?} is not the real camera scaled: {expect_k:?}"
        );
    }
    // poses as written by the generator (rectified cam0 -> world)
    let mut c2w_file: BTreeMap<(String, i64), M4> = BTreeMap::new();
    for seq in manifest["sequences"].as_array().unwrap() {
        let name = seq["name"].as_str().unwrap().to_string();
        let text =
            std::fs::read_to_string(root.join(format!("data_poses/{name}/cam0_to_world.txt")))
                .unwrap();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            c2w_file.insert((name.clone(), v[0] as i64), m4(&v[1..17]));
        }
    }

    let variants: [&'static str; 12] = [
        "exact depth + exact pose",
        "exact depth, pose inverted",
        "exact depth, rotation transposed",
        "exact depth, sources swapped",
        "exact depth, identity pose",
        "exact depth, flip not mirrored",
        "exact depth, random PoseNet",
        "far plane (100 m) + exact pose",
        "exact depth x2 + exact pose",
        "exact depth + exact pose, cx+2px",
        "exact depth + exact pose, K of uncropped",
        "exact depth, pose from world mix-up",
    ];
    let mut accs: BTreeMap<&'static str, Acc> =
        variants.iter().map(|v| (*v, Acc::default())).collect();
    let mut geo: BTreeMap<&'static str, Geo> = BTreeMap::new();
    let mut dstats = DepthStats::default();
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let posenet = PoseNet::new(vs.root() / "pose");
    let (mut n_samples, mut n_flipped, mut n_cropped, mut n_jitter) = (0, 0, 0, 0);
    let (mut lidar_px, mut lidar_all, mut grid_err, mut warp_err) = (0usize, 0usize, 0f64, 0f64);
    let mut rand_trans = Vec::new();
    let mut bins = [Bin::default(); 7];
    let (mut train_diff, mut train_exact_photo, mut train_posenet_photo, mut train_n) =
        (0f64, 0f64, 0f64, 0f64);
    assert_eq!(
        task.model.depth_range(),
        (MIN_DEPTH, MAX_DEPTH),
        "the model's disparity -> depth range"
    );
    // per codeps14 class: pixels, warp wins, min pe warped, min pe identity
    let mut classes: BTreeMap<i64, (f64, f64, f64, f64)> = BTreeMap::new();

    for (bi, got) in loader.epoch(LoaderState::default()).enumerate() {
        if bi >= batches {
            break;
        }
        let samples = got.unwrap();
        let batch = collate(&samples, Device::Cpu).unwrap();
        let (b, f, _, h, w) = {
            let s = batch.frames.size();
            (
                s[0] as usize,
                s[1] as usize,
                s[2],
                s[3] as usize,
                s[4] as usize,
            )
        };
        let c2w_b = to_vec(
            batch
                .cam_to_world
                .as_ref()
                .expect("cam_to_world in the batch"),
        );
        let kv = to_vec(&batch.intrinsics);
        let kk_mat = to_vec(&batch.k);
        let invk_mat = to_vec(&batch.inv_k);
        for (j, s) in samples.iter().enumerate() {
            n_samples += 1;
            n_flipped += s.flipped as usize;
            n_jitter += s.jitter.is_some() as usize;
            let full = s.crop
                == Crop {
                    y0: 0,
                    x0: 0,
                    h: fh,
                    w: fw,
                };
            n_cropped += !full as usize;
            let zoom = aug.crop_resize && !full;
            // --- intrinsics: P_rect_00 after crop / zoom / flip, computed here ---
            // reader: resize native -> feed with the pixel-centre rule f' = f·s, c' = (c + ½)·s − ½
            let (rx, ry) = (fw as f64 / nw as f64, fh as f64 / nh as f64);
            let fk = [
                native_k[0] * rx,
                native_k[1] * ry,
                (native_k[2] + 0.5) * rx - 0.5,
                (native_k[3] + 0.5) * ry - 0.5,
            ];
            let mut e = [
                fk[0],
                fk[1],
                fk[2] - s.crop.x0 as f64,
                fk[3] - s.crop.y0 as f64,
            ];
            if zoom {
                let (sx, sy) = (fw as f64 / s.crop.w as f64, fh as f64 / s.crop.h as f64);
                e = [
                    e[0] * sx,
                    e[1] * sy,
                    (e[2] + 0.5) * sx - 0.5,
                    (e[3] + 0.5) * sy - 0.5,
                ];
            }
            if s.flipped {
                e[2] = (w - 1) as f64 - e[2];
            }
            for i in 0..4 {
                assert!(
                    (e[i] - s.intrinsics[i]).abs() < 1e-6,
                    "{}: intrinsics {:?} vs expected {e:?}",
                    s.name,
                    s.intrinsics
                );
                assert!((kv[j * 4 + i] as f64 - e[i]).abs() < 1e-3);
            }
            let kb = &kk_mat[j * 16..j * 16 + 16];
            let ib = &invk_mat[j * 16..j * 16 + 16];
            assert!((kb[0] as f64 - e[0]).abs() < 1e-3 && (kb[2] as f64 - e[2]).abs() < 1e-3);
            assert!((kb[5] as f64 - e[1]).abs() < 1e-3 && (kb[6] as f64 - e[3]).abs() < 1e-3);
            assert!(
                (ib[0] as f64 * e[0] - 1.0).abs() < 1e-5
                    && (ib[2] as f64 + e[2] / e[0]).abs() < 1e-4
            );
            // --- poses: the batch's cam_to_world is the written rectified cam0 -> world ---
            let (seq, anchor) = seq_anchor(&s.name);
            for fi in 0..f {
                let frame = anchor + batch.frame_offsets[fi];
                let mut want = c2w_file[&(seq.clone(), frame)];
                if s.flipped {
                    want = mul(&want, &MIRROR);
                }
                let got = m4(&s.cam_to_world.as_ref().unwrap()[fi]);
                let gb = &c2w_b[(j * f + fi) * 16..(j * f + fi + 1) * 16];
                for r in 0..4 {
                    for c in 0..4 {
                        assert!(
                            (got[r][c] - want[r][c]).abs() < 1e-6,
                            "{}: cam_to_world of frame {frame}",
                            s.name
                        );
                        assert!(
                            (gb[r * 4 + c] as f64 - want[r][c]).abs()
                                < 1e-3 * want[r][c].abs().max(1.0)
                        );
                    }
                }
            }
        }

        // per horizon: exact 4-scale disparities and exact poses, for the training path below
        let mut train_disps: Vec<Vec<Tensor>> = Vec::new();
        let mut train_exact: Vec<Vec<Tensor>> = Vec::new();
        for (k, tg) in batch.targets.iter().enumerate() {
            // which frames are sources: t+Δ−1 and t+Δ+1
            let to = batch.frame_offsets[tg.frame as usize];
            let so: Vec<i64> = tg
                .sources
                .iter()
                .map(|&i| batch.frame_offsets[i as usize])
                .collect();
            assert_eq!(to, tg.horizon);
            assert_eq!(so, vec![to - 1, to + 1], "sources of t+{to}");
            // exact depth of the target (and sources, for the geometric check), per sample
            let mut disp_v = Vec::with_capacity(b * h * w);
            let mut depth_tgts = Vec::new();
            let mut depth_srcs: Vec<Vec<Vec<f32>>> = Vec::new();
            for (j, s) in samples.iter().enumerate() {
                let (seq, anchor) = seq_anchor(&s.name);
                let full = s.crop
                    == Crop {
                        y0: 0,
                        x0: 0,
                        h: fh,
                        w: fw,
                    };
                let zoom = aug.crop_resize && !full;
                let d = exact_depth(root, &seq, anchor + to, s, sizes, zoom);
                // the pipeline's LiDAR depth equals it wherever there is a return
                let lidar = &s.targets[k].depth;
                for (l, e) in lidar.iter().zip(&d) {
                    if *l > 0.0 {
                        lidar_all += 1;
                        let close = (l - e).abs() <= 0.5 / 256.0 + 1e-4 * l;
                        // at the rendered size every return is the pixel's exact depth; after a
                        // downscale the nearest LiDAR return of a block wins, not its centre
                        // pixel, so only most agree
                        assert!(
                            close || native != feed,
                            "{}: LiDAR {l} vs exact {e} (crop/flip of the sidecar)",
                            s.name
                        );
                        lidar_px += close as usize;
                    }
                }
                for &v in &d {
                    dstats.n += 1.0;
                    if v <= 0.0 {
                        dstats.sky += 1.0;
                    } else {
                        dstats.all.push(v);
                        if v as f64 > MAX_DEPTH {
                            dstats.beyond_max += 1.0;
                        }
                        if (v as f64) < MIN_DEPTH {
                            dstats.below_min += 1.0;
                        }
                    }
                }
                disp_v.extend(d.iter().map(|&v| depth_to_disp(v as f64) as f32));
                depth_srcs.push(
                    so.iter()
                        .map(|o| exact_depth(root, &seq, anchor + o, s, sizes, zoom))
                        .collect(),
                );
                depth_tgts.push(d);
                let _ = j;
            }
            let disp = Tensor::from_slice(&disp_v).view([b as i64, 1, h as i64, w as i64]);
            train_disps.push(four_scales(&disp));
            // exact poses T_{target->source} = inv(C_s) C_t, per source: [B] matrices
            let c2w = |j: usize, fi: usize| m4(&samples[j].cam_to_world.as_ref().unwrap()[fi]);
            let exact: Vec<Vec<M4>> = tg
                .sources
                .iter()
                .map(|&si| {
                    (0..b)
                        .map(|j| mul(&inv_rigid(&c2w(j, si as usize)), &c2w(j, tg.frame as usize)))
                        .collect()
                })
                .collect();
            train_exact.push(exact.iter().map(|v| mats_tensor(v)).collect());
            for per_src in &exact {
                for t in per_src {
                    dstats
                        .trans
                        .push((t[0][3].powi(2) + t[1][3].powi(2) + t[2][3].powi(2)).sqrt());
                }
            }
            // texture: mean |∂x I| of the clean target
            let tgt_img = to_vec(&batch.target_image(k));
            for j in 0..b {
                for c in 0..3 {
                    for y in 0..h {
                        for x in 0..w - 1 {
                            let i = ((j * 3 + c) * h + y) * w + x;
                            dstats.grad_x += (tgt_img[i + 1] - tgt_img[i]).abs() as f64;
                            dstats.grad_n += 1.0;
                        }
                    }
                }
            }
            // --- independent check of pdcast's grid and warp, exact pose ---
            {
                let (_, depth) = disp_to_depth(&disp, MIN_DEPTH, MAX_DEPTH);
                let cam = BackprojectDepth::new(h as i64, w as i64, Device::Cpu)
                    .forward(&depth, &batch.inv_k);
                let sources = batch.source_images(k).unbind(1);
                for (si, src) in sources.iter().enumerate() {
                    let grid = Project3D::new(h as i64, w as i64).forward(
                        &cam,
                        &batch.k,
                        &mats_tensor(&exact[si]),
                    );
                    let warped = to_vec(&warp(src, &grid, true));
                    let g = to_vec(&grid);
                    let srcv = to_vec(src);
                    for j in 0..b {
                        let kj = samples[j].intrinsics;
                        let t = &exact[si][j];
                        for y in (0..h).step_by(3) {
                            for x in (0..w).step_by(3) {
                                let dd = disp_depth(disp_v[(j * h + y) * w + x] as f64);
                                let p = [
                                    dd * (x as f64 - kj[2]) / kj[0],
                                    dd * (y as f64 - kj[3]) / kj[1],
                                    dd,
                                ];
                                let q = apply(t, p);
                                let (u, v) = (
                                    kj[0] * q[0] / (q[2] + 1e-7) + kj[2],
                                    kj[1] * q[1] / (q[2] + 1e-7) + kj[3],
                                );
                                let gi = ((j * h + y) * w + x) * 2;
                                let (gu, gv) = (
                                    (g[gi] as f64 / 2.0 + 0.5) * (w - 1) as f64,
                                    (g[gi + 1] as f64 / 2.0 + 0.5) * (h - 1) as f64,
                                );
                                if q[2] > 0.1
                                    && u.abs() < 4.0 * w as f64
                                    && v.abs() < 4.0 * h as f64
                                {
                                    grid_err = grid_err.max((gu - u).abs().max((gv - v).abs()));
                                    for c in 0..3 {
                                        let mine = bilinear(
                                            &srcv[j * 3 * h * w..(j + 1) * 3 * h * w],
                                            h,
                                            w,
                                            c,
                                            u,
                                            v,
                                        );
                                        let theirs = warped[((j * 3 + c) * h + y) * w + x] as f64;
                                        warp_err = warp_err.max((mine - theirs).abs());
                                    }
                                }
                            }
                        }
                    }
                }
            }
            // --- variants ---
            let t_of =
                |ms: &[Vec<M4>]| -> Vec<Tensor> { ms.iter().map(|v| mats_tensor(v)).collect() };
            let inverted: Vec<Vec<M4>> = exact
                .iter()
                .map(|v| v.iter().map(inv_rigid).collect())
                .collect();
            let transposed: Vec<Vec<M4>> = exact
                .iter()
                .map(|v| {
                    v.iter()
                        .map(|m| {
                            let mut o = *m;
                            for r in 0..3 {
                                for c in 0..3 {
                                    o[r][c] = m[c][r];
                                }
                            }
                            o
                        })
                        .collect()
                })
                .collect();
            let swapped: Vec<Vec<M4>> = exact.iter().rev().cloned().collect();
            let ident: Vec<Vec<M4>> = exact
                .iter()
                .map(|v| {
                    v.iter()
                        .map(|_| {
                            m4(&[
                                1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
                            ])
                        })
                        .collect()
                })
                .collect();
            let unmirrored: Vec<Vec<M4>> = exact
                .iter()
                .map(|v| {
                    v.iter()
                        .enumerate()
                        .map(|(j, m)| {
                            if samples[j].flipped {
                                mul(&MIRROR, &mul(m, &MIRROR))
                            } else {
                                *m
                            }
                        })
                        .collect()
                })
                .collect();
            // world mix-up: inv(C_t)·C_s (source -> target written as target -> source) is the
            // inverse; C_t·inv(C_s) is a frame mix-up (world-frame relative motion)
            let world_mix: Vec<Vec<M4>> = tg
                .sources
                .iter()
                .map(|&si| {
                    (0..b)
                        .map(|j| mul(&c2w(j, tg.frame as usize), &inv_rigid(&c2w(j, si as usize))))
                        .collect()
                })
                .collect();
            let random: Vec<Tensor> = tch::no_grad(|| {
                let norm = |x: &Tensor| (x - 0.45) / 0.225;
                let target = norm(&batch.frames.select(1, tg.frame));
                tg.sources
                    .iter()
                    .map(|&si| {
                        let src = norm(&batch.frames.select(1, si));
                        let past = batch.frame_offsets[si as usize] < to;
                        posenet.predict_pose(&target, &src, past, true)
                    })
                    .collect()
            });
            for t in &random {
                let tv = to_vec(t);
                for j in 0..b {
                    let o = j * 16;
                    rand_trans.push(
                        ((tv[o + 3] as f64).powi(2)
                            + (tv[o + 7] as f64).powi(2)
                            + (tv[o + 11] as f64).powi(2))
                        .sqrt(),
                    );
                }
            }
            let far = Tensor::zeros(
                [b as i64, 1, h as i64, w as i64],
                (Kind::Float, Device::Cpu),
            );
            let disp_x2 = Tensor::from_slice(
                &disp_v
                    .iter()
                    .map(|&d| {
                        let dd = disp_depth(d as f64);
                        depth_to_disp(dd * 2.0) as f32
                    })
                    .collect::<Vec<_>>(),
            )
            .view([b as i64, 1, h as i64, w as i64]);
            // K with cx + 2 px
            let shift = |m: &Tensor, dcx: &[f64], inverse: bool| -> Tensor {
                let mut v = to_vec(m);
                for j in 0..b {
                    let kj = samples[j].intrinsics;
                    let cx = kj[2] + dcx[j];
                    if inverse {
                        v[j * 16 + 2] = (-cx / kj[0]) as f32;
                    } else {
                        v[j * 16 + 2] = cx as f32;
                    }
                }
                Tensor::from_slice(&v).view([b as i64, 4, 4])
            };
            let two = vec![2.0; b];
            let uncropped: Vec<f64> = samples
                .iter()
                .map(|s| {
                    if s.flipped {
                        -(s.crop.x0 as f64)
                    } else {
                        s.crop.x0 as f64
                    }
                })
                .collect();
            let (k2, ik2) = (
                shift(&batch.k, &two, false),
                shift(&batch.inv_k, &two, true),
            );
            let (ku, iku) = (
                shift(&batch.k, &uncropped, false),
                shift(&batch.inv_k, &uncropped, true),
            );
            let runs: Vec<(&'static str, &Tensor, Vec<Tensor>, &Tensor, &Tensor)> = vec![
                (variants[0], &disp, t_of(&exact), &batch.k, &batch.inv_k),
                (variants[1], &disp, t_of(&inverted), &batch.k, &batch.inv_k),
                (
                    variants[2],
                    &disp,
                    t_of(&transposed),
                    &batch.k,
                    &batch.inv_k,
                ),
                (variants[3], &disp, t_of(&swapped), &batch.k, &batch.inv_k),
                (variants[4], &disp, t_of(&ident), &batch.k, &batch.inv_k),
                (
                    variants[5],
                    &disp,
                    t_of(&unmirrored),
                    &batch.k,
                    &batch.inv_k,
                ),
                (variants[6], &disp, random, &batch.k, &batch.inv_k),
                (variants[7], &far, t_of(&exact), &batch.k, &batch.inv_k),
                (variants[8], &disp_x2, t_of(&exact), &batch.k, &batch.inv_k),
                (variants[9], &disp, t_of(&exact), &k2, &ik2),
                (variants[10], &disp, t_of(&exact), &ku, &iku),
                (
                    variants[11],
                    &disp,
                    t_of(&world_mix),
                    &batch.k,
                    &batch.inv_k,
                ),
            ];
            tch::manual_seed(1);
            for (name, d, poses, kk, ik) in runs {
                let (wins, flow, min_w, min_i) = tch::no_grad(|| {
                    pdcast_terms(&batch, k, d, &poses, kk, ik, accs.get_mut(name).unwrap())
                });
                if name == variants[0] {
                    let (wins, flow) = (to_vec(&wins), to_vec(&flow));
                    let (min_w, min_i) = (to_vec(&min_w), to_vec(&min_i));
                    let sem = Vec::<i64>::try_from(
                        &tg.panoptic
                            .as_ref()
                            .unwrap()
                            .semantic
                            .contiguous()
                            .view([-1]),
                    )
                    .unwrap();
                    for (p, &c) in sem.iter().enumerate() {
                        let e = classes.entry(c).or_default();
                        e.0 += 1.0;
                        e.1 += wins[p] as f64;
                        e.2 += min_w[p] as f64;
                        e.3 += min_i[p] as f64;
                    }
                    for j in 0..b {
                        for (i, &d) in depth_tgts[j].iter().enumerate() {
                            let bin = &mut bins[bin_of(d)];
                            let p = j * h * w + i;
                            bin.n += 1.0;
                            bin.wins += wins[p] as f64;
                            bin.flow += flow[p] as f64;
                            bin.small += (flow[p] < 0.5) as u8 as f64;
                        }
                    }
                }
            }
            // geometric consistency (plain f64) for the pose variants
            for (name, ms) in [
                (variants[0], &exact),
                (variants[1], &inverted),
                (variants[3], &swapped),
                (variants[5], &unmirrored),
                (variants[11], &world_mix),
            ] {
                let g = geo.entry(name).or_default();
                for j in 0..b {
                    for si in 0..ms.len() {
                        geo_check(
                            &depth_tgts[j],
                            &depth_srcs[j][si],
                            (h, w),
                            samples[j].intrinsics,
                            &ms[si][j],
                            g,
                        );
                    }
                }
            }
        }
        // --- the training path: ForecastTask::photometric_terms (all horizons in one grouped
        // loss, as losses_of runs it) with exact depth + pose, vs one
        // multiscale_photometric_loss per horizon; and with ForecastTask::poses (PoseNet) ---
        let ks: Vec<usize> = (0..batch.targets.len()).collect();
        let n_src = batch.targets[0].sources.len() as i64;
        let zeros = |g: i64| -> Vec<Tensor> {
            (0..4)
                .map(|_| {
                    Tensor::zeros(
                        [g * b as i64, n_src, h as i64, w as i64],
                        (Kind::Float, Device::Cpu),
                    )
                })
                .collect()
        };
        let disp_refs: Vec<&[Tensor]> = train_disps.iter().map(|d| d.as_slice()).collect();
        let (photo_g, _) = tch::no_grad(|| {
            task.photometric_terms(
                &batch,
                &ks,
                &disp_refs,
                &train_exact,
                Some(&zeros(ks.len() as i64)),
            )
        })
        .unwrap();
        let posenet = tch::no_grad(|| task.poses(&batch, true));
        let (photo_p, _) = tch::no_grad(|| {
            task.photometric_terms(
                &batch,
                &ks,
                &disp_refs,
                &posenet,
                Some(&zeros(ks.len() as i64)),
            )
        })
        .unwrap();
        for &k in &ks {
            let target = batch.target_image(k);
            let sources = batch.source_images(k).unbind(1);
            let scaled: Vec<Tensor> = train_disps[k]
                .iter()
                .map(|d| {
                    let sz = d.size();
                    target.internal_upsample_bilinear2d_aa([sz[2], sz[3]], false, None, None)
                })
                .collect();
            let inp = PhotometricInputs {
                disps: &train_disps[k],
                target: &target,
                target_scaled: &scaled,
                sources: &sources,
                poses: &train_exact[k],
                k: &batch.k,
                inv_k: &batch.inv_k,
                min_depth: MIN_DEPTH,
                max_depth: MAX_DEPTH,
            };
            let one = tch::no_grad(|| {
                multiscale_photometric_loss(&inp, &PhotometricConfig::default(), Some(&zeros(1)))
            })
            .unwrap()
            .photo
            .double_value(&[]);
            let g = photo_g.double_value(&[k as i64]);
            train_diff = train_diff.max((g - one).abs());
            train_exact_photo += g;
            train_posenet_photo += photo_p.double_value(&[k as i64]);
            train_n += 1.0;
        }
    }
    println!(
        "\n=== rendered {nh}x{nw}, fed {fh}x{fw}, {} ===\n{n_samples} samples ({n_flipped} flipped, {n_cropped} cropped, {n_jitter} jittered); LiDAR pixels matching the cut exact depth: {lidar_px} of {lidar_all}; pdcast grid vs plain f64: max {grid_err:.2e} px; warp vs plain bilinear: max {warp_err:.2e}",
        aug.name
    );
    let mut all = std::mem::take(&mut dstats.all);
    all.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| all[((all.len() - 1) as f64 * p) as usize];
    let mut tr = dstats.trans.clone();
    tr.sort_by(|a, b| a.total_cmp(b));
    rand_trans.sort_by(|a, b| a.total_cmp(b));
    println!(
        "target depth: sky {:.1} %, > {MAX_DEPTH} m {:.2} %, < {MIN_DEPTH} m {:.2} %; non-sky quantiles 1/10/50/90/99 %: {:.1} {:.1} {:.1} {:.1} {:.1} m (max {:.1})",
        100.0 * dstats.sky / dstats.n,
        100.0 * dstats.beyond_max / dstats.n,
        100.0 * dstats.below_min / dstats.n,
        q(0.01), q(0.1), q(0.5), q(0.9), q(0.99), all[all.len() - 1]
    );
    println!(
        "|t| of exact T_target->source: median {:.3} m (min {:.3}, max {:.3}); random PoseNet |t| median {:.4} (max {:.4}); mean |dI/dx| of the clean targets {:.4}",
        tr[tr.len() / 2], tr[0], tr[tr.len() - 1],
        rand_trans[rand_trans.len() / 2], rand_trans[rand_trans.len() - 1],
        dstats.grad_x / dstats.grad_n
    );
    println!(
        "{:<42} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "variant",
        "L1w/L1i",
        "in-view",
        "pe_w",
        "pe_id",
        "minpe_w",
        "minpe_i",
        "warpwin",
        "photo",
        "sel0"
    );
    for name in variants {
        let a = &accs[name];
        println!(
            "{:<42} {:>7.3} {:>7.3} {:>7.4} {:>7.4} {:>7.4} {:>7.4} {:>6.1}% {:>7.4} {:>6.1}%",
            name,
            a.ratio(),
            a.ratio_in(),
            a.pe_warp / a.n,
            a.pe_id / a.n,
            a.min_warp / a.n_min,
            a.min_id / a.n_min,
            100.0 * a.warp_wins / a.n_min,
            a.photo / a.calls,
            100.0 * a.sel0 / a.calls,
        );
    }
    let e = &accs[variants[0]];
    println!(
        "(photo with everything identity-selected = mean min identity pe {:.4}; smoothness of the exact disparity {:.4} (x1e-3 = {:.2e}); in-view fraction of the exact warp {:.1} %)",
        e.min_id / e.n_min,
        e.smooth / e.calls,
        1e-3 * e.smooth / e.calls,
        100.0 * e.n_in / e.n
    );
    println!("exact warp by target depth: share of pixels / warp beats identity (automask keeps) / mean flow to t+D-1 / flow < 0.5 px");
    let total: f64 = bins.iter().map(|b| b.n).sum();
    for (bn, (_, _, label)) in bins.iter().zip(BINS) {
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
    let total: f64 = classes.values().map(|c| c.0).sum();
    for (c, (n, wn, pw, pi)) in &classes {
        let label = names.get(*c as usize).map_or("ignore", |i| i.name);
        println!(
            "  {label:>12}: {:>5.1} % of pixels, warp wins {:>5.1} %, min pe {:.4} vs identity {:.4}",
            100.0 * n / total,
            100.0 * wn / n,
            pw / n,
            pi / n
        );
    }
    for (name, g) in &geo {
        println!(
            "geometry {:<40} in view {:>5.1} % of non-sky target pixels, depth-consistent {:>5.1} % of those in view",
            name,
            100.0 * g.inside / g.n,
            100.0 * g.consistent / g.inside
        );
    }
    println!(
        "training path (ForecastTask::photometric_terms, all horizons grouped, zero automask noise): exact depth + pose photo {:.4} per horizon (per-horizon multiscale_photometric_loss differs by {train_diff:.1e}); with ForecastTask::poses (PoseNet at init) {:.4}",
        train_exact_photo / train_n,
        train_posenet_photo / train_n
    );
    assert!(
        train_diff < 1e-5,
        "grouped training loss vs per-horizon: {train_diff}"
    );
    assert!(train_exact_photo < 0.75 * train_posenet_photo);
    assert!(
        lidar_px > 100,
        "too few LiDAR pixels to check the cut of the sidecar"
    );
    // after a downscale the LiDAR map keeps the nearest return of each block: no exact check
    assert!(native != feed || lidar_px == lidar_all);
    assert!(
        grid_err < 0.05,
        "pdcast's grid is {grid_err} px from the plain projection"
    );
    assert!(
        warp_err < 1e-3,
        "pdcast's warp is {warp_err} from plain bilinear sampling"
    );
    CaseResult { accs, geo }
}

/// The assertions shared by the resolutions.
fn check(r: &CaseResult, aug: &Aug, max_ratio: f64) {
    let exact = &r.accs["exact depth + exact pose"];
    let g = r.geo["exact depth + exact pose"];
    let ratio = exact.ratio();
    // verified geometry: lifting with exact depth and moving with the exact pose lands on the
    // same surface in the source for most non-sky pixels
    assert!(
        g.consistent / g.inside > 0.85,
        "{}: exact geometry is consistent for only {:.1} % of the pixels in view",
        aug.name,
        100.0 * g.consistent / g.inside
    );
    assert!(
        ratio < max_ratio,
        "{}: exact depth + pose warp L1 is {ratio:.3} of the unwarped L1",
        aug.name
    );
    // the test tells a sign / frame mix-up
    for bad in [
        "exact depth, pose inverted",
        "exact depth, sources swapped",
        "exact depth, pose from world mix-up",
        "exact depth, identity pose",
    ] {
        let rb = r.accs[bad].ratio();
        assert!(
            rb > ratio * 1.4,
            "{}: {bad} gives {rb:.3}, exact {ratio:.3}",
            aug.name
        );
    }
    let gi = r.geo["exact depth, pose inverted"];
    assert!(gi.consistent / gi.inside < 0.75 * g.consistent / g.inside);
    // and intrinsics that miss the crop offset (only distinguishable when samples are cropped);
    // a pose not mirrored with a flipped image is NOT distinguishable on this scene (straight
    // driving: no lateral translation or yaw for the mirror to change), so it is only printed
    if aug.crop_scale[0] < 1.0 && !aug.crop_resize {
        let ru = r.accs["exact depth + exact pose, K of uncropped"].ratio();
        assert!(
            ru > ratio * 1.3,
            "{}: uncropped K gives {ru:.3}, exact {ratio:.3}",
            aug.name
        );
    }
    // exact geometry beats the identity for most pixels (the automask keeps them)
    assert!(exact.warp_wins / exact.n_min > 0.5);
    assert!(exact.min_warp < exact.min_id);
}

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

/// One tree rendered at `native` with `frames` frames per sequence, read at `feed`, each of
/// `augs` over `batches` batches; every ratio checked against `limit`.
fn warp_cases(
    name: &str,
    native: (usize, usize),
    feed: (usize, usize),
    frames: usize,
    augs: &[Aug],
    batches: usize,
    limit: f64,
) {
    tch::set_num_threads(1);
    let root = gen_tree(name, native.0, native.1, frames);
    let task = smoke_task(&root, feed);
    for aug in augs {
        let r = run_case(&root, native, feed, aug, batches, &task);
        check(&r, aug, limit);
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn exact_depth_and_pose_warp_64x192() {
    warp_cases("64x192", (64, 192), (64, 192), 30, &AUGS, 8, 0.7);
}

/// The same scene rendered at 4× and resized to 64×192 by the reader (antialiased images, the
/// intrinsics through the pixel-centre rule): the exact warp matches much better.
#[test]
fn exact_depth_and_pose_warp_64x192_from_4x_render() {
    warp_cases("256x768", (256, 768), (64, 192), 30, &AUGS[..2], 4, 0.55);
}

#[test]
fn exact_depth_and_pose_warp_192x704() {
    if std::env::var_os("PDCAST_PHOTO_FULL").is_none() {
        println!("192x704: set PDCAST_PHOTO_FULL=1 to run");
        return;
    }
    warp_cases("192x704", (192, 704), (192, 704), 16, &AUGS[..2], 2, 0.7);
}
