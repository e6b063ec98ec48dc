//! `pdcast eval` as a library call: run a trained forecaster over the validation split of a
//! config, post-process every horizon, and score it together with the last-seen-frame baseline
//! (the Δ = 0 prediction copied to every horizon: the paper's "Last seen frame" row).
use super::column::{Column, EvalSample};
use super::depth::DepthConfig;
use super::forecast::{ForecastMetrics, ForecastReport, MetricsConfig};
use super::native::{forecast_at, ScoreResolution};
use super::postprocess::{panoptic_fusion, PanopticPrediction};
use super::score::write_frame_pngs;
use crate::config::Config;
use crate::config::PostProcessConfig;
use crate::data::batch::{collate, Batch};
use crate::data::labels::LabelSet;
use crate::data::loader::{Loader, LoaderState};
use crate::data::pipeline::{build_dataset_with, loader_options, PdDataset, Role};
use crate::model::depth_decoder::disp_to_depth;
use crate::model::stream::FeatureCache;
use crate::model::task::{model_frames, ForecastTask, Forecaster, HorizonOutputs};
use crate::progress::Progress;
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::Tensor;

/// Settings of [`evaluate`].
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub post: PostProcessConfig,
    pub depth: DepthConfig,
    /// evaluate at most this many samples; 0 = the whole split
    pub max_samples: usize,
    /// write every scored frame as the PNGs of docs/formats.md:
    /// `DIR/gt/t+Δ/<stem>_{panoptic,depth}.png` and `DIR/pred/t+Δ/...` (the model's
    /// post-processed forecast, un-scaled depth), so that `pdcast score --gt DIR/gt --pred
    /// DIR/pred` re-scores them
    pub save: Option<PathBuf>,
    /// encode each distinct frame once and reuse its features in every window that holds it
    /// (`model::stream::FeatureCache`); off recomputes every window (`eval --no-feature-cache`)
    pub feature_cache: bool,
    /// score at the feed size or at the GT's native size (`metrics::native`)
    pub resolution: ScoreResolution,
}

/// The scores on the target frames that every horizon scored (see [`ForecastMetrics::common`]).
#[derive(Debug)]
pub struct CommonOutcome {
    pub frames: usize,
    pub model: ForecastReport,
    pub last_seen: ForecastReport,
}

/// How many entries of an entry-defined split a batch group scored.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupEntries {
    pub horizons: Vec<i64>,
    /// samples the group kept (after `sample_stride`)
    pub kept: usize,
    /// anchors the split listed for it
    pub listed: usize,
}

/// Scores of a model and of its last-seen-frame baseline.
#[derive(Debug)]
pub struct EvalOutcome {
    pub model: ForecastReport,
    pub last_seen: ForecastReport,
    pub samples: usize,
    pub seconds: f64,
    /// the first validation sample, for `eval`'s picture
    pub first: Option<EvalSample>,
    /// the validation data's batch groups, kept and dropped samples
    pub groups: Vec<String>,
    /// the same as numbers, per batch group
    pub entries: Vec<GroupEntries>,
    /// None unless some horizon scored a frame another did not
    pub common: Option<CommonOutcome>,
}

/// Sample 0 of `b` with the forecasts `out` of its horizons, on the CPU, its depth drawn as
/// `depth` scores it.
fn first_sample(b: &Batch, out: &BTreeMap<i64, Forecast>, depth: &DepthConfig) -> EvalSample {
    let imgs = b.images.get(0);
    let inputs = (0..imgs.size()[0])
        .map(|i| imgs.get(i).to_device(tch::Device::Cpu))
        .collect();
    let columns = b
        .targets
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let f = &out[&t.horizon];
            Column::new(t.horizon, f.panoptic.panoptic.get(0), f.depth.get(0))
                .with_gt(b, k)
                .median_scaled(depth)
                .to_cpu()
        })
        .collect();
    EvalSample { inputs, columns }
}

/// What a forecaster predicts for one horizon, post-processed.
#[derive(Debug)]
pub struct Forecast {
    pub panoptic: PanopticPrediction,
    /// `[B, 1, H, W]` metres
    pub depth: Tensor,
}

/// Forward (no grad, eval mode) and post-process every horizon.
///
/// # Shapes
/// `images` `[B, T, 3, H, W]` in [0, 1] -> per Δ: panoptic `[B, H, W]`, depth `[B, 1, H, W]`.
pub fn forecast(
    model: &dyn Forecaster,
    images: &Tensor,
    horizons: &[i64],
    labels: LabelSet,
    post: &PostProcessConfig,
) -> BTreeMap<i64, Forecast> {
    let out = tch::no_grad(|| model.forward_t(images, horizons, false));
    postprocess(model, &out, labels, post)
}

/// Post-process raw outputs of `model`: panoptic fusion and disparity -> depth per horizon.
pub fn postprocess(
    model: &dyn Forecaster,
    out: &BTreeMap<i64, HorizonOutputs>,
    labels: LabelSet,
    post: &PostProcessConfig,
) -> BTreeMap<i64, Forecast> {
    postprocess_with(model.depth_range(), out, labels, post)
}

/// [`postprocess`] for a model whose depth range is `(min_d, max_d)`.
pub fn postprocess_with(
    (min_d, max_d): (f64, f64),
    out: &BTreeMap<i64, HorizonOutputs>,
    labels: LabelSet,
    post: &PostProcessConfig,
) -> BTreeMap<i64, Forecast> {
    let _g = tch::no_grad_guard();
    out.iter()
        .map(|(&h, o)| {
            let panoptic = panoptic_fusion(&o.semantic, &o.center, &o.offset, labels, post);
            let depth = disp_to_depth(&o.disp[0], min_d, max_d).1;
            (h, Forecast { panoptic, depth })
        })
        .collect()
}

/// One frame's file stem: the sample name with `/` as `_`.
pub fn frame_stem(name: &str) -> String {
    name.replace(['/', '\\'], "_")
}

/// Write GT and forecast of every sample of a batch at horizon `h` (see [`EvalOptions::save`]).
fn save_frames(
    dir: &Path,
    h: i64,
    names: &[String],
    labels: LabelSet,
    gt_panoptic: &Tensor,
    gt_depth: &Tensor,
    f: &Forecast,
) -> Result<()> {
    let nc = labels.num_classes() as i64;
    for (i, name) in names.iter().enumerate() {
        let stem = frame_stem(name);
        let i = i as i64;
        for (who, pan, dep) in [
            ("gt", gt_panoptic.get(i), gt_depth.get(i).get(0)),
            ("pred", f.panoptic.panoptic.get(i), f.depth.get(i).get(0)),
        ] {
            let d = dir.join(who).join(format!("t+{h}"));
            write_frame_pngs(&d, &stem, &pan, &dep, nc)?;
        }
    }
    Ok(())
}

/// Evaluate `task` on the validation split of `cfg.data` (see the module doc), showing nothing.
pub fn evaluate(cfg: &Config, task: &ForecastTask, opts: &EvalOptions) -> Result<EvalOutcome> {
    evaluate_with(cfg, task, opts, &Progress::hidden())
}

/// The validation data [`evaluate`] reads (its `len()`, capped by `max_samples`, is what it
/// scores).
pub fn eval_dataset(cfg: &Config, resolution: ScoreResolution) -> Result<PdDataset> {
    let native = resolution == ScoreResolution::Native;
    build_dataset_with(&cfg.data, Role::Val, native).context("evaluation data (data.val_split)")
}

/// [`evaluate`], each scored batch's samples added to `progress`.
pub fn evaluate_with(
    cfg: &Config,
    task: &ForecastTask,
    opts: &EvalOptions,
    progress: &Progress,
) -> Result<EvalOutcome> {
    let _g = tch::no_grad_guard();
    let t0 = Instant::now();
    let labels = cfg.data.label_set;
    let ds = eval_dataset(cfg, opts.resolution).map(std::sync::Arc::new)?;
    let groups = ds.describe_groups();
    let entries = ds
        .summary()
        .iter()
        .enumerate()
        .map(|(g, (_, kept, st))| GroupEntries {
            horizons: ds.plan(g).map_or_else(Vec::new, |p| p.horizons.clone()),
            kept: *kept,
            listed: st.candidates,
        })
        .collect();
    let loader = Loader::new(ds, loader_options(&cfg.data, Role::Val, cfg.seed));
    let mcfg = MetricsConfig::new(labels, opts.depth);
    let mut scorer = Scorer::new(mcfg, opts.save.clone());
    let dev = task.vs.device();
    let mut samples = 0usize;
    let mut cache = opts.feature_cache.then(FeatureCache::new);
    let mut first = None;
    for batch in loader.epoch(LoaderState::default()) {
        let mut batch = batch?;
        if opts.max_samples > 0 {
            batch.truncate(opts.max_samples.saturating_sub(samples));
            if batch.is_empty() {
                break;
            }
        }
        let b = collate(&batch, dev)?;
        let mut wanted = b.horizons();
        wanted.push(0);
        wanted.sort_unstable();
        wanted.dedup();
        // the past frames, or for the Oracle the frames t+Δ themselves
        let frames = model_frames(task.model.as_ref(), &b, &wanted)?;
        let model = task.model.as_ref();
        let raw = match cache.as_mut() {
            Some(c) => c.forecast(model, &frames, &wanted),
            None => tch::no_grad(|| model.forward_t(&frames, &wanted, false)),
        };
        let out = postprocess(model, &raw, labels, &opts.post);
        if first.is_none() {
            first = Some(first_sample(&b, &out, &opts.depth));
        }
        let how = Scoring {
            resolution: opts.resolution,
            depth_range: model.depth_range(),
            post: opts.post,
        };
        scorer.batch(&b, &raw, &out, &how)?;
        samples += b.size();
        progress.inc(b.size() as u64);
        if opts.max_samples > 0 && samples >= opts.max_samples {
            break;
        }
    }
    anyhow::ensure!(
        samples > 0,
        "evaluation: the validation split has no sample"
    );
    let common = scorer
        .model
        .common()
        .zip(scorer.last.common())
        .map(|(m, l)| CommonOutcome {
            frames: m.frames,
            model: m.report,
            last_seen: l.report,
        });
    Ok(EvalOutcome {
        model: scorer.model.compute(),
        last_seen: scorer.last.compute(),
        samples,
        seconds: t0.elapsed().as_secs_f64(),
        first,
        groups,
        entries,
        common,
    })
}

/// One horizon's GT of some images of a batch, at the size it is scored at.
struct GtView<'a> {
    horizon: i64,
    /// the samples' names (the saved files' stems)
    names: &'a [String],
    /// the target frames' names (to match frames across horizons)
    targets: &'a [String],
    /// `[N, H, W]`
    panoptic: Option<&'a Tensor>,
    /// `[N, 1, H, W]`
    depth: &'a Tensor,
}

/// How a batch is scored besides the metrics' own config.
#[derive(Debug, Clone, Copy)]
pub struct Scoring {
    pub resolution: ScoreResolution,
    /// the model's (min, max) depth
    pub depth_range: (f64, f64),
    pub post: PostProcessConfig,
}

/// The model's and the last-seen frame's evaluators, and where scored frames are saved: what
/// [`evaluate`] fills batch by batch.
pub struct Scorer {
    pub model: ForecastMetrics,
    /// the t+0 forecast copied to every horizon
    pub last: ForecastMetrics,
    save: Option<PathBuf>,
}

impl Scorer {
    pub fn new(cfg: MetricsConfig, save: Option<PathBuf>) -> Self {
        Scorer {
            model: ForecastMetrics::new(cfg.clone()),
            last: ForecastMetrics::new(cfg),
            save,
        }
    }

    /// Score one batch: `raw` are the model's outputs for `b` (horizon 0 among them), `out`
    /// the same post-processed at the feed size.
    pub fn batch(
        &mut self,
        b: &Batch,
        raw: &BTreeMap<i64, HorizonOutputs>,
        out: &BTreeMap<i64, Forecast>,
        how: &Scoring,
    ) -> Result<()> {
        let labels = self.model.cfg.labels;
        for t in &b.targets {
            let h = t.horizon;
            match how.resolution {
                ScoreResolution::Feed => {
                    let gt = GtView {
                        horizon: h,
                        names: &b.names,
                        targets: &t.names,
                        panoptic: t.panoptic.as_ref().map(|p| &p.panoptic),
                        depth: &t.depth,
                    };
                    self.add(&gt, &out[&h], &out[&0])?;
                }
                ScoreResolution::Native => {
                    let native = t.native.as_ref().with_context(|| {
                        format!("batch {:?}: no native-size GT to score at", b.names)
                    })?;
                    for (i, g) in native.iter().enumerate() {
                        let size = (g.depth.size()[2], g.depth.size()[3]);
                        let at = |h: i64| {
                            let range = how.depth_range;
                            forecast_at(&raw[&h], i as i64, size, range, labels, &how.post)
                        };
                        let gt = GtView {
                            horizon: h,
                            names: &b.names[i..=i],
                            targets: &t.names[i..=i],
                            panoptic: g.panoptic.as_ref(),
                            depth: &g.depth,
                        };
                        let f = at(h);
                        // at t+0 the forecast is the copied frame: upsample and fuse it once
                        let last = if h == 0 { None } else { Some(at(0)) };
                        self.add(&gt, &f, last.as_ref().unwrap_or(&f))?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Score forecast `f` and the copied frame t `last` against `gt`.
    fn add(&mut self, gt: &GtView, f: &Forecast, last: &Forecast) -> Result<()> {
        let h = gt.horizon;
        if let (Some(dir), Some(pan)) = (&self.save, gt.panoptic) {
            save_frames(dir, h, gt.names, self.model.cfg.labels, pan, gt.depth, f)?;
        }
        for (m, f) in [(&mut self.model, f), (&mut self.last, last)] {
            m.update(
                h,
                gt.targets,
                gt.panoptic,
                &f.panoptic.panoptic,
                gt.depth,
                &f.depth,
            )
            .with_context(|| format!("batch {:?}", gt.names))?;
        }
        Ok(())
    }
}
