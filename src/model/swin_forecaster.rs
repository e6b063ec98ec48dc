//! The Swin forecaster trunk shared by PDCast, both branches of [Depth + PS](+) and the Oracle
//! (Hurtado, Mohan, Valada, "Panoptic-Depth Forecasting", §III-A/B and "Baselines"):
//!
//! past frames `[B, T, 3, H, W]` -> Swin-T per frame (`encoder`) -> spatio-temporal module
//! (`temporal`) -> F_t -> recursive forecasting (`forecast`) -> F_{t+Δ} -> adapter to the CoDEPS
//! decoder widths (`adapter`): five decoder-ready maps per horizon.
//!
//! Built at the path it is given, so PDCast's names (`encoder.*`, `temporal.*`, `forecast.*`,
//! `adapter.*`) and [Depth + PS](+)'s (`depth.encoder.*`, `panoptic.encoder.*`, …) come from one
//! place. The single-frame configuration (`SwinForecaster::single_frame`, the Oracle) has no
//! `temporal` / `forecast` modules: encoder + adapter on each frame it is given.
use crate::model::adapter::FeatureAdapter;
use crate::model::config::ModelConfig;
use crate::model::forecast::{CurrentFrame, ForecastModule};
use crate::model::swin::SwinTransformer;
use crate::model::task::normalize_imagenet;
use crate::model::task_decoders::{frame_readings, Stacked};
use crate::model::temporal::TemporalModule;
use std::collections::BTreeMap;
use tch::nn;
use tch::Tensor;

/// Temporal + forecasting modules of the multi-frame configuration.
#[derive(Debug)]
struct Forecasting {
    temporal: TemporalModule,
    forecast: ForecastModule,
    past: i64,
    current: CurrentFrame,
}

/// Swin-T encoder (+ temporal and forecasting modules) + adapter.
#[derive(Debug)]
pub struct SwinForecaster {
    encoder: SwinTransformer,
    forecasting: Option<Forecasting>,
    adapter: FeatureAdapter,
}

impl SwinForecaster {
    /// The forecasting trunk over `past` = k frames.
    pub fn new(p: &nn::Path, cfg: &ModelConfig, past: i64) -> Self {
        let encoder = SwinTransformer::new(p / "encoder", &cfg.encoder);
        let ch = encoder.out_channels().to_vec();
        let temporal = TemporalModule::new(
            p / "temporal",
            &ch,
            &cfg.encoder.num_heads,
            past,
            &cfg.temporal,
        );
        let forecast = ForecastModule::new(p / "forecast", &ch, &cfg.forecast);
        let adapter = FeatureAdapter::new(p / "adapter", &ch, cfg.decoder_channels);
        Self {
            encoder,
            forecasting: Some(Forecasting {
                temporal,
                forecast,
                past,
                current: cfg.forecast.current_frame,
            }),
            adapter,
        }
    }

    /// The single-frame configuration (Oracle): encoder + adapter, no temporal / forecasting.
    pub fn single_frame(p: &nn::Path, cfg: &ModelConfig) -> Self {
        let encoder = SwinTransformer::new(p / "encoder", &cfg.encoder);
        let adapter =
            FeatureAdapter::new(p / "adapter", encoder.out_channels(), cfg.decoder_channels);
        Self {
            encoder,
            forecasting: None,
            adapter,
        }
    }

    /// Widths of the five maps it produces (strides 2..32).
    pub fn out_channels(&self) -> [i64; 5] {
        self.adapter.out_channels()
    }

    /// `model.forecast.reading_grad` (1 in the single-frame configuration).
    pub fn reading_grad(&self) -> f64 {
        self.forecasting
            .as_ref()
            .map_or(1.0, |f| f.forecast.reading_grad())
    }

    /// k past frames it reads (1 in the single-frame configuration).
    pub fn past_frames(&self) -> i64 {
        self.forecasting.as_ref().map_or(1, |f| f.past)
    }

    /// Swin features of each frame on its own (the per-frame half of the streaming split).
    ///
    /// # Shapes
    /// `frames`: `[N, 3, H, W]` in [0, 1] -> per scale `[N, C_s, H/s, W/s]`, s = 4..32
    pub fn encode_frames(&self, frames: &Tensor, train: bool) -> Vec<Tensor> {
        self.encoder.forward_t(&normalize_imagenet(frames), train)
    }

    /// Forecast from per-frame features: the five adapted maps of every Δ in `horizons` (Δ = 0
    /// is F_t, or frame t's own features under `forecast.current_frame: encoder`; a reading term
    /// Δ < 0 is frame t+Δ's own features, [`frame_readings`]), stacked horizon-major in
    /// ascending Δ ([`Stacked`]); the adapter runs once for all horizons.
    ///
    /// # Shapes
    /// `per_scale`: `[B, T, C_s, H/s, W/s]` (T = k, oldest first) -> five maps
    /// `[K·B, out_i, H/2^(i+1), W/2^(i+1)]`
    pub fn forward_encoded(&self, per_scale: &[Tensor], horizons: &[i64], train: bool) -> Stacked {
        let Some(fc) = &self.forecasting else {
            // single-frame configuration: the last frame's features serve every horizon
            let last: Vec<Tensor> = per_scale
                .iter()
                .map(|f| f.select(1, f.size()[1] - 1))
                .collect();
            let maps = self.adapter.forward(&last);
            let mut hs = horizons.to_vec();
            hs.sort_unstable();
            hs.dedup();
            let k = hs.len() as i64;
            let maps = maps.iter().map(|m| m.repeat([k, 1, 1, 1])).collect();
            return Stacked { horizons: hs, maps };
        };
        // read from the frames themselves: the reading terms, and Δ = 0 under
        // `current_frame: encoder`; the rest from the spatio-temporal F_t
        let own = |h: i64| h < 0 || (h == 0 && fc.current == CurrentFrame::Encoder);
        let (read, ahead): (Vec<i64>, Vec<i64>) = horizons.iter().copied().partition(|&h| own(h));
        let mut maps = if ahead.is_empty() {
            BTreeMap::new()
        } else {
            let f_t = fc.temporal.forward_t(per_scale, train);
            fc.forecast.forward_t(&f_t, &ahead, train)
        };
        maps.extend(frame_readings(per_scale, &read));
        let future = Stacked::from_map(maps);
        Stacked {
            maps: self.adapter.forward(&future.maps),
            horizons: future.horizons,
        }
    }

    /// Single-frame maps of each frame separately (the Oracle on its target frames), stacked
    /// frame-major: rows `j·B..(j+1)·B` are frame j.
    ///
    /// # Shapes
    /// `per_scale`: `[B, K, C_s, H/s, W/s]` -> five maps `[K·B, out_i, H/2^(i+1), W/2^(i+1)]`
    pub fn per_frame_stacked(&self, per_scale: &[Tensor]) -> Vec<Tensor> {
        let flat: Vec<Tensor> = per_scale
            .iter()
            .map(|f| f.transpose(0, 1).flatten(0, 1))
            .collect();
        self.adapter.forward(&flat)
    }
}
