//! Recursive forecasting module (PDCast paper §III-B, Fig. 3c).
//!
//! Per scale s: project F to the embedding width 96, two Swin blocks (W-MSA, SW-MSA) with heads
//! [3, 6, 12, 24] from high to low resolution, reshape to the map, concatenate with the
//! spatio-temporal features F_t (skip), and project back to C_s: that is F_{t+1}. Later steps
//! repeat with the same weights on F_{t+k-1}, always concatenating F_t:
//! `F_{t+k} = proj_out(cat[swin(proj_in(F_{t+k-1})), F_t])`. Δ = 0 is F_t itself.
//!
//! Names: `forecast.{s}.proj_in`, `forecast.{s}.blocks.{j}.…`, `forecast.{s}.proj_out`.
use crate::model::swin::{nchw_to_tokens, tokens_to_nchw, BlockConfig, SwinTransformerBlock};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use tch::nn::{self, Module};
use tch::Tensor;

/// The `model.forecast:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ForecastConfig {
    /// embedding width of the forecasting blocks (paper: 96)
    pub embed_dim: i64,
    /// Swin blocks per scale (paper: depth 2)
    pub depth: usize,
    /// heads per scale, high to low resolution (paper: [3, 6, 12, 24])
    pub num_heads: Vec<i64>,
    /// initialisation of `proj_out` (the paper gives none): `default` (the default) or `copy`
    /// ([`ForecastInit`]); docs/results.md, variants `forecast_default`, `decoders_from_swin`
    pub init: ForecastInit,
    /// the features Δ = 0 is decoded from: `temporal` (default) or `encoder` ([`CurrentFrame`];
    /// the paper does not say); docs/results.md, variant `current_encoder_gate`
    pub current_frame: CurrentFrame,
    /// share in [0, 1] of the forecast terms' gradient that reaches the parts that also read
    /// frame t ([`crate::train::Task::forecast_reading_grad`]); 1 (default) = the paper's
    /// end-to-end training; docs/results.md, variants `forecast_only`, `forecast_half`
    pub reading_grad: f64,
}

/// `model.forecast.current_frame`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum CurrentFrame {
    /// the spatio-temporal module's F_t, which the forecasts also start from
    #[default]
    Temporal,
    /// frame t's own encoder features, as CoDEPS(+)'s Δ = 0 is its last frame's: the
    /// spatio-temporal module then feeds the forecasts alone, and the loss of Δ = 0 no longer
    /// asks it to ignore the past
    Encoder,
}

/// `model.forecast.init`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum ForecastInit {
    /// every forecast starts at F_{t+k} = F_t (the Swin half of `proj_out` zero, the skip half
    /// the identity, zero bias): an untrained forecaster equals the last-seen frame and learns
    /// the change
    Copy,
    /// tch's Kaiming-uniform linear init, under which the recursion's feature scale grows with
    /// every step (docs/architecture.md has what 40 smoke steps give with each)
    #[default]
    Default,
}

impl Default for ForecastConfig {
    fn default() -> Self {
        Self {
            embed_dim: 96,
            depth: 2,
            num_heads: vec![3, 6, 12, 24],
            init: ForecastInit::Default,
            current_frame: CurrentFrame::Temporal,
            reading_grad: 1.0,
        }
    }
}

#[derive(Debug)]
struct ForecastScale {
    proj_in: nn::Linear,
    blocks: Vec<SwinTransformerBlock>,
    proj_out: nn::Linear,
}

impl ForecastScale {
    fn new(p: nn::Path, c: i64, heads: i64, cfg: &ForecastConfig) -> Self {
        let e = cfg.embed_dim;
        let bcfg = BlockConfig::new(e, heads);
        let proj_out = nn::linear(&p / "proj_out", e + c, c, Default::default());
        if cfg.init == ForecastInit::Copy {
            // input cat[swin (E), F_t (C)] -> F_t
            crate::model::layers::select_input_init(&proj_out, e, 1.0);
        }
        Self {
            proj_in: nn::linear(&p / "proj_in", c, e, Default::default()),
            blocks: (0..cfg.depth)
                .map(|j| SwinTransformerBlock::new(&p / "blocks" / j, &bcfg, j % 2 == 1, 0.0))
                .collect(),
            proj_out,
        }
    }

    /// One step: `prev` F_{t+k-1}, `skip_t` F_t as tokens `[B, H*W, C]` -> F_{t+k} tokens.
    fn step(&self, prev: &Tensor, skip_t: &Tensor, h: i64, w: i64, train: bool) -> Tensor {
        let mut x = self.proj_in.forward(prev); // [B, H*W, E]
        for blk in &self.blocks {
            x = blk.forward_tokens_t(&x, h, w, None, train);
        }
        self.proj_out.forward(&Tensor::cat(&[&x, skip_t], 2)) // [B, H*W, E+C] -> [B, H*W, C]
    }
}

/// The forecasting module over all scales.
#[derive(Debug)]
pub struct ForecastModule {
    scales: Vec<ForecastScale>,
    reading_grad: f64,
}

impl ForecastModule {
    pub fn new(p: nn::Path, channels: &[i64], cfg: &ForecastConfig) -> Self {
        let scales = channels
            .iter()
            .enumerate()
            .map(|(s, &c)| {
                ForecastScale::new(
                    &p / s,
                    c,
                    cfg.num_heads[s.min(cfg.num_heads.len() - 1)],
                    cfg,
                )
            })
            .collect();
        Self {
            scales,
            reading_grad: cfg.reading_grad,
        }
    }

    /// `model.forecast.reading_grad`
    pub fn reading_grad(&self) -> f64 {
        self.reading_grad
    }

    /// Features of every horizon Δ ≥ 0 in `horizons` (any order; Δ = 0 is `f_t`; a Δ < 0 is left
    /// to the caller, `task_decoders::frame_readings`).
    ///
    /// # Shapes
    /// `f_t`: per scale `[B, C_s, H_s, W_s]` -> Δ -> per scale `[B, C_s, H_s, W_s]`
    pub fn forward_t(
        &self,
        f_t: &[Tensor],
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, Vec<Tensor>> {
        let max = horizons.iter().copied().max().unwrap_or(0);
        let mut out = BTreeMap::new();
        if horizons.contains(&0) {
            out.insert(0, f_t.iter().map(|t| t.shallow_clone()).collect());
        }
        // the forecasts' gradient into F_t scaled by `reading_grad` (values unchanged)
        let a = self.reading_grad;
        let scaled = |t: &Tensor| {
            if a >= 1.0 {
                t.shallow_clone()
            } else if a <= 0.0 {
                t.detach()
            } else {
                t * a + t.detach() * (1.0 - a)
            }
        };
        let skips: Vec<(Tensor, i64, i64)> =
            f_t.iter().map(|t| nchw_to_tokens(&scaled(t))).collect();
        let mut prev: Vec<Tensor> = skips.iter().map(|s| s.0.shallow_clone()).collect();
        for k in 1..=max {
            prev = self
                .scales
                .iter()
                .zip(&skips)
                .zip(&prev)
                .map(|((m, (s, h, w)), p)| m.step(p, s, *h, *w, train))
                .collect();
            if horizons.contains(&k) {
                let maps = prev
                    .iter()
                    .zip(&skips)
                    .map(|(x, (_, h, w))| tokens_to_nchw(x, *h, *w))
                    .collect();
                out.insert(k, maps);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// A two-scale module (8 and 16 channels, embed 12) and features for it.
    fn small(init: ForecastInit) -> (nn::VarStore, ForecastModule, Vec<Tensor>) {
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = ForecastConfig {
            embed_dim: 12,
            depth: 2,
            num_heads: vec![3, 6],
            init,
            current_frame: CurrentFrame::Temporal,
            reading_grad: 1.0,
        };
        let m = ForecastModule::new(vs.root(), &[8, 16], &cfg);
        let f = vec![
            Tensor::randn([2, 8, 6, 10], (Kind::Float, Device::Cpu)),
            Tensor::randn([2, 16, 3, 5], (Kind::Float, Device::Cpu)),
        ];
        (vs, m, f)
    }

    #[test]
    fn copy_init_forecasts_the_last_frame_until_trained() {
        let (_vs, m, f) = small(ForecastInit::Copy);
        let out = tch::no_grad(|| m.forward_t(&f, &[1, 5], false));
        for k in [1, 5] {
            for (a, b) in out[&k].iter().zip(&f) {
                assert!(a.allclose(b, 1e-6, 1e-6, false));
            }
        }
    }

    #[test]
    fn recursive_horizons_share_weights_and_shapes() {
        let (vs, m, f) = small(ForecastInit::Default);
        let out = m.forward_t(&f, &[0, 1, 3], false);
        assert_eq!(out.keys().copied().collect::<Vec<_>>(), vec![0, 1, 3]);
        assert!(out[&0][0].equal(&f[0]));
        assert_eq!(out[&3][1].size(), vec![2, 16, 3, 5]);
        // recursion: applying one step to F_{t+1} gives F_{t+2}; F_{t+3} = step(F_{t+2})
        let two = m.forward_t(&f, &[2], false);
        let three_from_two = {
            let skips: Vec<_> = f.iter().map(nchw_to_tokens).collect();
            let (p0, h, w) = nchw_to_tokens(&two[&2][0]);
            tokens_to_nchw(&m.scales[0].step(&p0, &skips[0].0, h, w, false), h, w)
        };
        let d = (three_from_two - &out[&3][0]).abs().max().double_value(&[]);
        assert!(d < 1e-5, "{d}");
        let names = vs.variables();
        assert!(names.contains_key("0.proj_in.weight") && names.contains_key("1.proj_out.weight"));
        assert!(names.contains_key("1.blocks.1.attn.relative_position_bias_table"));
    }
}
