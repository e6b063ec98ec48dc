//! Helpers shared by the photometric tests (`photometric_geometry`, `photometric_wrong_geometry`,
//! `photometric_training_path`, `photometric_landscape`): synthetic KITTI-360 trees and their
//! exact depth sidecar, the training role's augmentation variants, one batch's exact geometry per
//! horizon (`Horizon`), plain f64 matrix / projection / bilinear helpers written independently of
//! pdcast's loss code, and pdcast's reprojection terms summed per variant (`Acc`).
#![allow(dead_code)]
// each test file uses a different subset
// index loops over (sample, source, row, column) read more plainly than iterator chains here
#![allow(clippy::needless_range_loop)]

use pdcast::data::augment::{resize_nearest, Crop};
use pdcast::data::batch::{collate, Batch};
use pdcast::data::config::{ColorJitterConfig, DataConfig, DatasetKind};
use pdcast::data::io::read_gray16;
use pdcast::data::labels::LabelSet;
use pdcast::data::loader::{Loader, LoaderState};
use pdcast::data::pipeline::{build_shared, loader_options, Role};
use pdcast::data::sample::Sample;
use pdcast::loss::photometric::{
    multiscale_photometric_loss, reprojection_loss, warp, BackprojectDepth, PhotometricConfig,
    PhotometricInputs, PhotometricLosses, Project3D,
};
use pdcast::model::depth_decoder::disp_to_depth;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

pub const MIN_DEPTH: f64 = 0.1;
pub const MAX_DEPTH: f64 = 100.0;

// ---------------------------------------------------------------------------------------------
// plain f64 geometry

pub type M4 = [[f64; 4]; 4];

pub fn m4(v: &[f64]) -> M4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..16 {
        m[i / 4][i % 4] = v[i];
    }
    m
}

pub fn mul(a: &M4, b: &M4) -> M4 {
    let mut o = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            o[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    o
}

/// Inverse of [R t; 0 1] with R orthogonal (a proper rotation, or a mirrored one).
pub fn inv_rigid(m: &M4) -> M4 {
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

pub fn apply(m: &M4, p: [f64; 3]) -> [f64; 3] {
    let mut o = [0.0; 3];
    for (i, v) in o.iter_mut().enumerate() {
        *v = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    }
    o
}

/// |t| of [R t; 0 1] (metres).
pub fn translation_norm(t: &M4) -> f64 {
    (t[0][3].powi(2) + t[1][3].powi(2) + t[2][3].powi(2)).sqrt()
}

pub const MIRROR: M4 = [
    [-1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

pub const IDENTITY: M4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// Sigmoid disparity that `disp_to_depth(·, 0.1, 100)` maps to `depth` (sky / beyond 100 m → 0,
/// i.e. 100 m; nearer than 0.1 m → 1).
pub fn depth_to_disp(d: f64) -> f64 {
    if d <= 0.0 {
        return 0.0;
    }
    let (lo, hi) = (1.0 / MAX_DEPTH, 1.0 / MIN_DEPTH);
    ((1.0 / d - lo) / (hi - lo)).clamp(0.0, 1.0)
}

pub fn disp_depth(disp: f64) -> f64 {
    1.0 / (disp * (1.0 / MIN_DEPTH - 1.0 / MAX_DEPTH) + 1.0 / MAX_DEPTH)
}

/// Plain bilinear sampling of a CHW f32 image at continuous pixel (u, v) with border clamping
/// (grid_sample bilinear, padding border, align_corners=True).
pub fn bilinear(img: &[f32], h: usize, w: usize, c: usize, u: f64, v: f64) -> f64 {
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let p = |y: usize, x: usize| img[c * h * w + y * w + x] as f64;
    (1.0 - fy) * ((1.0 - fx) * p(y0, x0) + fx * p(y0, x1))
        + fy * ((1.0 - fx) * p(y1, x0) + fx * p(y1, x1))
}

pub fn to_vec(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(&t.to_kind(Kind::Float).contiguous().view([-1])).unwrap()
}

pub fn mats_tensor(ms: &[M4]) -> Tensor {
    let v: Vec<f32> = ms
        .iter()
        .flat_map(|m| m.iter().flatten().map(|&x| x as f32))
        .collect();
    Tensor::from_slice(&v).view([ms.len() as i64, 4, 4])
}

/// One `[B, 4, 4]` pose tensor per source from per-source, per-sample matrices.
pub fn poses_tensor(ms: &[Vec<M4>]) -> Vec<Tensor> {
    ms.iter().map(|v| mats_tensor(v)).collect()
}

/// The value at quantile `p` of sorted `v`.
pub fn quantile<T: Copy>(v: &[T], p: f64) -> T {
    v[((v.len() - 1) as f64 * p) as usize]
}

// ---------------------------------------------------------------------------------------------
// trees, augmentation variants and the batches read from them

/// Generate a synthetic KITTI-360 tree (one sequence: frames 0..80 % train).
pub fn gen_tree(name: &str, (h, w): (usize, usize), frames: usize, seed: u64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pdcast_photo_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let t0 = std::time::Instant::now();
    let out = crate::common::pdcast(&[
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
        &seed.to_string(),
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
pub struct Aug {
    pub name: &'static str,
    pub crop_scale: [f64; 2],
    pub crop_resize: bool,
    pub flip_prob: f64,
    pub jitter: bool,
}

pub const AUGS: [Aug; 3] = [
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

pub fn data_cfg(root: &Path, (h, w): (usize, usize), a: &Aug) -> DataConfig {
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

/// A tree the photometric tests read: rendered at `native` (`frames` frames, seed 5), fed at
/// `feed`, each of `augs` over `batches` batches of 2.
pub struct TreeSpec {
    pub name: &'static str,
    pub native: (usize, usize),
    pub feed: (usize, usize),
    pub frames: usize,
    pub augs: &'static [Aug],
    pub batches: usize,
}

/// Rendered at 64×192.
pub const RENDERED_64X192: TreeSpec = TreeSpec {
    name: "64x192",
    native: (64, 192),
    feed: (64, 192),
    frames: 30,
    augs: &AUGS,
    batches: 8,
};

/// The same scene rendered at 4× and resized to 64×192 by the reader (antialiased images, the
/// intrinsics through the pixel-centre rule).
pub const FROM_4X_256X768: TreeSpec = TreeSpec {
    name: "256x768",
    native: (256, 768),
    feed: (64, 192),
    frames: 30,
    augs: &[AUGS[0], AUGS[1]],
    batches: 4,
};

/// The paper's 192×704 (only with `PDCAST_PHOTO_FULL=1`, see `full_requested`).
pub const FULL_192X704: TreeSpec = TreeSpec {
    name: "192x704",
    native: (192, 704),
    feed: (192, 704),
    frames: 16,
    augs: &[AUGS[0], AUGS[1]],
    batches: 2,
};

/// Whether `PDCAST_PHOTO_FULL` asks for the 192×704 tree (says how to when not).
pub fn full_requested() -> bool {
    let on = std::env::var_os("PDCAST_PHOTO_FULL").is_some();
    if !on {
        println!("192x704: set PDCAST_PHOTO_FULL=1 to run");
    }
    on
}

/// A generated tree (removed by `remove`; left behind when a test fails, for a look).
pub struct Tree {
    pub root: PathBuf,
    pub spec: &'static TreeSpec,
}

impl TreeSpec {
    /// Generate the tree (libtorch single-threaded, as the timings assume).
    pub fn generate(&'static self) -> Tree {
        tch::set_num_threads(1);
        Tree {
            root: gen_tree(self.name, self.native, self.frames, 5),
            spec: self,
        }
    }
}

impl Tree {
    /// One case per augmentation variant of the spec.
    pub fn cases(&self) -> impl Iterator<Item = Case<'_>> {
        self.spec.augs.iter().map(|aug| Case {
            root: &self.root,
            native: self.spec.native,
            feed: self.spec.feed,
            aug,
            batches: self.spec.batches,
        })
    }

    pub fn remove(self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// One tree read with one augmentation variant.
pub struct Case<'a> {
    pub root: &'a Path,
    pub native: (usize, usize),
    pub feed: (usize, usize),
    pub aug: &'a Aug,
    pub batches: usize,
}

/// One collated batch, its samples and its sizes (batch, frames, height, width).
pub struct Step {
    pub samples: Vec<Sample>,
    pub batch: Batch,
    pub b: usize,
    pub f: usize,
    pub h: usize,
    pub w: usize,
}

/// `kitti360/<seq>/<t>` → (seq, t).
pub fn seq_anchor(name: &str) -> (String, i64) {
    let mut p = name.split('/').skip(1);
    let seq = p.next().unwrap().to_string();
    (seq, p.next().unwrap().parse().unwrap())
}

/// The camera-to-world matrix of frame `fi` of sample `s` (as the batch carries it).
pub fn c2w(s: &Sample, fi: usize) -> M4 {
    m4(&s.cam_to_world.as_ref().unwrap()[fi])
}

impl Case<'_> {
    pub fn title(&self) -> String {
        let ((nh, nw), (fh, fw)) = (self.native, self.feed);
        format!("rendered {nh}x{nw}, fed {fh}x{fw}, {}", self.aug.name)
    }

    /// Whether sample `s` kept the whole image (no crop).
    pub fn is_full(&self, s: &Sample) -> bool {
        s.crop
            == Crop {
                y0: 0,
                x0: 0,
                h: self.feed.0,
                w: self.feed.1,
            }
    }

    /// Whether sample `s` was cropped and zoomed back to the feed size.
    pub fn zoomed(&self, s: &Sample) -> bool {
        self.aug.crop_resize && !self.is_full(s)
    }

    /// The first `batches` batches of the training role (loader seed 11).
    pub fn for_each_batch(&self, mut f: impl FnMut(&Step)) {
        let cfg = data_cfg(self.root, self.feed, self.aug);
        let ds = build_shared(&cfg, Role::Train).unwrap();
        let loader = Loader::new(ds, loader_options(&cfg, Role::Train, 11));
        for got in loader.epoch(LoaderState::default()).take(self.batches) {
            let samples = got.unwrap();
            let batch = collate(&samples, Device::Cpu).unwrap();
            let s = batch.frames.size();
            let (b, f_, h, w) = (s[0] as usize, s[1] as usize, s[3] as usize, s[4] as usize);
            f(&Step {
                samples,
                batch,
                b,
                f: f_,
                h,
                w,
            });
        }
    }

    /// The tree's exact depth of `frame`, cut / zoomed / flipped like sample `s` (metres,
    /// 0 = sky). A tree rendered larger than the feed size is resized nearest first (as the
    /// reader resizes labels).
    pub fn exact_depth(&self, seq: &str, frame: i64, s: &Sample) -> Vec<f32> {
        let (native, feed) = (self.native, self.feed);
        let p = self.root.join(format!(
            "synthetic_exact_depth/{seq}/image_00/{frame:010}.png"
        ));
        let png = read_gray16(&p).unwrap();
        assert_eq!((png.height, png.width), native, "{}", p.display());
        let full: Vec<f32> = resize_nearest(&png.data, native, feed)
            .iter()
            .map(|&v| v as f32 / 256.0)
            .collect();
        let c = s.crop;
        let is_full = self.is_full(s);
        let mut d = if is_full {
            full
        } else {
            c.apply(&full, feed.1, 1)
        };
        if self.zoomed(s) {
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

    /// The exact geometry of horizon target `k` of `step`.
    pub fn horizon(&self, step: &Step, k: usize) -> Horizon {
        let (batch, (b, h, w)) = (&step.batch, (step.b, step.h, step.w));
        let tg = &batch.targets[k];
        let to = batch.frame_offsets[tg.frame as usize];
        let so: Vec<i64> = tg
            .sources
            .iter()
            .map(|&i| batch.frame_offsets[i as usize])
            .collect();
        let mut disp_v = Vec::with_capacity(b * h * w);
        let (mut depth, mut src_depth) = (Vec::new(), Vec::new());
        for s in &step.samples {
            let (seq, anchor) = seq_anchor(&s.name);
            let d = self.exact_depth(&seq, anchor + to, s);
            disp_v.extend(d.iter().map(|&v| depth_to_disp(v as f64) as f32));
            src_depth.push(
                so.iter()
                    .map(|o| self.exact_depth(&seq, anchor + o, s))
                    .collect(),
            );
            depth.push(d);
        }
        let disp = Tensor::from_slice(&disp_v).view([b as i64, 1, h as i64, w as i64]);
        // exact poses T_{target->source} = inv(C_s) C_t, per source: [B] matrices
        let exact = tg
            .sources
            .iter()
            .map(|&si| {
                (0..b)
                    .map(|j| {
                        let s = &step.samples[j];
                        mul(&inv_rigid(&c2w(s, si as usize)), &c2w(s, tg.frame as usize))
                    })
                    .collect()
            })
            .collect();
        Horizon {
            k,
            to,
            so,
            depth,
            src_depth,
            disp_v,
            disp,
            exact,
        }
    }
}

/// The exact geometry of one horizon target of a batch.
pub struct Horizon {
    /// index into `batch.targets`
    pub k: usize,
    /// frame offset of the target, and of each source
    pub to: i64,
    pub so: Vec<i64>,
    /// exact depth of the target per sample, and of each source per sample (metres, 0 = sky)
    pub depth: Vec<Vec<f32>>,
    pub src_depth: Vec<Vec<Vec<f32>>>,
    /// the sigmoid disparity of the exact depth, flat and `[B, 1, H, W]`
    pub disp_v: Vec<f32>,
    pub disp: Tensor,
    /// T_{target->source} per source, per sample
    pub exact: Vec<Vec<M4>>,
}

// ---------------------------------------------------------------------------------------------
// geometric consistency (plain f64)

/// Geometric consistency sums (plain f64): non-sky target pixels that project into the source.
#[derive(Default, Clone, Copy)]
pub struct Geo {
    pub n: f64,
    pub inside: f64,
    pub consistent: f64,
}

impl Geo {
    pub fn consistent_share(&self) -> f64 {
        self.consistent / self.inside
    }

    pub fn print(&self, name: &str) {
        println!(
            "geometry {:<40} in view {:>5.1} % of non-sky target pixels, depth-consistent {:>5.1} % of those in view",
            name,
            100.0 * self.inside / self.n,
            100.0 * self.consistent / self.inside
        );
    }
}

/// Fraction of target pixels (exact depth > 0) that land in the source at the exact depth of
/// one of the four surrounding source pixels, within 3 % + 5 cm.
pub fn geo_check(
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

/// `geo_check` of every (sample, source) of a horizon with the poses `ms` (per source, per sample).
pub fn geo_horizon(step: &Step, hz: &Horizon, ms: &[Vec<M4>], g: &mut Geo) {
    for j in 0..step.b {
        for si in 0..ms.len() {
            geo_check(
                &hz.depth[j],
                &hz.src_depth[j][si],
                (step.h, step.w),
                step.samples[j].intrinsics,
                &ms[si][j],
                g,
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// pdcast's reprojection terms

/// The disparity at the decoder's 4 scales (area-downsampled), as `HorizonOutputs::disp`.
pub fn four_scales(disp: &Tensor) -> Vec<Tensor> {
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

/// Per-variant sums over every (sample, horizon, source) pixel.
#[derive(Default, Clone)]
pub struct Acc {
    pub n: f64,
    pub l1_warp: f64,
    pub l1_id: f64,
    /// pixels whose warp lands inside the source image
    pub n_in: f64,
    pub l1_warp_in: f64,
    pub l1_id_in: f64,
    pub pe_warp: f64,
    pub pe_id: f64,
    /// per target pixel (min over sources): count, min-warp, min-identity, warp beat identity
    pub n_min: f64,
    pub min_warp: f64,
    pub min_id: f64,
    pub warp_wins: f64,
    /// multiscale_photometric_loss (photo, smooth, selection at scale 0) summed per horizon call
    pub calls: f64,
    pub photo: f64,
    pub smooth: f64,
    pub sel0: f64,
}

impl Acc {
    pub fn ratio(&self) -> f64 {
        self.l1_warp / self.l1_id
    }
    pub fn ratio_in(&self) -> f64 {
        self.l1_warp_in / self.l1_id_in
    }
}

/// What one horizon is warped with: a disparity `[B, 1, H, W]`, one `[B, 4, 4]` pose per
/// source, and K / inv_K `[B, 4, 4]`.
pub struct Warp<'a> {
    pub disp: &'a Tensor,
    pub poses: Vec<Tensor>,
    pub k: &'a Tensor,
    pub inv_k: &'a Tensor,
}

/// Per target pixel `[B, H, W]`: whether the min-over-sources warped pe beats the identity's,
/// the flow to the first source (pixels), and the two minima.
pub struct PixelTerms {
    pub wins: Tensor,
    pub flow: Tensor,
    pub min_w: Tensor,
    pub min_i: Tensor,
}

/// pdcast's reprojection (`BackprojectDepth` → `Project3D` → `warp` → `reprojection_loss`) of
/// horizon `k` with `wp`; the L1 / pe sums go to `acc`.
pub fn reprojection_terms(batch: &Batch, k: usize, wp: &Warp, acc: &mut Acc) -> PixelTerms {
    let (b, _, h, w) = wp.disp.size4().unwrap();
    let target = batch.target_image(k);
    let sources = batch.source_images(k).unbind(1);
    let (_, depth) = disp_to_depth(wp.disp, MIN_DEPTH, MAX_DEPTH);
    let cam = BackprojectDepth::new(h, w, Device::Cpu).forward(&depth, wp.inv_k);
    let project = Project3D::new(h, w);
    let (mut pe_w, mut pe_i, mut flow) = (Vec::new(), Vec::new(), None);
    for (src, t) in sources.iter().zip(&wp.poses) {
        let grid = project.forward(&cam, wp.k, t);
        if flow.is_none() {
            // |grid − pixel| in pixels, [B, H, W]
            let id = Project3D::new(h, w).forward(
                &cam,
                wp.k,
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
        let sum = |t: &Tensor| t.sum(Kind::Double).double_value(&[]);
        acc.n += (b * h * w) as f64;
        acc.l1_warp += sum(&l1w);
        acc.l1_id += sum(&l1i);
        acc.n_in += sum(&inside);
        acc.l1_warp_in += sum(&(&l1w * &inside));
        acc.l1_id_in += sum(&(&l1i * &inside));
        let pw = reprojection_loss(&warped, &target, 0.85);
        let pi = reprojection_loss(src, &target, 0.85);
        acc.pe_warp += sum(&pw);
        acc.pe_id += sum(&pi);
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
    PixelTerms {
        wins,
        flow: flow.unwrap(),
        min_w,
        min_i,
    }
}

/// `multiscale_photometric_loss` of horizon `k` as `ForecastTask::losses` calls it (4 scales:
/// area-downsampled disparities, the target resized to each), with `noise` for the automask
/// tie-break (`None`: drawn from libtorch's generator).
pub fn multiscale_photo(
    batch: &Batch,
    k: usize,
    disps: &[Tensor],
    poses: &[Tensor],
    (kk, inv_k): (&Tensor, &Tensor),
    noise: Option<&[Tensor]>,
) -> PhotometricLosses {
    let target = batch.target_image(k);
    let sources = batch.source_images(k).unbind(1);
    let scaled: Vec<Tensor> = disps
        .iter()
        .map(|d| {
            let s = d.size();
            target.internal_upsample_bilinear2d_aa([s[2], s[3]], false, None, None)
        })
        .collect();
    let inp = PhotometricInputs {
        disps,
        target: &target,
        target_scaled: &scaled,
        sources: &sources,
        poses,
        k: kk,
        inv_k,
        min_depth: MIN_DEPTH,
        max_depth: MAX_DEPTH,
    };
    multiscale_photometric_loss(&inp, &PhotometricConfig::default(), noise).unwrap()
}

/// `multiscale_photo` of horizon `k` with `wp` (libtorch's noise); photo, smoothness and the
/// scale-0 identity selection go to `acc`.
pub fn multiscale_terms(batch: &Batch, k: usize, wp: &Warp, acc: &mut Acc) {
    let disps = four_scales(wp.disp);
    let pl = multiscale_photo(batch, k, &disps, &wp.poses, (wp.k, wp.inv_k), None);
    acc.calls += 1.0;
    acc.photo += pl.photo.double_value(&[]);
    acc.smooth += pl.smooth.double_value(&[]);
    acc.sel0 += pl.identity_selection[0]
        .to_kind(Kind::Float)
        .mean(Kind::Float)
        .double_value(&[]);
}
