//! PDCast (Hurtado, Mohan, Valada, "Panoptic-Depth Forecasting", §III): composition only.
//!
//! past frames `[B, T, 3, H, W]` -> Swin-T per frame (`encoder`) -> spatio-temporal module
//! (`temporal`) -> F_t -> recursive forecasting (`forecast`) -> F_{t+Δ} for every horizon ->
//! adapter to CoDEPS widths (`adapter`) -> Monodepth2/CoDEPS depth decoder (`depth_head`) and
//! Panoptic-DeepLab/CoDEPS panoptic decoder (`semantic_head`, `instance_head`). PoseNet
//! (`pose`) serves only the photometric loss during training.
//!
//! The trunk (encoder … adapter) is `swin_forecaster::SwinForecaster`, shared with
//! [Depth + PS](+) and the Oracle; the decoders are `task_decoders::TaskDecoders`.
use crate::model::config::ModelConfig;
use crate::model::swin_forecaster::SwinForecaster;
use crate::model::task::{Forecaster, HorizonOutputs};
use crate::model::task_decoders::TaskDecoders;
use std::collections::BTreeMap;
use tch::nn;
use tch::Tensor;

/// The PDCast network (without PoseNet).
#[derive(Debug)]
pub struct Pdcast {
    trunk: SwinForecaster,
    decoders: TaskDecoders,
}

impl Pdcast {
    /// `past`: k frames; `num_classes` from the label set.
    pub fn new(p: &nn::Path, cfg: &ModelConfig, past: i64, num_classes: i64) -> Self {
        let trunk = SwinForecaster::new(p, cfg, past);
        let decoders = TaskDecoders::new(p, &trunk.out_channels(), cfg, num_classes);
        Self { trunk, decoders }
    }
}

impl Forecaster for Pdcast {
    fn past_frames(&self) -> i64 {
        self.trunk.past_frames()
    }

    fn depth_range(&self) -> (f64, f64) {
        self.decoders.depth_range()
    }

    fn forecast_reading_grad(&self) -> f64 {
        self.trunk.reading_grad()
    }

    /// # Shapes
    /// `frames`: `[N, 3, H, W]` in [0, 1] -> Swin-T maps `[N, C_s, H/s, W/s]`, s = 4..32
    fn encode_frames(&self, frames: &Tensor, train: bool) -> Vec<Tensor> {
        self.trunk.encode_frames(frames, train)
    }

    /// # Shapes
    /// `feats`: per scale `[B, T, C_s, H/s, W/s]` -> Δ -> outputs at the input resolution
    fn forward_encoded(
        &self,
        feats: &[Tensor],
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, HorizonOutputs> {
        let future = self.trunk.forward_encoded(feats, horizons, train);
        self.decoders.forward_stacked(&future, train)
    }
}
