//! `pdcast predict --config CFG --checkpoint CKPT --frames F1 F2 F3 F4 --out DIR`: forecast
//! from past frames (oldest first). Writes, per horizon, `DIR/t+Δ/<stem>_panoptic.png` and
//! `<stem>_depth.png` in the encodings of docs/formats.md at the input images' resolution (panoptic
//! resized nearest, depth bilinear; `<stem>` = the last frame's file stem, so DIR can be scored
//! against a GT folder), and `DIR/grid.png`, the labelled picture at feed size (`viz::labelled_grid`:
//! the inputs t−3..t on top, per horizon a panoptic and a depth row, a depth colour bar and the
//! class legend; no GT rows, predict has no GT).
use crate::config::Config;
use crate::config::PostProcessConfig;
use crate::data::augment::resize_image;
use crate::data::io::read_rgb8;
use crate::data::labels::LabelSet;
use crate::metrics::evaluate::{forecast, Forecast};
use crate::metrics::score::{encode_rgb8, write_frame_pngs, DEPTH_SUFFIX, PANOPTIC_SUFFIX};
use crate::model::registry::load_checkpoint_task;
use crate::model::task::FrameInput;
use crate::util::atomic_write;
use crate::viz::{labelled_grid, Column};
use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor};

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
}

#[derive(clap::Args, Debug)]
pub struct PredictArgs {
    #[command(flatten)]
    pub run: ForecastRunArgs,
    /// the past frames t-3 .. t, oldest first (PNG or JPEG, all the same size); when more are
    /// given than the model reads, the newest ones are used
    #[arg(long, num_args = 1.., required = true)]
    pub frames: Vec<PathBuf>,
}

/// Loads the checkpoint of `predict` / `stream`: the feed config (with `sets` applied), its
/// post-processing and a model that forecasts from past frames (the Oracle, which reads the
/// targets themselves, is refused).
pub(crate) fn load_forecaster(
    a: &ForecastRunArgs,
    sets: &[String],
) -> Result<(
    Config,
    PostProcessConfig,
    Config,
    crate::model::task::ForecastTask,
)> {
    let (config, checkpoint) = (&a.config, &a.checkpoint);
    let feed = Config::load(config, sets)?;
    if !checkpoint.is_file() {
        bail!("{}: no such checkpoint file", checkpoint.display());
    }
    crate::util::check_output_dir(&a.out).context("--out")?;
    let (cfg, task) = load_checkpoint_task(checkpoint, &[])?;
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
    Ok((feed, post, cfg, task))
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

/// Writes the PNG pair of every horizon (below) and returns the picture's columns.
pub(crate) fn write_horizons(
    out: &Path,
    horizons: &[i64],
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
            write_horizon(out, h, stem, f, native, labels)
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
    Ok(Column {
        horizon: h,
        panoptic: f.panoptic.panoptic.get(0).to_device(Device::Cpu),
        depth: f.depth.get(0).to_device(Device::Cpu),
        gt_image: None,
        gt_panoptic: None,
        gt_depth: None,
    })
}

/// A file's stem (`frame` when it has none).
pub(crate) fn stem_of(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "frame".into())
}

pub fn run(args: &PredictArgs) -> Result<()> {
    let _g = tch::no_grad_guard();
    let (feed, post, cfg, task) = load_forecaster(&args.run, &[])?;
    let t = task.model.past_frames() as usize;
    if args.frames.len() < t {
        bail!(
            "--frames: {} files given, the model reads {t} past frames",
            args.frames.len()
        );
    }
    // Extra leading frames are allowed: the model reads the newest `t`.
    let used = &args.frames[args.frames.len() - t..];
    let mut frames = Vec::new();
    let mut native = (0, 0);
    for (i, f) in used.iter().enumerate() {
        let (img, size) = read_feed_frame(f, feed.data.resize)?;
        if i == 0 {
            native = size;
        }
        check_same_size(f, size, (&used[0], native))?;
        frames.push(img);
    }
    let dev = task.vs.device();
    let images = Tensor::stack(&frames, 0).unsqueeze(0).to_device(dev); // [1, T, 3, H, W]
    let horizons = feed.data.horizons.clone();
    let labels = cfg.data.label_set;
    let out = forecast(task.model.as_ref(), &images, &horizons, labels, &post);
    let stem = stem_of(&used[t - 1]);
    let cols = write_horizons(&args.run.out, &horizons, &stem, &out, native, labels)?;
    let grid = labelled_grid(&frames, &cols, labels, task.model.depth_range());
    let pic = crate::viz::to_picture("grid", &grid)?;
    let grid_path = args.run.out.join("grid.png");
    atomic_write(&grid_path, &encode_rgb8(pic.height, pic.width, &pic.rgb)?)?;
    println!(
        "predict: horizons {:?} -> {}/t+Δ/{stem}{{{PANOPTIC_SUFFIX},{DEPTH_SUFFIX}}}; picture {}",
        horizons,
        args.run.out.display(),
        grid_path.display()
    );
    Ok(())
}
