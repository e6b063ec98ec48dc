//! What `predict` and `stream` share: their arguments, loading the checkpoint, reading a frame
//! at feed size, and writing each horizon's PNG pair at the native resolution.
use crate::config::Config;
use crate::config::PostProcessConfig;
use crate::data::augment::resize_image;
use crate::data::io::read_rgb8;
use crate::data::labels::LabelSet;
use crate::metrics::evaluate::Forecast;
use crate::metrics::score::write_frame_pngs;
use crate::model::task::FrameInput;
use crate::run::{load_checkpoint_task, warn_unused_model};
use crate::viz::Column;
use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

/// What `predict` and `stream` share: the model, the feed and the output folder.
#[derive(clap::Args, Debug)]
pub struct ForecastRunArgs {
    /// config giving the feed size (`data.resize`) and the horizons (`data.horizons`); for
    /// `stream` also the dataset whose GT it shows
    #[arg(long)]
    pub config: PathBuf,
    /// checkpoint of a run
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// output folder
    #[arg(long)]
    pub out: PathBuf,
    /// stuff segments below this many pixels become void; default: the config's
    /// `postprocess.stuff_area`
    #[arg(long)]
    pub stuff_area: Option<i64>,
    /// override a key of the config: --set data.horizons=[1,3] (repeatable)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// What [`load_forecaster`] gives `predict` / `stream`.
pub(crate) struct Forecaster {
    /// the feed config (`--config` with `--set` applied)
    pub feed: Config,
    pub post: PostProcessConfig,
    /// the checkpoint's config
    pub cfg: Config,
    pub task: crate::model::task::ForecastTask,
    /// the lock on `--out`, held until the command ends
    pub lock: crate::dir_lock::DirLock,
}

/// Loads the checkpoint of `predict` / `stream`: the feed config (with `sets` applied), its
/// post-processing and a model that forecasts from past frames (the Oracle, which reads the
/// targets themselves, is refused); locks the output folder.
pub(crate) fn load_forecaster(a: &ForecastRunArgs) -> Result<Forecaster> {
    let (config, checkpoint) = (&a.config, &a.checkpoint);
    let feed = Config::load(config, &a.set)?;
    feed.data.check_forecast_horizons()?;
    if !checkpoint.is_file() {
        bail!("{}: no such checkpoint file", checkpoint.display());
    }
    crate::util::check_output_dir(&a.out).context("--out")?;
    // one process per output folder, held by the caller to its end (docs/formats.md, "Errors")
    let lock = crate::dir_lock::lock_dir(&a.out)?;
    crate::temps::clean_output_dir(&a.out)?;
    let (cfg, task) = load_checkpoint_task(checkpoint, &[])?;
    warn_unused_model(config, &a.set, &cfg.model.name, checkpoint)?;
    if task.model.input() == FrameInput::Targets {
        bail!(
            "{}: this model ({}) reads the target frames themselves, not past frames; it has \
             nothing to forecast from --frames (evaluate it with `pdcast eval`)",
            checkpoint.display(),
            cfg.model.name
        );
    }
    let post = PostProcessConfig {
        stuff_area: a.stuff_area.unwrap_or(feed.postprocess.stuff_area),
        ..feed.postprocess
    };
    post.validate().context("--stuff-area")?;
    Ok(Forecaster {
        feed,
        post,
        cfg,
        task,
        lock,
    })
}

/// One input image at feed size: `[3, H, W]` f32 in [0, 1], and its native (H, W).
pub(crate) fn read_feed_frame(path: &Path, feed: [usize; 2]) -> Result<(Tensor, (usize, usize))> {
    let p = read_rgb8(path).with_context(|| format!("{}: not a readable image", path.display()))?;
    let [fh, fw] = feed;
    let rgb = resize_image(&p.data, (p.height, p.width), 3, (fh, fw));
    let t = Tensor::from_slice(&rgb)
        .view([fh as i64, fw as i64, 3])
        .permute([2, 0, 1])
        .to_kind(Kind::Float)
        / 255.0;
    Ok((t, (p.height, p.width)))
}

/// Error unless `native` (of `path`) equals the first frame's size.
pub(crate) fn check_same_size(
    path: &Path,
    native: (usize, usize),
    first: (&Path, (usize, usize)),
) -> Result<()> {
    if native != first.1 {
        bail!(
            "{}: size {}x{} differs from {} ({}x{})",
            path.display(),
            native.1,
            native.0,
            first.0.display(),
            first.1 .1,
            first.1 .0
        );
    }
    Ok(())
}

/// Writes the PNG pair of every horizon (below) and returns the picture's columns. Folders
/// and columns count video frames ahead: horizon Δ of a model that steps `frames_per_step`
/// video frames (`data.frame_stride`) is `t+{Δ·frames_per_step}`.
pub(crate) fn write_horizons(
    out: &Path,
    horizons: &[i64],
    frames_per_step: i64,
    stem: &str,
    fc: &BTreeMap<i64, Forecast>,
    native: (usize, usize),
    labels: LabelSet,
) -> Result<Vec<Column>> {
    horizons
        .iter()
        .map(|&h| {
            let f = fc
                .get(&h)
                .with_context(|| format!("the model gave no output for horizon {h}"))?;
            write_horizon(out, h * frames_per_step, stem, f, native, labels)
        })
        .collect()
}

/// Writes the PNG pair of one horizon at the native resolution (docs/formats.md:
/// `OUT/t+Δ/<stem>_{panoptic,depth}.png`) and returns the picture column (feed size, CPU).
fn write_horizon(
    out: &Path,
    h: i64,
    stem: &str,
    f: &Forecast,
    native: (usize, usize),
    labels: LabelSet,
) -> Result<Column> {
    let (nh, nw) = (native.0 as i64, native.1 as i64);
    let pan = f
        .panoptic
        .panoptic
        .to_kind(Kind::Float)
        .unsqueeze(1)
        .upsample_nearest2d([nh, nw], None, None)
        .squeeze_dim(1);
    let dep = f.depth.upsample_bilinear2d([nh, nw], false, None, None);
    write_frame_pngs(
        &out.join(format!("t+{h}")),
        stem,
        &pan.get(0).round(),
        &dep.get(0).get(0),
        labels.num_classes() as i64,
    )?;
    Ok(Column::new(h, f.panoptic.panoptic.get(0), f.depth.get(0)).to_cpu())
}

/// A file's stem (`frame` when it has none).
pub(crate) fn stem_of(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "frame".into())
}

/// The frame name a dataset's samples use for an image file: its stem without the Cityscapes
/// (and Cityscapes-DVPS) image suffix `_leftImg8bit`.
pub(crate) fn frame_name(path: &Path) -> String {
    let stem = stem_of(path);
    match stem.strip_suffix("_leftImg8bit") {
        Some(s) if !s.is_empty() => s.to_string(),
        _ => stem,
    }
}
