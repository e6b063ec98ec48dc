//! [Depth + PS](+) (paper §"Baselines"): two separate Swin-T forecasting models with PDCast's
//! encoder, spatio-temporal and forecasting modules and no shared weights — one with the
//! Monodepth2/CoDEPS depth decoder (`depth.*`), one with the panoptic decoder, semantic and
//! instance heads fused by the same post-processing (`panoptic.*`) — evaluated as one system.
//! Composition only: the trunk is `SwinForecaster`, built twice.
//!
//! Names: `depth.{encoder,temporal,forecast,adapter,depth_head}.*` and
//! `panoptic.{encoder,temporal,forecast,adapter,semantic_head,instance_head}.*`; the CoDEPS
//! decoders load with `model.init` prefixes `depth.` / `panoptic.` (configs/depth_ps_plus_kitti360.yaml).
//!
//! Together or apart (`model.depth_ps_plus.train`): `both` trains the two branches in one run on
//! the shared objective (each branch only receives the gradients of its own loss terms, since the
//! outputs do not mix). `depth` / `panoptic` trains one branch: the other one (and PoseNet when
//! only the panoptic branch trains) is frozen by the registry and runs in eval mode without a
//! graph; its loss terms are still computed and logged but carry no gradient. Two such runs give
//! the separately trained system: the second initialises the first's trained branch from the
//! first's checkpoint (`model.init` with the checkpoint file, prefix `depth.` or `panoptic.`).
use crate::model::config::ModelConfig;
use crate::model::depth_decoder::DepthDecoder;
use crate::model::panoptic_decoder::PanopticDecoder;
use crate::model::swin_forecaster::SwinForecaster;
use crate::model::task::{Forecaster, HorizonOutputs};
use crate::model::task_decoders::split_outputs;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use tch::nn;
use tch::Tensor;

/// Which branches a run trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TrainBranches {
    /// both branches, in one run (trained together)
    #[default]
    Both,
    /// the depth branch only; `panoptic.*` frozen
    Depth,
    /// the panoptic branch only; `depth.*` and `pose.*` frozen
    Panoptic,
}

/// The `model.depth_ps_plus:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(default, deny_unknown_fields)]
pub struct DepthPsPlusConfig {
    /// branches this run trains: `both` (default: the paper trains them without sharing weights,
    /// together or apart), `depth` or `panoptic`
    pub train: TrainBranches,
}

impl DepthPsPlusConfig {
    /// Variable prefixes frozen for this run (the registry clears their `requires_grad`).
    pub fn frozen_prefixes(&self) -> Vec<String> {
        match self.train {
            TrainBranches::Both => vec![],
            TrainBranches::Depth => vec!["panoptic.".into()],
            TrainBranches::Panoptic => vec!["depth.".into(), "pose.".into()],
        }
    }
}

/// A depth forecaster and a panoptic forecaster side by side.
#[derive(Debug)]
pub struct DepthPsPlus {
    depth: SwinForecaster,
    depth_head: DepthDecoder,
    panoptic: SwinForecaster,
    panoptic_head: PanopticDecoder,
    train: TrainBranches,
}

impl DepthPsPlus {
    pub fn new(p: &nn::Path, cfg: &ModelConfig, past: i64, num_classes: i64) -> Self {
        let (dp, pp) = (p / "depth", p / "panoptic");
        let depth = SwinForecaster::new(&dp, cfg, past);
        let depth_head = DepthDecoder::new(
            &dp / "depth_head",
            &depth.out_channels(),
            &cfg.depth_decoder,
        );
        let panoptic = SwinForecaster::new(&pp, cfg, past);
        let mut pcfg = cfg.panoptic_decoder.clone();
        pcfg.num_classes = num_classes;
        let panoptic_head = PanopticDecoder::new(pp, &panoptic.out_channels(), &pcfg);
        Self {
            depth,
            depth_head,
            panoptic,
            panoptic_head,
            train: cfg.depth_ps_plus.train,
        }
    }

    /// A frozen branch runs in eval mode (BN statistics, drop-path) and builds no graph.
    fn branch<T>(&self, frozen: bool, train: bool, f: impl FnOnce(bool) -> T) -> T {
        if frozen && train {
            tch::no_grad(|| f(false))
        } else {
            f(train)
        }
    }
}

impl Forecaster for DepthPsPlus {
    fn past_frames(&self) -> i64 {
        self.depth.past_frames()
    }

    fn depth_range(&self) -> (f64, f64) {
        let c = self.depth_head.config();
        (c.min_depth, c.max_depth)
    }

    /// both branches are built from the one `model.forecast` section
    fn forecast_reading_grad(&self) -> f64 {
        self.depth.reading_grad()
    }

    /// Both branches' encoders: the depth branch's four maps, then the panoptic branch's.
    ///
    /// # Shapes
    /// `frames`: `[N, 3, H, W]` in [0, 1] -> 2 × 4 maps `[N, C_s, H/s, W/s]`, s = 4..32
    fn encode_frames(&self, frames: &Tensor, train: bool) -> Vec<Tensor> {
        let mut maps = self.branch(self.train == TrainBranches::Panoptic, train, |tr| {
            self.depth.encode_frames(frames, tr)
        });
        maps.extend(
            self.branch(self.train == TrainBranches::Depth, train, |tr| {
                self.panoptic.encode_frames(frames, tr)
            }),
        );
        maps
    }

    /// # Shapes
    /// `feats`: [`Self::encode_frames`]' eight maps, each `[B, T, C_s, H/s, W/s]` -> Δ -> outputs
    /// at the input resolution
    fn forward_encoded(
        &self,
        feats: &[Tensor],
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, HorizonOutputs> {
        let (dfeats, pfeats) = feats.split_at(feats.len() / 2);
        // each branch decodes all horizons in one call (Stacked, horizon-major)
        let (stacked_h, disps) = self.branch(self.train == TrainBranches::Panoptic, train, |tr| {
            let x = self.depth.forward_encoded(dfeats, horizons, tr);
            (x.horizons, self.depth_head.forward_t(&x.maps, tr).disp)
        });
        let pan = self.branch(self.train == TrainBranches::Depth, train, |tr| {
            let x = self.panoptic.forward_encoded(pfeats, horizons, tr);
            self.panoptic_head.forward_t(&x.maps, tr)
        });
        let stacked = HorizonOutputs {
            disp: disps.into(),
            semantic: pan.semantic,
            center: pan.center,
            offset: pan.offset,
        };
        split_outputs(stacked, &stacked_h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::swin::SwinConfig;
    use tch::Device;

    /// Two full trunks with disjoint names: nothing is shared, and every variable sits under one
    /// branch.
    #[test]
    fn branches_share_no_variables() {
        let encoder = SwinConfig {
            embed_dim: 12,
            num_heads: vec![1, 2, 4, 8],
            ..SwinConfig::tiny()
        };
        let forecast = crate::model::forecast::ForecastConfig {
            embed_dim: 12,
            num_heads: vec![1, 2, 4, 8],
            ..Default::default()
        };
        let cfg = ModelConfig {
            name: "depth_ps_plus".into(),
            encoder,
            forecast,
            ..Default::default()
        };
        let vs = nn::VarStore::new(Device::Cpu);
        let _m = DepthPsPlus::new(&vs.root(), &cfg, 4, 14);
        let names = vs.variables();
        assert!(names
            .keys()
            .all(|k| k.starts_with("depth.") || k.starts_with("panoptic.")));
        for part in [
            "encoder.patch_embed.proj.weight",
            "temporal.0.merge.reduction.weight",
            "forecast.3.proj_out.weight",
            "adapter.0.weight",
        ] {
            assert!(
                names.contains_key(&format!("depth.{part}"))
                    && names.contains_key(&format!("panoptic.{part}")),
                "{part}"
            );
        }
        assert!(names.contains_key("depth.depth_head.dispconvs.0.1.weight"));
        assert!(names.contains_key("panoptic.semantic_head.semconv_guda.weight"));
        assert!(names.contains_key("panoptic.instance_head.offset_head.net.conv.weight"));
        assert!(!names
            .keys()
            .any(|k| k.starts_with("depth.semantic_head") || k.starts_with("panoptic.depth_head")));
        let d = DepthPsPlusConfig {
            train: TrainBranches::Panoptic,
        };
        assert_eq!(d.frozen_prefixes(), ["depth.", "pose."]);
    }
}
