//! Self-supervised photometric loss (paper §IV "Training Loss": L_pe = λ_pr·L_pr + λ_sm·L_sm,
//! "the standard unsupervised methodology based on photometric error"), as Monodepth2 computes it:
//! nianticlabs/monodepth2 @ b676244 `layers.py` (`SSIM`, `BackprojectDepth`, `Project3D`) and
//! `trainer.py` (`generate_images_pred`, `compute_reprojection_loss`, `compute_losses`). As in
//! Monodepth2, the images compared are the un-jittered frames (`Batch::clean`, MD2's `color`), the
//! networks see the jittered ones (`color_aug`), and the smoothness images are antialiased resizes
//! of the target.
//!
//! Choices (docs/decoders.md): `grid_sample` with `padding_mode="border"` and
//! **align_corners=True**, which is what Monodepth2's `(W−1)`/`(H−1)` normalisation was written
//! for (PyTorch 0.4.1) and what CoDEPS passes explicitly; the automasking noise `randn·1e-5` is
//! drawn from torch's global generator, so it is reproducible under `tch::manual_seed`.
use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use super::smoothness::smoothness_grouped;

/// Monodepth2 `disp_to_depth`: `scaled = 1/max + (1/min − 1/max)·disp`, `depth = 1/scaled`.
/// Returns `(scaled_disp, depth)`, same shape as `disp`.
pub fn disp_to_depth(disp: &Tensor, min_depth: f64, max_depth: f64) -> (Tensor, Tensor) {
    let min_disp = 1.0 / max_depth;
    let max_disp = 1.0 / min_depth;
    let scaled = disp * (max_disp - min_disp) + min_disp;
    let depth = scaled.reciprocal();
    (scaled, depth)
}

/// SSIM constants C1 = 0.01², C2 = 0.03² (Monodepth2 `SSIM`).
const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;
/// Monodepth2's tie-breaking noise on the identity reprojection loss.
pub const AUTOMASK_NOISE_STD: f64 = 1e-5;

/// Settings of the photometric loss (`loss.photometric` in a config).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PhotometricConfig {
    /// weight of SSIM against L1 in the per-pixel error; Monodepth2 0.85
    pub ssim_weight: f64,
    /// compare with the unwarped sources too (auto-masking); Monodepth2 default on
    pub automask: bool,
    /// `grid_sample` align_corners; true (matches the (W−1) normalisation; CoDEPS)
    pub align_corners: bool,
    /// where T_{target→source} comes from: PoseNet (the paper, default) or, as a diagnostic,
    /// the dataset's exact camera poses (`cam_to_world`, synthetic and KITTI-360 trees)
    pub poses: PoseSource,
}

/// The relative poses of the photometric loss (`loss.photometric.poses`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// PoseNet's prediction (Monodepth2, the paper)
    #[default]
    Posenet,
    /// inv(C_s)·C_t from the batch's `cam_to_world`: metric, no pose network in the loop
    Exact,
}

impl Default for PhotometricConfig {
    fn default() -> Self {
        Self {
            ssim_weight: 0.85,
            automask: true,
            align_corners: true,
            poses: PoseSource::Posenet,
        }
    }
}

/// Monodepth2 `SSIM`: the per-pixel SSIM dissimilarity `clamp((1 − SSIM)/2, 0, 1)` over 3×3
/// windows (reflection padding 1, average pooling stride 1, C1 = 1e-4, C2 = 9e-4).
///
/// # Shapes
/// `x`, `y`: `[B, C, H, W]` → `[B, C, H, W]`
pub fn ssim(x: &Tensor, y: &Tensor) -> Tensor {
    ssim_against(x, &SsimTarget::new(y))
}

/// The statistics of SSIM's second image that do not depend on the first: its reflection-padded
/// copy, local mean and local variance. The photometric loss compares the same target with the
/// identity sources and with the warped sources of every scale, so it computes them once.
#[derive(Debug)]
pub struct SsimTarget {
    /// the image itself `[B, C, H, W]`
    image: Tensor,
    padded: Tensor,
    mu: Tensor,
    sigma: Tensor,
}

fn pool3(t: &Tensor) -> Tensor {
    t.avg_pool2d([3, 3], [1, 1], [0, 0], false, true, None)
}

impl SsimTarget {
    /// The same statistics for `n` copies of the image stacked on the batch dimension, without
    /// recomputing them.
    pub fn repeat(&self, n: i64) -> Self {
        let r = |t: &Tensor| t.repeat([n, 1, 1, 1]);
        Self {
            image: r(&self.image),
            padded: r(&self.padded),
            mu: r(&self.mu),
            sigma: r(&self.sigma),
        }
    }

    pub fn new(y: &Tensor) -> Self {
        let padded = y.reflection_pad2d([1, 1, 1, 1]);
        let mu = pool3(&padded);
        let sigma = pool3(&(&padded * &padded)) - &mu * &mu;
        Self {
            image: y.shallow_clone(),
            padded,
            mu,
            sigma,
        }
    }
}

/// [`ssim`] of `x` against a prepared second image.
pub fn ssim_against(x: &Tensor, y: &SsimTarget) -> Tensor {
    let x = x.reflection_pad2d([1, 1, 1, 1]);
    let mu_x = pool3(&x);
    let sigma_x = pool3(&(&x * &x)) - &mu_x * &mu_x;
    let sigma_xy = pool3(&(&x * &y.padded)) - &mu_x * &y.mu;
    let n = (&mu_x * &y.mu * 2.0 + C1) * (sigma_xy * 2.0 + C2);
    let d = (&mu_x * &mu_x + &y.mu * &y.mu + C1) * (sigma_x + &y.sigma + C2);
    ((-(n / d) + 1.0) / 2.0).clamp(0.0, 1.0)
}

/// Monodepth2 `compute_reprojection_loss`:
/// `pe = α·mean_c SSIM(pred, target) + (1 − α)·mean_c |target − pred|`, α = `ssim_weight`.
///
/// # Shapes
/// `pred`, `target`: `[B, 3, H, W]` → `[B, 1, H, W]`
pub fn reprojection_loss(pred: &Tensor, target: &Tensor, ssim_weight: f64) -> Tensor {
    reprojection_against(pred, &SsimTarget::new(target), ssim_weight)
}

/// [`reprojection_loss`] against a prepared target.
pub fn reprojection_against(pred: &Tensor, target: &SsimTarget, ssim_weight: f64) -> Tensor {
    let l1 = (&target.image - pred).abs().mean_dim(1, true, None);
    let s = ssim_against(pred, target).mean_dim(1, true, None);
    s * ssim_weight + l1 * (1.0 - ssim_weight)
}

/// Monodepth2 `BackprojectDepth`: lifts every pixel (x = column, y = row, row-major) to camera
/// space, `X = depth · K⁻¹[:3,:3]·(x, y, 1)ᵀ`, in homogeneous coordinates. The pixel grid is
/// computed here, not stored as a variable.
#[derive(Debug)]
pub struct BackprojectDepth {
    /// homogeneous pixel coordinates `[1, 3, H·W]`
    pix_coords: Tensor,
}

impl BackprojectDepth {
    pub fn new(height: i64, width: i64, device: Device) -> Self {
        let opts = (Kind::Float, device);
        // [H, W] each, x varies along the row
        let xs = Tensor::arange(width, opts)
            .view([1, width])
            .expand([height, width], true);
        let ys = Tensor::arange(height, opts)
            .view([height, 1])
            .expand([height, width], true);
        let ones = Tensor::ones([height, width], opts);
        // [3, H, W] -> [1, 3, H·W]
        let pix_coords = Tensor::stack(&[xs, ys, ones], 0).view([1, 3, height * width]);
        Self { pix_coords }
    }

    /// # Shapes
    /// `depth`: `[B, 1, H, W]`, `inv_k`: `[B, 4, 4]` → `[B, 4, H·W]`
    pub fn forward(&self, depth: &Tensor, inv_k: &Tensor) -> Tensor {
        let b = depth.size()[0];
        let rays = inv_k
            .narrow(1, 0, 3)
            .narrow(2, 0, 3)
            .matmul(&self.pix_coords); // [B, 3, HW]
        let cam = depth.view([b, 1, -1]) * rays;
        let ones = Tensor::ones([b, 1, cam.size()[2]], (cam.kind(), cam.device()));
        Tensor::cat(&[cam, ones], 1)
    }
}

/// Monodepth2 `Project3D`: projects camera points with `P = (K·T)[:3]`, divides by depth + 1e-7
/// and normalises to [−1, 1] by `2·(u/(W−1) − 0.5)`, `2·(v/(H−1) − 0.5)`.
#[derive(Debug)]
pub struct Project3D {
    height: i64,
    width: i64,
    eps: f64,
}

impl Project3D {
    pub fn new(height: i64, width: i64) -> Self {
        Self {
            height,
            width,
            eps: 1e-7,
        }
    }

    /// # Shapes
    /// `points`: `[B, 4, H·W]`, `k`, `t`: `[B, 4, 4]` → sampling grid `[B, H, W, 2]` (x, y)
    pub fn forward(&self, points: &Tensor, k: &Tensor, t: &Tensor) -> Tensor {
        let b = points.size()[0];
        let p = k.matmul(t).narrow(1, 0, 3); // [B, 3, 4]
        let cam = p.matmul(points); // [B, 3, HW]
        let pix = cam.narrow(1, 0, 2) / (cam.narrow(1, 2, 1) + self.eps);
        // [B, 2, HW] -> [B, 2, H, W] -> [B, H, W, 2]
        let pix = pix
            .view([b, 2, self.height, self.width])
            .permute([0, 2, 3, 1]);
        let scale = Tensor::from_slice(&[
            1.0 / (self.width - 1) as f32,
            1.0 / (self.height - 1) as f32,
        ])
        .to_device(pix.device())
        .to_kind(pix.kind());
        (pix * scale - 0.5) * 2.0
    }
}

/// Bilinear `grid_sample` with `padding_mode="border"` (Monodepth2 `generate_images_pred`).
///
/// # Shapes
/// `source`: `[B, C, H, W]`, `grid`: `[B, H, W, 2]` → `[B, C, H, W]`
pub fn warp(source: &Tensor, grid: &Tensor, align_corners: bool) -> Tensor {
    // interpolation 0 = bilinear, padding 1 = border
    source.grid_sampler(grid, 0, 1, align_corners)
}

/// Monodepth2's tie-breaking noise `randn·1e-5` for the identity losses, from torch's global
/// generator (deterministic after `tch::manual_seed`).
pub fn automask_noise(shape: &[i64], device: Device) -> Tensor {
    Tensor::randn(shape, (Kind::Float, device)) * AUTOMASK_NOISE_STD
}

/// The per-pixel minimum of Monodepth2 `compute_losses` over
/// `[identity + noise (S ch), reprojection (S ch)]` (in that channel order), averaged:
/// `L = mean_{B,H,W} min_c combined`. Without `identity` the minimum runs over the reprojection
/// losses only. Returns `(L, identity_selection)`: `[B, H, W]` true where a warped source won.
///
/// # Shapes
/// `reprojection`: `[B, S, H, W]`, `identity` (noise already added): `[B, S, H, W]` → `(0-d, [B, H, W])`
pub fn min_reprojection_loss(reprojection: &Tensor, identity: Option<&Tensor>) -> (Tensor, Tensor) {
    let (to_optimise, selection) = min_reprojection_map(reprojection, identity);
    (to_optimise.mean(None), selection)
}

/// The per-pixel minimum `[B, H, W]` of [`min_reprojection_loss`], before the mean, and the
/// identity selection.
pub fn min_reprojection_map(reprojection: &Tensor, identity: Option<&Tensor>) -> (Tensor, Tensor) {
    let s = reprojection.size()[1];
    let combined = match identity {
        Some(id) => Tensor::cat(&[id, reprojection], 1),
        None => reprojection.shallow_clone(),
    };
    let (to_optimise, idx) = combined.min_dim(1, false);
    let selection = if identity.is_some() {
        idx.ge(s)
    } else {
        idx.ge(0)
    };
    (to_optimise, selection)
}

/// Inputs of the multi-scale photometric loss for one target frame.
#[derive(Debug)]
pub struct PhotometricInputs<'a> {
    /// sigmoid disparities at their native scale s: `[B, 1, H/2^s, W/2^s]`, s = 0..S
    pub disps: &'a [Tensor],
    /// target frame `[B, 3, H, W]` (what the warped sources are compared with)
    pub target: &'a Tensor,
    /// target frame at scale s `[B, 3, H/2^s, W/2^s]` for the smoothness term, s = 0..S
    pub target_scaled: &'a [Tensor],
    /// source frames `[B, 3, H, W]`
    pub sources: &'a [Tensor],
    /// T_{target→source} for each source `[B, 4, 4]` (`PoseNet::predict_pose`)
    pub poses: &'a [Tensor],
    /// full-resolution intrinsics and their inverse `[B, 4, 4]`
    pub k: &'a Tensor,
    pub inv_k: &'a Tensor,
    /// disparity → depth range (`DepthDecoderConfig::min_depth`, `max_depth`)
    pub min_depth: f64,
    pub max_depth: f64,
}

/// The two self-supervised terms, each averaged over the scales.
#[derive(Debug)]
pub struct PhotometricLosses {
    /// `(1/S)·Σ_s mean(min reprojection at s)` (0-d)
    pub photo: Tensor,
    /// `(1/S)·Σ_s smooth_s / 2^s` (0-d); Monodepth2 multiplies it by 1e-3 (`LossWeights::smooth`)
    pub smooth: Tensor,
    /// per scale, where a warped source beat the identity (all true without auto-masking)
    pub identity_selection: Vec<Tensor>,
}

fn check_inputs(inp: &PhotometricInputs) -> Result<(i64, i64, i64)> {
    let (b, c, h, w) = inp.target.size4().context("photometric loss: target")?;
    ensure!(
        c == 3,
        "photometric loss: target has {c} channels, expected 3"
    );
    let ns = inp.disps.len();
    ensure!(
        ns > 0 && inp.target_scaled.len() == ns,
        "photometric loss: {ns} disparities but {} scaled targets",
        inp.target_scaled.len()
    );
    ensure!(
        !inp.sources.is_empty() && inp.sources.len() == inp.poses.len(),
        "photometric loss: {} sources but {} poses",
        inp.sources.len(),
        inp.poses.len()
    );
    for (i, src) in inp.sources.iter().enumerate() {
        ensure!(
            src.size() == inp.target.size(),
            "photometric loss: source {i} is {:?}, target {:?}",
            src.size(),
            inp.target.size()
        );
    }
    for (i, t) in inp.poses.iter().chain([inp.k, inp.inv_k]).enumerate() {
        ensure!(
            t.size() == [b, 4, 4],
            "photometric loss: matrix {i} is {:?}, expected [{b}, 4, 4]",
            t.size()
        );
    }
    for (s, (d, img)) in inp.disps.iter().zip(inp.target_scaled).enumerate() {
        let (db, dc, _, _) = d
            .size4()
            .with_context(|| format!("photometric loss: disparity {s}"))?;
        ensure!(
            db == b && dc == 1,
            "photometric loss: disparity {s} is {:?}",
            d.size()
        );
        ensure!(
            img.size4().is_ok(),
            "photometric loss: scaled target {s} is {:?}",
            img.size()
        );
    }
    Ok((b, h, w))
}

/// Monodepth2's multi-scale self-supervised loss for one target frame (`generate_images_pred` +
/// `compute_losses`, defaults: min-reprojection, auto-masking, `v1_multiscale` off):
///
/// for each scale s: upsample `disp_s` bilinearly (align_corners=False) to H×W, `depth =
/// disp_to_depth(·)`, warp every full-resolution source with `K`, `T`, and
/// `pe_s = mean min(identity_i + noise, reprojection_i)`; `smooth_s` = edge-aware smoothness of
/// the native `disp_s` against the target at scale s. `photo = mean_s pe_s`,
/// `smooth = mean_s smooth_s / 2^s`. `noise[s]` `[B, S, H, W]` replaces the random tie-breaking
/// noise when given.
pub fn multiscale_photometric_loss(
    inp: &PhotometricInputs,
    cfg: &PhotometricConfig,
    noise: Option<&[Tensor]>,
) -> Result<PhotometricLosses> {
    let mut out = multiscale_photometric_loss_grouped(inp, cfg, noise, 1)?;
    out.photo = out.photo.squeeze_dim(0);
    out.smooth = out.smooth.squeeze_dim(0);
    Ok(out)
}

/// [`multiscale_photometric_loss`] of `groups` independent problems stacked on the batch
/// dimension (group-major: rows `g·B'..(g+1)·B'` are group g, e.g. the horizons of a batch):
/// one warp, one SSIM and one minimum for all of them, and `photo` / `smooth` of shape
/// `[groups]`, each entry equal to the ungrouped loss of that group's rows. The sources of all
/// S source slots are warped in one `grid_sample` call.
pub fn multiscale_photometric_loss_grouped(
    inp: &PhotometricInputs,
    cfg: &PhotometricConfig,
    noise: Option<&[Tensor]>,
    groups: i64,
) -> Result<PhotometricLosses> {
    let (b, h, w) = check_inputs(inp)?;
    ensure!(
        groups > 0 && b % groups == 0,
        "photometric loss: batch {b} is not {groups} equal groups"
    );
    let ns = inp.disps.len();
    let s_count = inp.sources.len() as i64;
    if let Some(n) = noise {
        ensure!(
            n.len() == ns,
            "photometric loss: {} noise tensors for {ns} scales",
            n.len()
        );
    }
    let device = inp.target.device();
    let backproject = BackprojectDepth::new(h, w, device);
    let project = Project3D::new(h, w);
    // the S source slots side by side on the batch dimension: [S·B, ...], slot-major
    let sources = Tensor::cat(inp.sources, 0);
    let poses = Tensor::cat(inp.poses, 0);
    let k_rep = inp.k.repeat([s_count, 1, 1]);
    let target_rep = SsimTarget::new(inp.target).repeat(s_count);
    // [S·B, 1, H, W] -> [B, S, H, W]
    let per_slot = |pe: Tensor| pe.view([s_count, b, h, w]).transpose(0, 1);
    // identity losses do not depend on the scale (sources and target are full resolution)
    let identity = cfg
        .automask
        .then(|| per_slot(reprojection_against(&sources, &target_rep, cfg.ssim_weight)));
    let group_mean = |x: &Tensor| x.reshape([groups, -1]).mean_dim(1, false, None);
    let (mut photo, mut smooth, mut selection) = (Vec::new(), Vec::new(), Vec::new());
    for (s, disp) in inp.disps.iter().enumerate() {
        // [B, 1, h_s, w_s] -> [B, 1, H, W]
        let disp_full = disp.upsample_bilinear2d([h, w], false, None, None);
        let (_, depth) = disp_to_depth(&disp_full, inp.min_depth, inp.max_depth);
        let cam = backproject
            .forward(&depth, inp.inv_k)
            .repeat([s_count, 1, 1]);
        let grid = project.forward(&cam, &k_rep, &poses);
        // a non-finite grid (bad intrinsics or poses, a diverged depth or pose) would crash
        // libtorch's grid_sampler backward; stop with an error instead
        ensure!(
            bool::try_from(grid.isfinite().all()).unwrap_or(false),
            "photometric loss: the warp grid at scale {s} is not finite (check the \
             intrinsics and poses of the data, or the run diverged)"
        );
        let warped = warp(&sources, &grid, cfg.align_corners);
        let reproj = per_slot(reprojection_against(&warped, &target_rep, cfg.ssim_weight));
        let id = identity.as_ref().map(|id| match noise {
            Some(n) => id + &n[s],
            None => id + automask_noise(&[b, s_count, h, w], device),
        });
        let (per_pixel, sel) = min_reprojection_map(&reproj, id.as_ref());
        photo.push(group_mean(&per_pixel));
        selection.push(sel);
        let sm = smoothness_grouped(disp, &inp.target_scaled[s], groups)
            .with_context(|| format!("photometric loss: smoothness at scale {s}"))?;
        smooth.push(sm / 2f64.powi(s as i32));
    }
    Ok(PhotometricLosses {
        photo: Tensor::stack(&photo, 0).mean_dim(0, false, None),
        smooth: Tensor::stack(&smooth, 0).mean_dim(0, false, None),
        identity_selection: selection,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ssim_of_identical_images_is_zero() {
        let x = Tensor::rand([1, 3, 6, 7], (Kind::Float, Device::Cpu));
        assert!(ssim(&x, &x).abs().max().double_value(&[]) < 1e-6);
        assert!(
            reprojection_loss(&x, &x, 0.85)
                .abs()
                .max()
                .double_value(&[])
                < 1e-6
        );
    }

    #[test]
    fn identity_pose_and_grid_reproduce_the_source() {
        let (h, w) = (6, 8);
        let k = Tensor::from_slice(&[
            4f32, 0., 3.5, 0., 0., 4., 2.5, 0., 0., 0., 1., 0., 0., 0., 0., 1.,
        ])
        .view([1, 4, 4]);
        let inv_k = k.inverse();
        let depth = Tensor::rand([1, 1, h, w], (Kind::Float, Device::Cpu)) + 1.0;
        let cam = BackprojectDepth::new(h, w, Device::Cpu).forward(&depth, &inv_k);
        let grid = Project3D::new(h, w).forward(
            &cam,
            &k,
            &Tensor::eye(4, (Kind::Float, Device::Cpu)).unsqueeze(0),
        );
        let src = Tensor::rand([1, 3, h, w], (Kind::Float, Device::Cpu));
        let warped = warp(&src, &grid, true);
        assert!(warped.allclose(&src, 1e-4, 1e-4, false));
    }

    #[test]
    fn noise_is_deterministic_under_the_torch_seed() {
        tch::manual_seed(7);
        let a = automask_noise(&[2, 2, 3, 3], Device::Cpu);
        tch::manual_seed(7);
        let b = automask_noise(&[2, 2, 3, 3], Device::Cpu);
        assert!(a.equal(&b));
    }
}
