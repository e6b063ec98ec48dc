//! The engine's view of a forecaster: [`Task`] for [`ForecastTask`]. A step collates the
//! samples, runs the forward pass and the per-horizon losses (`model/task.rs`) and, when asked,
//! draws the TensorBoard pictures (`viz`); validation is `pdcast eval`'s evaluator (`metrics`).
//! Kept on the trainer's side so that `model/` imports neither `metrics/` nor `viz`.
use crate::config::Config;
use crate::data::batch::collate;
use crate::data::sample::Sample;
use crate::metrics::depth::DepthConfig;
use crate::metrics::evaluate::{evaluate, EvalOptions};
use crate::model::task::ForecastTask;
use crate::train::{StepOutput, Task};
use anyhow::Result;
use tch::nn;

impl Task for ForecastTask {
    type Sample = Sample;

    /// PDC-Q (mean and per horizon), PQ and RMSE on the first `train.val_samples` of the val
    /// split, post-processed as `pdcast eval` does (median scaling unless depth is supervised).
    fn validate(&self, cfg: &Config) -> Result<Vec<(String, f64)>> {
        let depth = DepthConfig::for_run(cfg);
        let opts = EvalOptions {
            save: None,
            post: cfg.postprocess,
            depth,
            max_samples: cfg.train.val_samples,
            feature_cache: true,
            // validation watches training at the feed size; `eval` scores the tables
            resolution: crate::metrics::native::ScoreResolution::Feed,
        };
        // the forecasts are watched; a reading term (Δ < 0) is a training loss, not scored
        let mut scored = cfg.clone();
        scored.data = cfg.data.forecasts_only();
        let out = evaluate(&scored, self, &opts)?;
        let mut v: Vec<(String, f64)> = out.model.scalars().into_iter().collect();
        if let Some(m) = out.model.pdcq_mean() {
            v.insert(0, ("pdcq".to_string(), 100.0 * m)); // percent, like the per-horizon scalars
        }
        Ok(v)
    }

    fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    fn forecast_reading_grad(&self) -> Option<(f64, &[tch::Tensor])> {
        let share = self.model.forecast_reading_grad();
        (share < 1.0).then_some((share, self.reading_weights.as_slice()))
    }

    fn begin_step(&self, step: u64) {
        self.set_step(step);
    }

    fn step(
        &self,
        cfg: &Config,
        samples: Vec<Sample>,
        train: bool,
        want_pictures: bool,
    ) -> Result<StepOutput> {
        let batch = collate(&samples, self.vs.device())?;
        let (losses, out) = self.losses(&batch, train)?;
        let pictures = if want_pictures {
            crate::viz::training_pictures(
                &batch,
                &out,
                self.labels,
                self.model.depth_range(),
                &cfg.postprocess,
                &DepthConfig::for_run(cfg),
            )?
        } else {
            vec![]
        };
        Ok(StepOutput { losses, pictures })
    }
}
