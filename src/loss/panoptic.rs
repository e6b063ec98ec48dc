//! Panoptic losses (paper §IV "Training Loss": bootstrapped cross-entropy with hard pixel mining,
//! centre MSE, offset L1): bowenc0221/panoptic-deeplab @ cf8e20b `segmentation/model/loss/criterion.py`
//! (`DeepLabCE`: per-pixel CE × semantic weights, top-k over all B·H·W pixels, void included with
//! loss 0) and `segmentation/model/meta_arch/panoptic_deeplab.py` (`loss`: centre/offset losses
//! weighted per pixel, divided by the weight sum); CoDEPS @ 555c306 `algos/semantic_seg.py`,
//! `algos/instance_seg.py` (same top-k CE; plain means without weights); see
//! docs/decoders.md, "Loss choices".
use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};
use tch::{Kind, Reduction, Tensor};

/// Hard pixel mining of the bootstrapped cross-entropy (`loss.hard_pixel_mining` in a config).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct HardPixelMining {
    /// fraction of the B·H·W pixels kept (largest losses); Panoptic-DeepLab TOP_K_PERCENT 0.2,
    /// CoDEPS `top_k` 0.2; ≥ 1 averages all pixels
    pub top_k_ratio: f64,
    /// lower bound on the number of kept pixels; 0 (neither upstream has one)
    pub min_pixels: i64,
    /// label that contributes no loss; 255 (Cityscapes / CoDEPS void)
    pub ignore_index: i64,
    /// the horizons mined: `all` (default, the paper) or `current` (Δ = 0 only, future frames
    /// average all their pixels); docs/results.md, variants `plain_ce`, `paper_ce_current`
    pub horizons: MinedHorizons,
}

/// `loss.hard_pixel_mining.horizons`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum MinedHorizons {
    #[default]
    All,
    Current,
}

impl Default for HardPixelMining {
    fn default() -> Self {
        Self {
            top_k_ratio: 0.2,
            min_pixels: 0,
            ignore_index: 255,
            horizons: MinedHorizons::All,
        }
    }
}

impl HardPixelMining {
    /// The mining of horizon Δ: itself, or the plain mean over all pixels where
    /// `horizons: current` and Δ ≠ 0.
    pub fn for_horizon(&self, delta: i64) -> HardPixelMining {
        if self.horizons == MinedHorizons::Current && delta != 0 {
            HardPixelMining {
                top_k_ratio: 1.0,
                ..self.clone()
            }
        } else {
            self.clone()
        }
    }
}

impl HardPixelMining {
    /// Pixels kept out of `n`: `clamp(max(⌊ratio·n⌋, min_pixels), 1, n)`.
    pub fn num_kept(&self, n: i64) -> i64 {
        let k = ((self.top_k_ratio * n as f64).floor() as i64).max(self.min_pixels);
        k.clamp(1, n.max(1))
    }
}

/// Bootstrapped cross-entropy (Panoptic-DeepLab `DeepLabCE`):
/// `ℓ_p = w_p·CE(logits_p, y_p)` (0 where `y_p = ignore_index`), then
/// `L = mean of the k largest ℓ_p` over all B·H·W pixels, k = `mining.num_kept(B·H·W)`
/// (`L = mean ℓ` when `top_k_ratio ≥ 1`). To reproduce CoDEPS exactly, pass its softmax
/// probabilities as `logits` (its head ends in a softmax before this CE).
///
/// # Shapes
/// `logits`: `[B, C, H, W]`, `target`: `[B, H, W]` (any integer kind), `pixel_weights`: `[B, H, W]` → 0-d
pub fn bootstrapped_cross_entropy(
    logits: &Tensor,
    target: &Tensor,
    pixel_weights: Option<&Tensor>,
    mining: &HardPixelMining,
) -> Result<Tensor> {
    let (b, _, h, w) = logits.size4().context("semantic loss: logits")?;
    ensure!(
        target.size() == [b, h, w],
        "semantic loss: target {:?}, expected [{b}, {h}, {w}]",
        target.size()
    );
    let target = target.to_kind(Kind::Int64);
    let mut ce = logits
        .f_cross_entropy_loss(
            &target,
            None::<Tensor>,
            Reduction::None,
            mining.ignore_index,
            0.0,
        )
        .context("semantic loss: a label is outside [0, C) and not the ignore index")?;
    if let Some(pw) = pixel_weights {
        ensure!(
            pw.size() == [b, h, w],
            "semantic loss: weights {:?}, expected [{b}, {h}, {w}]",
            pw.size()
        );
        let pw = pw.to_kind(ce.kind());
        ce *= pw;
    }
    // [B, H, W] -> [B·H·W]
    let flat = ce.view([-1]);
    if mining.top_k_ratio >= 1.0 {
        return Ok(flat.mean(None));
    }
    let k = mining.num_kept(flat.size()[0]);
    Ok(flat.topk(k, 0, true, false).0.mean(None))
}

/// `sum(w·ℓ) / sum(w)` with `w` broadcast to `ℓ`'s shape (Panoptic-DeepLab's "safe division":
/// 0 when all weights are 0), or `mean(ℓ)` without weights (CoDEPS).
fn weighted_mean(loss: &Tensor, weights: Option<&Tensor>, what: &str) -> Result<Tensor> {
    let Some(w) = weights else {
        return Ok(loss.mean(None));
    };
    let (b, _, h, wd) = loss.size4()?;
    ensure!(
        w.numel() as i64 == b * h * wd,
        "{what} loss: weights {:?}, expected [{b}, {h}, {wd}] or [{b}, 1, {h}, {wd}]",
        w.size()
    );
    // [B, H, W] or [B, 1, H, W] -> [B, C, H, W]
    let w = w.to_kind(loss.kind()).view([b, 1, h, wd]).expand_as(loss);
    // the clamp only matters when every weight is 0, where the numerator is 0 too
    Ok((loss * &w).sum(None) / w.sum(None).clamp_min(1e-12))
}

fn check_pair(pred: &Tensor, target: &Tensor, channels: i64, what: &str) -> Result<()> {
    let (_, c, _, _) = pred
        .size4()
        .with_context(|| format!("{what} loss: prediction"))?;
    ensure!(
        c == channels,
        "{what} loss: prediction has {c} channels, expected {channels}"
    );
    ensure!(
        pred.size() == target.size(),
        "{what} loss: prediction {:?} vs target {:?}",
        pred.size(),
        target.size()
    );
    Ok(())
}

/// Centre heatmap loss: `Σ w·(ĉ − c)² / Σ w` (Panoptic-DeepLab, weights = `center_weights`), or
/// the plain mean over B·H·W without weights (CoDEPS).
///
/// # Shapes
/// `pred`, `target`: `[B, 1, H, W]`, `weights`: `[B, H, W]` or `[B, 1, H, W]` → 0-d
pub fn center_loss(pred: &Tensor, target: &Tensor, weights: Option<&Tensor>) -> Result<Tensor> {
    check_pair(pred, target, 1, "center")?;
    weighted_mean(&(pred - target).square(), weights, "center")
}

/// Offset loss: `Σ w·|ô − o| / Σ w` over both channels (dy, dx) with the per-pixel weight
/// repeated on each (Panoptic-DeepLab, weights = `offset_weights`), or the plain mean over
/// B·2·H·W without weights (CoDEPS).
///
/// # Shapes
/// `pred`, `target`: `[B, 2, H, W]`, `weights`: `[B, H, W]` or `[B, 1, H, W]` → 0-d
pub fn offset_loss(pred: &Tensor, target: &Tensor, weights: Option<&Tensor>) -> Result<Tensor> {
    check_pair(pred, target, 2, "offset")?;
    weighted_mean(&(pred - target).abs(), weights, "offset")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn current_horizon_mining_leaves_future_frames_unmined() {
        let m = HardPixelMining::default();
        assert_eq!(m.for_horizon(3), m, "`all` mines every horizon");
        let cur: HardPixelMining = serde_yaml::from_str("horizons: current").unwrap();
        assert_eq!(cur.for_horizon(0).top_k_ratio, 0.2);
        assert_eq!(cur.for_horizon(1).top_k_ratio, 1.0);
        assert_eq!(cur.for_horizon(5).ignore_index, 255);
        assert!(serde_yaml::from_str::<HardPixelMining>("horizons: future").is_err());
    }

    #[test]
    fn top_k_keeps_the_hardest_pixels() {
        let m = HardPixelMining::default();
        assert_eq!(m.num_kept(10), 2);
        assert_eq!(
            HardPixelMining {
                min_pixels: 5,
                ..m.clone()
            }
            .num_kept(10),
            5
        );
        assert_eq!(
            HardPixelMining {
                top_k_ratio: 0.01,
                ..m.clone()
            }
            .num_kept(10),
            1
        );
        // 1 image, 2 classes, 1×5 pixels; the labels make the losses distinct
        let logits =
            Tensor::from_slice(&[0f32, 1., 2., 3., 4., 0., 0., 0., 0., 0.]).view([1, 2, 1, 5]);
        let target = Tensor::from_slice(&[1i64, 1, 1, 1, 255]).view([1, 1, 5]);
        let all = HardPixelMining {
            top_k_ratio: 1.0,
            ..m.clone()
        };
        let mean = bootstrapped_cross_entropy(&logits, &target, None, &all).unwrap();
        let per = logits.cross_entropy_loss(&target, None::<Tensor>, Reduction::None, 255, 0.0);
        assert!((mean.double_value(&[]) - per.mean(None).double_value(&[])).abs() < 1e-6);
        let top = bootstrapped_cross_entropy(
            &logits,
            &target,
            None,
            &HardPixelMining {
                top_k_ratio: 0.4,
                ..m
            },
        )
        .unwrap();
        // largest two: pixels 3 and 2
        let expect = (per.double_value(&[0, 0, 3]) + per.double_value(&[0, 0, 2])) / 2.0;
        assert!((top.double_value(&[]) - expect).abs() < 1e-6);
    }

    #[test]
    fn weighted_losses_use_the_weight_sum_and_zero_weights_give_zero() {
        let opts = (Kind::Float, Device::Cpu);
        let p = Tensor::rand([2, 2, 3, 4], opts);
        let t = Tensor::rand([2, 2, 3, 4], opts);
        let plain = offset_loss(&p, &t, None).unwrap();
        let ones = Tensor::ones([2, 3, 4], opts);
        let weighted = offset_loss(&p, &t, Some(&ones)).unwrap();
        assert!((plain.double_value(&[]) - weighted.double_value(&[])).abs() < 1e-6);
        let zero = center_loss(
            &p.narrow(1, 0, 1),
            &t.narrow(1, 0, 1),
            Some(&ones.zeros_like()),
        )
        .unwrap();
        assert_eq!(zero.double_value(&[]), 0.0);
        assert!(center_loss(&p, &t, None).is_err());
    }
}
