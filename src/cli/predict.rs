//! `pdcast predict --config CFG --checkpoint CKPT --frames F1 F2 F3 F4 --out DIR`: forecast
//! from past frames (oldest first). Writes, per horizon, `DIR/t+Δ/<stem>_panoptic.png` and
//! `<stem>_depth.png` in the encodings of docs/formats.md at the input images' resolution (panoptic
//! resized nearest, depth bilinear; `<stem>` = the last frame's file stem, so DIR can be scored
//! against a GT folder), and `DIR/grid.png`, the labelled picture at feed size (`viz::labelled_grid`:
//! the inputs t−3..t on top, per horizon a panoptic and a depth row, a depth colour bar and the
//! class legend; no GT rows, predict has no GT).
use super::forecast_io::{
    check_same_size, load_forecaster, read_feed_frame, stem_of, write_horizons, ForecastRunArgs,
    Forecaster,
};
use crate::metrics::evaluate::forecast;
use crate::metrics::score::{encode_rgb8, DEPTH_SUFFIX, PANOPTIC_SUFFIX};
use crate::util::atomic_write;
use crate::viz::labelled_grid_every;
use anyhow::{bail, Result};
use std::path::PathBuf;
use tch::Tensor;

#[derive(clap::Args, Debug)]
pub struct PredictArgs {
    #[command(flatten)]
    pub run: ForecastRunArgs,
    /// the past frames t−(k−1)s .. t, oldest first, k = the model's `data.past_frames`, s video
    /// frames apart (s = the config's `data.frame_stride`, 1 but for Cityscapes' 3; outputs are
    /// then named t+Δ·s) (PNG or JPEG, all the same size); when more are given than the model
    /// reads, the newest are used
    #[arg(long, num_args = 1.., required = true)]
    pub frames: Vec<PathBuf>,
}

pub fn run(args: &PredictArgs) -> Result<()> {
    let _g = tch::no_grad_guard();
    let Forecaster {
        feed,
        post,
        cfg,
        task,
        lock: _lock,
    } = load_forecaster(&args.run)?;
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
    let every = feed.data.frame_stride.max(1) as i64;
    let cols = write_horizons(&args.run.out, &horizons, every, &stem, &out, native, labels)?;
    let grid = labelled_grid_every(&frames, every, &cols, labels, task.model.depth_range());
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
