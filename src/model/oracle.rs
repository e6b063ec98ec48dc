//! Oracle (paper Table I, "Oracle †: the reference value"): the single-frame model — PDCast's
//! Swin-T encoder, adapter and decoders without the temporal and forecasting modules — run on the
//! target frame t+Δ itself, so its rows bound what a forecaster can reach. Composition only: the
//! trunk is `SwinForecaster::single_frame`, the decoders `TaskDecoders`; the variable names are
//! PDCast's (`encoder.*`, `adapter.*`, `depth_head.*`, `semantic_head.*`, `instance_head.*`), so
//! PDCast and Oracle weights load into each other's shared parts.
//!
//! Its `input` is `FrameInput::Targets`: `forward_t` receives the frames of the targets, one per
//! horizon (`task::model_frames`). Trained through the same objective, every horizon is then an
//! ordinary single-frame sample with its own labels and photometric sources.
use crate::model::config::ModelConfig;
use crate::model::swin_forecaster::SwinForecaster;
use crate::model::task::{Forecaster, FrameInput, HorizonOutputs};
use crate::model::task_decoders::{split_outputs, TaskDecoders};
use std::collections::BTreeMap;
use tch::nn;
use tch::Tensor;

/// Single-frame Swin-T + CoDEPS decoders.
#[derive(Debug)]
pub struct Oracle {
    trunk: SwinForecaster,
    decoders: TaskDecoders,
}

impl Oracle {
    pub fn new(p: &nn::Path, cfg: &ModelConfig, num_classes: i64) -> Self {
        let trunk = SwinForecaster::single_frame(p, cfg);
        let decoders = TaskDecoders::new(p, &trunk.out_channels(), cfg, num_classes);
        Self { trunk, decoders }
    }
}

impl Forecaster for Oracle {
    fn past_frames(&self) -> i64 {
        1
    }

    fn depth_range(&self) -> (f64, f64) {
        self.decoders.depth_range()
    }

    fn input(&self) -> FrameInput {
        FrameInput::Targets
    }

    /// # Shapes
    /// `frames`: `[N, 3, H, W]` in [0, 1] -> Swin-T maps `[N, C_s, H/s, W/s]`, s = 4..32
    fn encode_frames(&self, frames: &Tensor, train: bool) -> Vec<Tensor> {
        self.trunk.encode_frames(frames, train)
    }

    /// # Shapes
    /// `feats`: the maps of the target frames, per scale `[B, K, C_s, H/s, W/s]`, entry j =
    /// I_{t+horizons[j]} -> Δ -> outputs at the input resolution
    fn forward_encoded(
        &self,
        feats: &[Tensor],
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, HorizonOutputs> {
        let maps = self.trunk.per_frame_stacked(feats);
        let out = self.decoders.forward_t(&maps, train);
        split_outputs(out, horizons)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::swin::SwinConfig;
    use tch::{Device, Kind};

    fn small() -> ModelConfig {
        let encoder = SwinConfig {
            embed_dim: 12,
            num_heads: vec![1, 2, 4, 8],
            ..SwinConfig::tiny()
        };
        ModelConfig {
            name: "oracle".into(),
            encoder,
            ..Default::default()
        }
    }

    /// Each horizon's outputs depend on its own target frame only, and there is no temporal or
    /// forecasting module.
    #[test]
    fn each_horizon_sees_its_own_frame() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let m = Oracle::new(&vs.root(), &small(), 14);
        let names = vs.variables();
        assert!(names
            .keys()
            .all(|k| !k.starts_with("temporal.") && !k.starts_with("forecast.")));
        assert!(names.contains_key("depth_head.upconvs_0.4.0.weight"));
        let x = Tensor::rand([1, 2, 3, 64, 64], (Kind::Float, Device::Cpu));
        let out = tch::no_grad(|| m.forward_t(&x, &[1, 3], false));
        assert_eq!(out[&3].semantic.size(), [1, 14, 64, 64]);
        let y = x.copy();
        let _ = y.select(1, 1).g_add_scalar_(0.5);
        let out2 = tch::no_grad(|| m.forward_t(&y, &[1, 3], false));
        assert!(out2[&1].semantic.equal(&out[&1].semantic));
        assert!(!out2[&3].semantic.equal(&out[&3].semantic));
        // the same frame gives the same outputs whichever horizon it stands for
        let z = Tensor::cat(&[x.narrow(1, 1, 1), x.narrow(1, 1, 1)], 1);
        let out3 = tch::no_grad(|| m.forward_t(&z, &[0, 5], false));
        let d = (&out3[&0].center - &out3[&5].center)
            .abs()
            .max()
            .double_value(&[]);
        assert!(d < 1e-5, "{d}");
    }
}
