//! Depth metrics as Monodepth2 `compute_errors` (nianticlabs/monodepth2 `evaluate_depth.py`,
//! b676244; definitions: docs/metrics.md, "Depth metrics").
//!
//! Per image, over the pixels with GT depth in [min_depth, max_depth] (a closed range;
//! Monodepth2 writes strict inequalities, see docs/metrics.md): optional median scaling
//! `p *= median(g) / median(p)` (numpy median: the mean of the two middle values), prediction
//! clamped to [min_depth, max_depth], then abs_rel, sq_rel, rmse, rmse_log, a1..a3
//! (`max(g/p, p/g) < 1.25^k`, strict). [`DepthAccumulator`] sums the per-image values and
//! [`DepthAccumulator::compute`] averages them over images (not over pixels). Images without a
//! valid pixel are skipped and not counted. Everything is computed in f64.
use anyhow::{ensure, Result};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

/// Depth evaluation protocol.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthConfig {
    /// metres; Monodepth2 MIN_DEPTH 1e-3
    pub min_depth: f64,
    /// metres; Monodepth2 MAX_DEPTH 80
    pub max_depth: f64,
    /// per-image median scaling (monocular self-supervised protocol)
    pub median_scaling: bool,
    /// keep only the Garg/Eigen crop (Monodepth2 `evaluate_depth.py`: rows
    /// [⌊0.40810811·H⌋, ⌊0.99189189·H⌋), columns [⌊0.03594771·W⌋, ⌊0.96405229·W⌋))
    #[serde(default)]
    pub garg_crop: bool,
}

impl Default for DepthConfig {
    fn default() -> Self {
        Self {
            min_depth: 1e-3,
            max_depth: 80.0,
            median_scaling: false,
            garg_crop: false,
        }
    }
}

impl DepthConfig {
    /// How a run's depth is scored by default (`eval --median-scaling auto`, validation, the
    /// pictures): per-image median scaling unless the run has a supervised depth term, i.e. for
    /// self-supervised depth (the Monodepth2 monocular protocol); the other fields default.
    pub fn for_run(cfg: &crate::config::Config) -> Self {
        Self {
            median_scaling: !cfg.loss.weights.supervised_depth_on(),
            ..Default::default()
        }
    }
}

/// The Garg crop of an H×W image: (row range, column range), Monodepth2's int casts.
pub fn garg_crop((h, w): (i64, i64)) -> (std::ops::Range<i64>, std::ops::Range<i64>) {
    let at = |f: f64, n: i64| (f * n as f64) as i64;
    (
        at(0.408_108_11, h)..at(0.991_891_89, h),
        at(0.035_947_71, w)..at(0.964_052_29, w),
    )
}

/// The seven Monodepth2 errors (a1..a3 as fractions).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct DepthErrors {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
}

impl DepthErrors {
    fn to_array(self) -> [f64; 7] {
        [
            self.abs_rel,
            self.sq_rel,
            self.rmse,
            self.rmse_log,
            self.a1,
            self.a2,
            self.a3,
        ]
    }
    fn from_array(a: [f64; 7]) -> Self {
        Self {
            abs_rel: a[0],
            sq_rel: a[1],
            rmse: a[2],
            rmse_log: a[3],
            a1: a[4],
            a2: a[5],
            a3: a[6],
        }
    }
}

/// numpy's median of a 1-D tensor (mean of the two middle values for an even count).
pub fn np_median(x: &Tensor) -> f64 {
    let n = x.numel() as i64;
    let (s, _) = x.sort(0, false);
    if n % 2 == 1 {
        s.double_value(&[n / 2])
    } else {
        0.5 * (s.double_value(&[n / 2 - 1]) + s.double_value(&[n / 2]))
    }
}

/// Per-image median-scaled prediction: `pred * median(g)/median(p)` over the valid pixels of
/// each image (factor 1 where an image has no valid pixel or a zero median prediction).
///
/// # Shapes
/// `gt`, `pred` `[B, 1, H, W]` or `[B, H, W]` metres -> `pred`'s shape, f64.
pub fn median_scaled(gt: &Tensor, pred: &Tensor, cfg: &DepthConfig) -> Tensor {
    let b = gt.size()[0];
    let g = gt.to_kind(Kind::Double);
    let p = pred.to_kind(Kind::Double);
    let ratios: Vec<f64> = (0..b)
        .map(|i| {
            let (gi, pi) = (g.get(i), p.get(i));
            let m = valid_mask(&gi, cfg);
            let gv = gi.masked_select(&m);
            if gv.numel() == 0 {
                return 1.0;
            }
            let mp = np_median(&pi.masked_select(&m));
            if mp > 0.0 {
                np_median(&gv) / mp
            } else {
                1.0
            }
        })
        .collect();
    let mut shape = vec![b];
    shape.extend(std::iter::repeat_n(1, p.dim() - 1));
    &p * Tensor::from_slice(&ratios)
        .view(shape.as_slice())
        .to_device(p.device())
}

fn valid_mask(g: &Tensor, cfg: &DepthConfig) -> Tensor {
    let m = g.ge(cfg.min_depth).logical_and(&g.le(cfg.max_depth));
    if !cfg.garg_crop || g.dim() < 2 {
        return m;
    }
    let sz = g.size();
    let (h, w) = (sz[sz.len() - 2], sz[sz.len() - 1]);
    let (rows, cols) = garg_crop((h, w));
    let crop = Tensor::zeros([h, w], (Kind::Bool, g.device()));
    let _ = crop
        .narrow(0, rows.start, rows.end - rows.start)
        .narrow(1, cols.start, cols.end - cols.start)
        .fill_(1);
    m.logical_and(&crop)
}

/// Errors of one image, None without valid pixels. `gt`, `pred` any equal shape, metres.
pub fn image_errors(gt: &Tensor, pred: &Tensor, cfg: &DepthConfig) -> Option<DepthErrors> {
    let g = gt.to_kind(Kind::Double);
    let m = valid_mask(&g, cfg);
    let g = g.masked_select(&m);
    if g.numel() == 0 {
        return None;
    }
    let p = pred
        .to_kind(Kind::Double)
        .masked_select(&m)
        .clamp(cfg.min_depth, cfg.max_depth);
    let n = g.numel() as f64;
    let thresh = (&g / &p).maximum(&(&p / &g));
    let frac = |t: f64| thresh.lt(t).sum(Kind::Int64).int64_value(&[]) as f64 / n;
    let d = &g - &p;
    let sq = &d * &d;
    let lg = g.log() - p.log();
    Some(DepthErrors {
        abs_rel: (d.abs() / &g).mean(Kind::Double).double_value(&[]),
        sq_rel: (&sq / &g).mean(Kind::Double).double_value(&[]),
        rmse: sq.mean(Kind::Double).sqrt().double_value(&[]),
        rmse_log: (&lg * &lg).mean(Kind::Double).sqrt().double_value(&[]),
        a1: frac(1.25),
        a2: frac(1.25f64.powi(2)),
        a3: frac(1.25f64.powi(3)),
    })
}

/// Sums of per-image errors and the number of images that had valid pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthAccumulator {
    pub cfg: DepthConfig,
    sums: [f64; 7],
    pub images: u64,
}

impl DepthAccumulator {
    pub fn new(cfg: DepthConfig) -> Self {
        Self {
            cfg,
            sums: [0.0; 7],
            images: 0,
        }
    }

    /// Add a batch: `gt`, `pred` `[B, 1, H, W]` or `[B, H, W]` metres (0 = no GT). Applies the
    /// configured median scaling.
    pub fn update(&mut self, gt: &Tensor, pred: &Tensor) -> Result<()> {
        let pred = if self.cfg.median_scaling {
            median_scaled(gt, pred, &self.cfg)
        } else {
            pred.shallow_clone()
        };
        self.update_scaled(gt, &pred)
    }

    /// Add a batch whose prediction is already scaled (no median scaling here).
    pub fn update_scaled(&mut self, gt: &Tensor, pred: &Tensor) -> Result<()> {
        ensure!(
            gt.size() == pred.size(),
            "depth maps differ in shape: gt {:?} vs prediction {:?}",
            gt.size(),
            pred.size()
        );
        ensure!(
            gt.dim() >= 3,
            "depth maps must be [B, (1,) H, W], got {:?}",
            gt.size()
        );
        for i in 0..gt.size()[0] {
            self.add_image(image_errors(
                &gt.get(i),
                &pred.get(i).to_device(gt.device()),
                &self.cfg,
            ));
        }
        Ok(())
    }

    /// Add the errors of one image (None: it had no valid pixel and is not counted).
    pub fn add_image(&mut self, e: Option<DepthErrors>) {
        if let Some(e) = e {
            for (s, v) in self.sums.iter_mut().zip(e.to_array()) {
                *s += v;
            }
            self.images += 1;
        }
    }

    /// Sum another accumulator (same protocol) into this one.
    pub fn merge(&mut self, o: &DepthAccumulator) {
        for (s, v) in self.sums.iter_mut().zip(o.sums) {
            *s += v;
        }
        self.images += o.images;
    }

    /// Mean over images; None if no image had valid depth.
    pub fn compute(&self) -> Option<DepthErrors> {
        (self.images > 0)
            .then(|| DepthErrors::from_array(self.sums.map(|s| s / self.images as f64)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_errors_and_mean_over_images() {
        // image 0: g = [2, 4], p = [2, 5] (+ one invalid pixel g = 0 and one beyond max)
        let gt =
            Tensor::from_slice(&[2.0f64, 4.0, 0.0, 90.0, 1.0, 1.0, 1.0, 1.0]).view([2, 1, 1, 4]);
        let pred =
            Tensor::from_slice(&[2.0f64, 5.0, 7.0, 7.0, 1.0, 1.0, 1.0, 2.0]).view([2, 1, 1, 4]);
        let mut acc = DepthAccumulator::new(DepthConfig::default());
        acc.update(&gt, &pred).unwrap();
        assert_eq!(acc.images, 2);
        let e0 = image_errors(&gt.get(0), &pred.get(0), &DepthConfig::default()).unwrap();
        assert!((e0.abs_rel - 0.125).abs() < 1e-12);
        assert!((e0.sq_rel - 0.125).abs() < 1e-12);
        assert!((e0.rmse - 0.5f64.sqrt()).abs() < 1e-12);
        // 5/4 = 1.25 is not < 1.25 (strict): a1 = 1/2, a2 = 1
        assert!(
            (e0.a1 - 0.5).abs() < 1e-12 && (e0.a2 - 1.0).abs() < 1e-12,
            "{e0:?}"
        );
        let e1 = image_errors(&gt.get(1), &pred.get(1), &DepthConfig::default()).unwrap();
        assert!((e1.a1 - 0.75).abs() < 1e-12 && (e1.abs_rel - 0.25).abs() < 1e-12);
        let m = acc.compute().unwrap();
        assert!((m.abs_rel - (0.125 + 0.25) / 2.0).abs() < 1e-12);
        // no valid pixel anywhere: nothing counted
        let mut empty = DepthAccumulator::new(DepthConfig::default());
        empty
            .update(
                &Tensor::zeros([1, 1, 2, 2], (Kind::Double, tch::Device::Cpu)),
                &Tensor::ones([1, 1, 2, 2], (Kind::Double, tch::Device::Cpu)),
            )
            .unwrap();
        assert_eq!(empty.compute(), None);
    }

    #[test]
    fn garg_crop_is_monodepth2s() {
        // Monodepth2 at the KITTI size 375×1242: rows 153..371, columns 44..1197
        assert_eq!(garg_crop((375, 1242)), (153..371, 44..1197));
        assert_eq!(garg_crop((192, 640)), (78..190, 23..616));
        // an error outside the crop does not count
        let gt = Tensor::ones([1, 1, 192, 640], (Kind::Double, tch::Device::Cpu));
        let pred = gt.copy();
        let _ = pred.get(0).get(0).get(0).fill_(50.0);
        let cfg = DepthConfig {
            garg_crop: true,
            ..Default::default()
        };
        let e = image_errors(&gt.get(0), &pred.get(0), &cfg).unwrap();
        assert_eq!(e.abs_rel, 0.0);
        let e = image_errors(&gt.get(0), &pred.get(0), &DepthConfig::default()).unwrap();
        assert!(e.abs_rel > 0.0);
    }

    #[test]
    fn median_scaling_uses_numpy_median_and_recovers_scale() {
        assert_eq!(
            np_median(&Tensor::from_slice(&[4.0f64, 1.0, 3.0, 2.0])),
            2.5
        );
        let gt = Tensor::from_slice(&[1.0f64, 2.0, 3.0, 10.0]).view([1, 1, 2, 2]);
        let pred = &gt * 0.5;
        let cfg = DepthConfig {
            median_scaling: true,
            ..Default::default()
        };
        let mut acc = DepthAccumulator::new(cfg);
        acc.update(&gt, &pred).unwrap();
        let e = acc.compute().unwrap();
        assert!(e.abs_rel < 1e-12 && (e.a1 - 1.0).abs() < 1e-12);
    }
}
