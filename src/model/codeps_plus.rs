//! CoDEPS(+) (paper §"Baselines"): the CoDEPS network (Vödisch et al., "CoDEPS: Online Continual
//! Learning for Depth Estimation and Panoptic Segmentation", RSS 2023; robot-learning-freiburg/CoDEPS
//! @ 555c306 `codeps/online_adap.py`) extended for forecasting: its ResNet-101 encoder shared by
//! the depth, semantic and instance decoders runs on each of the k past frames, a spatio-temporal
//! convolutional block forecasts the encoder features of every future frame, and the pretrained
//! CoDEPS decoders decode them. Composition only: `resnet::ResNet`, `st_conv::StConvForecast`,
//! `task_decoders::TaskDecoders`.
//!
//! Names: `encoder.*` (torchvision ResNet-101 = CoDEPS `backbone_po_depth.encoder.*`),
//! `forecast.*`, and the CoDEPS decoder names `depth_head.*`, `semantic_head.*`, `instance_head.*`
//! (`tools/convert_weights.py codeps` writes exactly these, plus `pose.*`). At Δ = 0 the block
//! passes the current frame's features through, so CoDEPS(+) at Δ = 0 is CoDEPS itself.
use crate::model::config::ModelConfig;
use crate::model::resnet::{ResNet, ResNetDepth};
use crate::model::st_conv::{StConvConfig, StConvForecast};
use crate::model::task::{normalize_imagenet, Forecaster, HorizonOutputs};
use crate::model::task_decoders::{frame_readings, reading_terms, Stacked, TaskDecoders};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use tch::nn;
use tch::Tensor;

/// The `model.codeps_plus:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(default, deny_unknown_fields)]
pub struct CodepsPlusConfig {
    /// past frames k the model reads (the last k of `data.past_frames`); 0 = `data.past_frames`.
    /// The paper uses five (configs/codeps_plus_kitti360.yaml)
    pub past_frames: usize,
    /// the spatio-temporal convolutional forecasting block
    pub forecast: StConvConfig,
    /// torchvision's `zero_init_residual` for the ResNet-101 (default false, as torchvision):
    /// for a CoDEPS model trained from random weights (docs/results.md, variant `codeps_zir`)
    pub zero_init_residual: bool,
}

/// ResNet-101 + spatio-temporal conv forecasting + CoDEPS decoders.
#[derive(Debug)]
pub struct CodepsPlus {
    encoder: ResNet,
    forecast: StConvForecast,
    decoders: TaskDecoders,
    past: i64,
}

impl CodepsPlus {
    /// `past`: k frames (already resolved against `data.past_frames`).
    pub fn new(p: &nn::Path, cfg: &ModelConfig, past: i64, num_classes: i64) -> Self {
        let zero = cfg.codeps_plus.zero_init_residual;
        let encoder = ResNet::with_init(p / "encoder", ResNetDepth::R101, 1, zero);
        let ch = encoder.out_channels();
        let forecast = StConvForecast::new(p / "forecast", &ch, past, &cfg.codeps_plus.forecast);
        let decoders = TaskDecoders::new(p, &ch, cfg, num_classes);
        Self {
            encoder,
            forecast,
            decoders,
            past,
        }
    }
}

impl Forecaster for CodepsPlus {
    fn past_frames(&self) -> i64 {
        self.past
    }

    fn depth_range(&self) -> (f64, f64) {
        self.decoders.depth_range()
    }

    /// # Shapes
    /// `frames`: `[N, 3, H, W]` in [0, 1] -> the five ResNet-101 maps `[N, C_i, H/2^(i+1), W/2^(i+1)]`
    fn encode_frames(&self, frames: &Tensor, train: bool) -> Vec<Tensor> {
        self.encoder.forward_t(&normalize_imagenet(frames), train)
    }

    /// # Shapes
    /// `feats`: per map `[B, T, C_i, H_i, W_i]`, T ≥ k (the last k are read) -> Δ -> outputs at
    /// the input resolution
    fn forward_encoded(
        &self,
        feats: &[Tensor],
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, HorizonOutputs> {
        let k = self.past;
        let per_scale: Vec<Tensor> = feats
            .iter()
            .map(|f| f.narrow(1, f.size()[1] - k, k)) // [B, k, C_i, H_i, W_i]
            .collect();
        let mut maps = self.forecast.forward_t(&per_scale, horizons, train);
        maps.extend(frame_readings(&per_scale, &reading_terms(horizons)));
        let future = Stacked::from_map(maps);
        self.decoders.forward_stacked(&future, train)
    }
}
