//! Spatio-temporal convolutional forecasting block of CoDEPS(+) (paper §"Baselines": "similar to
//! Hu et al., these features are passed through a spatio-temporal convolutional block, which
//! forecasts the features for future frames"; Hu, Cotter, Mohan, Gurau, Kendall, "Probabilistic
//! Future Prediction for Video Scene Understanding", ECCV 2020: a temporal block of causal 3D
//! convolutions summarises the past into a present state, from which future states are predicted
//! recursively). Written from those descriptions; docs/architecture.md "Baselines" has the
//! decision.
//!
//! Per encoder scale s with C_s channels and D_s = max(C_s / reduction, 16):
//! * `reduce`: Conv3d 1×1×1 C_s → D_s (no bias) + BN + ReLU over the k past feature maps;
//! * `temporal.{j}`: causal Conv3d 2×3×3 (one frame of zero padding in front, 1 pixel spatially)
//!   + BN + ReLU, residual — the Hu et al. temporal block;
//! * `aggregate`: Conv3d k×1×1 (collapses time) + BN + ReLU → the present state Z_t `[B, D_s, H, W]`;
//! * `predict`: `predict.0` 1×1 (C_s + D_s → D_s) + BN + ReLU, `predict.1` 3×3 D_s → D_s + BN +
//!   ReLU, `predict.2` 1×1 D_s → C_s with bias, zero-initialised. Recursively
//!   `F_{t+n} = F_{t+n-1} + predict(cat[F_{t+n-1}, Z_t])` with the same weights at every step;
//!   Δ = 0 is F_t itself, so an untrained block forecasts "the future looks like now" and the
//!   pretrained decoders see features they know.
//!
//! Names: `{s}.reduce.{0,1}`, `{s}.temporal.{j}.{0,1}`, `{s}.aggregate.{0,1}`,
//! `{s}.predict.{0,1}.{0,1}`, `{s}.predict.2` (Sequential positions: conv 0, BN 1).
use crate::model::layers::{batch_norm2d, conv_no_bias, BatchNorm2d, ConvBnRelu};
use crate::model::sync_batchnorm::BatchNorm;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use tch::nn::{self, ModuleT};
use tch::Tensor;

/// The `model.codeps_plus.forecast:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct StConvConfig {
    /// channel reduction C_s / D_s of the block's state (pdcast choice, 4: the block stays at
    /// about half the encoder's size at full width)
    pub reduction: i64,
    /// causal 3D convolutions of the temporal block (pdcast choice after Hu et al., 2)
    pub depth: usize,
}

impl Default for StConvConfig {
    fn default() -> Self {
        Self {
            reduction: 4,
            depth: 2,
        }
    }
}

/// Smallest state width of a scale.
const MIN_STATE: i64 = 16;

/// `Sequential(Conv3d(kernel, padding, no bias), BatchNorm3d, ReLU)`.
#[derive(Debug)]
struct Conv3dBnRelu {
    conv: nn::Conv3D,
    bn: BatchNorm,
}

impl Conv3dBnRelu {
    fn new(p: nn::Path, c_in: i64, c_out: i64, kernel: [i64; 3], padding: [i64; 3]) -> Self {
        let fan_in = c_in * kernel.iter().product::<i64>();
        let (ws_init, bs_init) = crate::model::layers::torch_default_init(fan_in);
        let cfg = nn::ConvConfigND::<[i64; 3]> {
            stride: [1, 1, 1],
            padding,
            dilation: [1, 1, 1],
            groups: 1,
            bias: false,
            ws_init,
            bs_init,
            padding_mode: nn::PaddingMode::Zeros,
        };
        Self {
            conv: nn::conv(&p / 0, c_in, c_out, kernel, cfg),
            bn: BatchNorm::new_3d(&p / 1, c_out),
        }
    }

    /// `[B, C_in, T, H, W] -> [B, C_out, T', H, W]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.apply(&self.conv).apply_t(&self.bn, train).relu()
    }
}

/// `Sequential(Conv2d 3×3 (no bias), BatchNorm2d, ReLU)`.
#[derive(Debug)]
struct Conv3x3BnRelu {
    conv: nn::Conv2D,
    bn: BatchNorm2d,
}

impl Conv3x3BnRelu {
    fn new(p: nn::Path, c_in: i64, c_out: i64) -> Self {
        Self {
            conv: conv_no_bias(&p / 0, c_in, c_out, 3, 1),
            bn: batch_norm2d(&p / 1, c_out),
        }
    }

    /// `[B, C_in, H, W] -> [B, C_out, H, W]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.apply(&self.conv).apply_t(&self.bn, train).relu()
    }
}

/// The block at one scale.
#[derive(Debug)]
struct StConvScale {
    reduce: Conv3dBnRelu,
    temporal: Vec<Conv3dBnRelu>,
    aggregate: Conv3dBnRelu,
    predict_in: ConvBnRelu,
    predict_mid: Conv3x3BnRelu,
    predict_out: nn::Conv2D,
}

impl StConvScale {
    fn new(p: nn::Path, c: i64, past: i64, cfg: &StConvConfig) -> Self {
        let d = (c / cfg.reduction.max(1)).max(MIN_STATE);
        let pr = &p / "predict";
        let zero = nn::ConvConfig {
            ws_init: nn::Init::Const(0.),
            bs_init: nn::Init::Const(0.),
            ..Default::default()
        };
        Self {
            reduce: Conv3dBnRelu::new(&p / "reduce", c, d, [1, 1, 1], [0, 0, 0]),
            temporal: (0..cfg.depth)
                .map(|j| Conv3dBnRelu::new(&p / "temporal" / j, d, d, [2, 3, 3], [0, 1, 1]))
                .collect(),
            aggregate: Conv3dBnRelu::new(&p / "aggregate", d, d, [past, 1, 1], [0, 0, 0]),
            predict_in: ConvBnRelu::new(&pr / 0, c + d, d),
            predict_mid: Conv3x3BnRelu::new(&pr / 1, d, d),
            predict_out: nn::conv2d(&pr / 2, d, c, 1, zero),
        }
    }

    /// The present state Z_t.
    ///
    /// # Shapes
    /// `frames`: `[B, T, C, H, W]` (T = k, oldest first) -> `[B, D, H, W]`
    fn state(&self, frames: &Tensor, train: bool) -> Tensor {
        let x = frames.permute([0, 2, 1, 3, 4]); // [B, C, T, H, W]
        let mut z = self.reduce.forward_t(&x, train); // [B, D, T, H, W]
        for t in &self.temporal {
            // causal: one frame of zeros before the oldest, so frame τ sees τ-1 and τ only
            let padded = z.constant_pad_nd([0, 0, 0, 0, 1, 0]); // [B, D, T+1, H, W]
            z = &z + t.forward_t(&padded, train);
        }
        self.aggregate.forward_t(&z, train).squeeze_dim(2) // [B, D, 1, H, W] -> [B, D, H, W]
    }

    /// One step: `[B, C, H, W]` F_{t+n-1` and Z_t `[B, D, H, W]` -> F_{t+n} `[B, C, H, W]`
    fn step(&self, prev: &Tensor, z: &Tensor, train: bool) -> Tensor {
        let x = self
            .predict_in
            .forward_t(&Tensor::cat(&[prev, z], 1), train);
        prev + self
            .predict_mid
            .forward_t(&x, train)
            .apply(&self.predict_out)
    }
}

/// The forecasting block over the five encoder scales.
#[derive(Debug)]
pub struct StConvForecast {
    scales: Vec<StConvScale>,
}

impl StConvForecast {
    /// `channels`: the encoder's widths per scale; `past` = k frames it reads.
    pub fn new(p: nn::Path, channels: &[i64], past: i64, cfg: &StConvConfig) -> Self {
        let scales = channels
            .iter()
            .enumerate()
            .map(|(s, &c)| StConvScale::new(&p / s, c, past, cfg))
            .collect();
        Self { scales }
    }

    /// Features of every Δ ≥ 0 in `horizons` (Δ = 0 is the last frame's features; a Δ < 0 is
    /// left to the caller, `task_decoders::frame_readings`).
    ///
    /// # Shapes
    /// per scale `[B, T, C_s, H_s, W_s]` (T = k) -> Δ -> per scale `[B, C_s, H_s, W_s]`
    pub fn forward_t(
        &self,
        per_scale: &[Tensor],
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, Vec<Tensor>> {
        let max = horizons.iter().copied().max().unwrap_or(0);
        let mut prev: Vec<Tensor> = per_scale
            .iter()
            .map(|f| f.select(1, f.size()[1] - 1))
            .collect();
        let mut out = BTreeMap::new();
        if horizons.contains(&0) {
            out.insert(0, prev.iter().map(|t| t.shallow_clone()).collect());
        }
        if max <= 0 {
            return out;
        }
        let states: Vec<Tensor> = self
            .scales
            .iter()
            .zip(per_scale)
            .map(|(m, f)| m.state(f, train))
            .collect();
        for n in 1..=max {
            prev = self
                .scales
                .iter()
                .zip(&prev)
                .zip(&states)
                .map(|((m, p), z)| m.step(p, z, train))
                .collect();
            if horizons.contains(&n) {
                out.insert(n, prev.iter().map(|t| t.shallow_clone()).collect());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn starts_as_copy_last_and_is_causal_recursive() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let m = StConvForecast::new(vs.root(), &[8, 32], 3, &StConvConfig::default());
        let f = vec![
            Tensor::randn([2, 3, 8, 6, 10], (Kind::Float, Device::Cpu)),
            Tensor::randn([2, 3, 32, 3, 5], (Kind::Float, Device::Cpu)),
        ];
        let out = m.forward_t(&f, &[0, 1, 3], false);
        assert_eq!(out.keys().copied().collect::<Vec<_>>(), [0, 1, 3]);
        // zero-initialised output conv: every horizon starts as the last frame's features
        for d in [0, 1, 3] {
            assert!(
                out[&d][0].allclose(&f[0].select(1, 2), 1e-6, 1e-6, false),
                "Δ={d}"
            );
        }
        assert_eq!(out[&3][1].size(), [2, 32, 3, 5]);
        // with a non-zero output conv every past frame influences the future, Δ = 0 stays F_t
        tch::no_grad(|| {
            for (name, mut v) in vs.variables() {
                if name.ends_with("predict.2.weight") {
                    let _ = v.normal_(0.0, 0.1);
                }
            }
        });
        let y = m.forward_t(&f, &[0, 2], false);
        for t in 0..3 {
            let g: Vec<Tensor> = f.iter().map(|x| x.copy()).collect();
            let _ = g[0].select(1, t).g_add_scalar_(1.0);
            let y2 = m.forward_t(&g, &[0, 2], false);
            let d = (&y2[&2][0] - &y[&2][0]).abs().max().double_value(&[]);
            assert!(d > 1e-6, "frame {t} has no influence");
        }
        let names = vs.variables();
        for k in [
            "0.reduce.0.weight",
            "1.temporal.1.1.running_var",
            "0.aggregate.0.weight",
            "1.predict.0.0.weight",
            "1.predict.1.1.bias",
            "0.predict.2.bias",
        ] {
            assert!(names.contains_key(k), "{k}");
        }
        assert_eq!(names["1.aggregate.0.weight"].size(), [16, 16, 3, 1, 1]);
        assert_eq!(names["1.temporal.0.0.weight"].size(), [16, 16, 2, 3, 3]);
    }
}
