//! Training losses of the paper (§IV "Training Loss"), each a pure function on tensors returning
//! a 0-d tensor: photometric reprojection with auto-masking (`photometric`), edge-aware smoothness
//! (`smoothness`), bootstrapped cross-entropy and centre/offset regression (`panoptic`), and an
//! optional supervised depth term (`supervised_depth`). `LossWeights` combines them:
//! `L = w_photo·L_pr + w_smooth·L_sm + w_sem·L_sem + w_center·L_center + w_offset·L_offset
//! (+ w_depth·L_depth)`, summed over horizons by the trainer.
pub mod panoptic;
pub mod photometric;
pub mod smoothness;
pub mod supervised_depth;

pub use panoptic::{
    bootstrapped_cross_entropy, center_loss, offset_loss, HardPixelMining, MinedHorizons,
};
pub use photometric::{
    multiscale_photometric_loss, multiscale_photometric_loss_grouped, PhotometricConfig,
    PhotometricInputs, PhotometricLosses, PoseSource,
};
pub use smoothness::edge_aware_smoothness;
pub use supervised_depth::{supervised_depth_loss, SupervisedDepthKind};

use serde::{Deserialize, Serialize};
use tch::Tensor;

/// The `loss:` section of a run config.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(default, deny_unknown_fields)]
pub struct LossConfig {
    /// where the unset `weights`, `instance_reduction` and `photometric_images` come from:
    /// `paper` (default), `codeps` or `panoptic_deeplab` ([`LossPreset`]); keys set
    /// in the config win over the preset
    pub preset: LossPreset,
    pub weights: LossWeights,
    pub hard_pixel_mining: HardPixelMining,
    pub photometric: PhotometricConfig,
    /// weight of each horizon, in the order of `data.horizons`; empty = 1 for all
    pub horizon_weights: Vec<f64>,
    /// per-horizon weights of the panoptic terms alone (order of `data.horizons`); empty
    /// (default) = `horizon_weights`; docs/results.md, variant `panoptic_01`
    pub panoptic_horizon_weights: Vec<f64>,
    /// how the centre MSE and offset L1 are averaged (the paper says only "MSE" / "L1")
    pub instance_reduction: InstanceReduction,
    /// which frames the photometric and smoothness terms compare
    pub photometric_images: PhotometricImages,
    /// optimiser steps at the start that train depth and pose alone (panoptic weights 0); 0
    /// (default) = every term from the first step; docs/results.md, variant `depth_first`
    pub depth_first_steps: u64,
}

impl LossConfig {
    /// The weights of optimiser step `step` (0-based): `weights`, with the panoptic terms at 0
    /// while `step < depth_first_steps`.
    pub fn weights_at(&self, step: u64) -> LossWeights {
        let mut w = self.weights.clone();
        if step < self.depth_first_steps {
            (w.sem, w.center, w.offset) = (0.0, 0.0, 0.0);
        }
        w
    }
}

/// Averaging of the centre and offset losses.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum InstanceReduction {
    /// Panoptic-DeepLab: `Σ w·ℓ / Σ w` with the `center_weights` / `offset_weights` masks
    #[default]
    Weighted,
    /// CoDEPS: plain mean over every pixel (weight maps ignored; offsets regressed to 0 off things)
    Mean,
}

/// Frames of the photometric loss.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum PhotometricImages {
    /// Monodepth2: the un-jittered frames (`color`); the networks see the jittered ones
    #[default]
    Clean,
    /// CoDEPS: the colour-jittered frames the networks see
    Augmented,
}

/// Named loss terms of one batch and their weighted total (the value back-propagated): what a
/// task's step returns to the trainer.
pub struct Losses {
    pub total: Tensor,
    /// e.g. `loss_photo`, `loss_smooth`, `loss_sem`, `loss_center`, `loss_offset`
    pub terms: Vec<(String, Tensor)>,
    /// the part of `total` from the horizons Δ > 0 (the forecasts of a model that reads past
    /// frames), where the batch has any
    pub forecast: Option<Tensor>,
}

/// A named balance of the loss terms (`loss.preset`). The paper gives λ_center = 10 and
/// λ_offset = 0.1 on top of Panoptic-DeepLab's weighted means; its two sources balance
/// differently, and each is a plausible reading:
///
/// | preset | photo | smooth | sem | center | offset | centre/offset means | photometric frames |
/// |---|---:|---:|---:|---:|---:|---|---|
/// | `paper` | 1 | 1e-3 | 1 | 10 | 0.1 | weighted | clean |
/// | `codeps` (`cfg/train_cityscapes.yaml`) | 10 | 1e-3 | 1 | 20 | 0.1 | plain | augmented |
/// | `panoptic_deeplab` (its Cityscapes config) | 1 | 1e-3 | 1 | 200 | 0.01 | weighted | clean |
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum LossPreset {
    #[default]
    Paper,
    Codeps,
    PanopticDeeplab,
}

impl LossPreset {
    /// The preset as a `loss:` mapping (`weights`, `instance_reduction`, `photometric_images`),
    /// what the config loader fills in where the config leaves a key unset; the terms a preset
    /// does not name keep the `LossWeights` defaults.
    pub fn defaults(self) -> serde_yaml::Value {
        use InstanceReduction::{Mean, Weighted};
        use PhotometricImages::{Augmented, Clean};
        let (photo, center, offset, reduction, images) = match self {
            LossPreset::Paper => (1.0, 10.0, 0.1, Weighted, Clean),
            LossPreset::Codeps => (10.0, 20.0, 0.1, Mean, Augmented),
            LossPreset::PanopticDeeplab => (1.0, 200.0, 0.01, Weighted, Clean),
        };
        let weights = LossWeights {
            photo,
            center,
            offset,
            ..Default::default()
        };
        // plain data structs and unit enums: serialising them cannot fail
        let mut m = serde_yaml::Mapping::new();
        let weights = serde_yaml::to_value(weights).unwrap_or_default();
        m.insert("weights".into(), weights);
        let reduction = serde_yaml::to_value(reduction).unwrap_or_default();
        m.insert("instance_reduction".into(), reduction);
        let images = serde_yaml::to_value(images).unwrap_or_default();
        m.insert("photometric_images".into(), images);
        serde_yaml::Value::Mapping(m)
    }
}

/// Weights of the loss terms (`loss.weights` in a config).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LossWeights {
    /// photometric reprojection λ_pr; 1 (Monodepth2 adds it unweighted)
    pub photo: f64,
    /// edge-aware smoothness λ_sm (applied on top of the per-scale 1/2^s); Monodepth2
    /// `--disparity_smoothness` 1e-3
    pub smooth: f64,
    /// bootstrapped semantic cross-entropy; 1 (paper: L_total = L_pe + L_bce + L_co)
    pub sem: f64,
    /// centre heatmap MSE λ_center; 10 (paper §IV)
    pub center: f64,
    /// offset L1 λ_offset; 0.1 (paper §IV)
    pub offset: f64,
    /// supervised LiDAR depth term; 0 = off (the paper is self-supervised)
    pub supervised_depth: f64,
    /// which supervised depth loss when `supervised_depth` > 0; `l1`
    pub supervised_depth_kind: SupervisedDepthKind,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            photo: 1.0,
            smooth: 1e-3,
            sem: 1.0,
            center: 10.0,
            offset: 0.1,
            supervised_depth: 0.0,
            supervised_depth_kind: SupervisedDepthKind::L1,
        }
    }
}

/// The unweighted loss terms of one horizon, named as they are logged in `metrics.jsonl`
/// (docs/formats.md).
#[derive(Debug)]
pub struct LossTerms {
    pub loss_photo: Tensor,
    pub loss_smooth: Tensor,
    pub loss_sem: Tensor,
    pub loss_center: Tensor,
    pub loss_offset: Tensor,
    /// present only when the supervised depth term is on
    pub loss_depth: Option<Tensor>,
}

impl LossWeights {
    /// Whether the supervised depth term is switched on.
    pub fn supervised_depth_on(&self) -> bool {
        self.supervised_depth > 0.0
    }

    /// The weighted sum of `terms` (0-d).
    pub fn total(&self, terms: &LossTerms) -> Tensor {
        let mut total = &terms.loss_photo * self.photo
            + &terms.loss_smooth * self.smooth
            + &terms.loss_sem * self.sem
            + &terms.loss_center * self.center
            + &terms.loss_offset * self.offset;
        if let (true, Some(d)) = (self.supervised_depth_on(), &terms.loss_depth) {
            total += d * self.supervised_depth;
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_first_steps_zero_the_panoptic_weights() {
        let cfg = LossConfig {
            depth_first_steps: 2,
            ..Default::default()
        };
        let (early, late) = (cfg.weights_at(1), cfg.weights_at(2));
        assert_eq!((early.sem, early.center, early.offset), (0.0, 0.0, 0.0));
        assert_eq!((early.photo, early.smooth), (1.0, 1e-3));
        assert_eq!(late, cfg.weights);
        assert_eq!(LossConfig::default().weights_at(0), LossWeights::default());
    }

    #[test]
    fn defaults_and_unknown_keys() {
        let w: LossWeights = serde_yaml::from_str("center: 20").unwrap();
        assert_eq!(w.center, 20.0);
        assert_eq!(w.smooth, 1e-3);
        assert!(!w.supervised_depth_on());
        assert!(serde_yaml::from_str::<LossWeights>("centre: 20").is_err());
    }

    #[test]
    fn total_is_the_weighted_sum() {
        let t = |v: f64| Tensor::from(v as f32);
        let terms = LossTerms {
            loss_photo: t(1.0),
            loss_smooth: t(2.0),
            loss_sem: t(3.0),
            loss_center: t(4.0),
            loss_offset: t(5.0),
            loss_depth: Some(t(6.0)),
        };
        let w = LossWeights::default();
        let expect = 1.0 + 2e-3 + 3.0 + 40.0 + 0.5;
        assert!((w.total(&terms).double_value(&[]) - expect).abs() < 1e-5);
        let w = LossWeights {
            supervised_depth: 0.5,
            ..w
        };
        assert!((w.total(&terms).double_value(&[]) - expect - 3.0).abs() < 1e-5);
    }
}
