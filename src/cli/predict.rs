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
use crate::metrics::evaluate::forecast;
use crate::metrics::score::{encode_rgb8, write_frame_pngs, DEPTH_SUFFIX, PANOPTIC_SUFFIX};
use crate::model::registry::load_checkpoint_task;
use crate::model::task::FrameInput;
use crate::util::atomic_write;
use crate::viz::{labelled_grid, Column};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use tch::{Kind, Tensor};

#[derive(clap::Args, Debug)]
pub struct PredictArgs {
    /// config giving the feed size (`data.resize`) and the horizons (`data.horizons`)
    #[arg(long)]
    pub config: PathBuf,
    /// checkpoint of a run
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// the past frames t-3 .. t, oldest first (PNG or JPEG, all the same size); when more are
    /// given than the model reads, the newest ones are used
    #[arg(long, num_args = 1.., required = true)]
    pub frames: Vec<PathBuf>,
    /// output folder
    #[arg(long)]
    pub out: PathBuf,
    /// stuff segments below this many pixels become void; default: the config's
    /// `postprocess.stuff_area`
    #[arg(long)]
    pub stuff_area: Option<i64>,
}

pub fn run(args: &PredictArgs) -> Result<()> {
    let _g = tch::no_grad_guard();
    let feed = Config::load(&args.config, &[])?;
    if !args.checkpoint.is_file() {
        bail!("{}: no such checkpoint file", args.checkpoint.display());
    }
    let (cfg, task) = load_checkpoint_task(&args.checkpoint, &[])?;
    if task.model.input() == FrameInput::Targets {
        bail!(
            "{}: this model ({}) reads the target frames themselves, not past frames; it has \
             nothing to forecast from --frames (evaluate it with `pdcast eval`)",
            args.checkpoint.display(),
            cfg.model.name
        );
    }
    let t = task.model.past_frames() as usize;
    if args.frames.len() < t {
        bail!(
            "--frames: {} files given, the model reads {t} past frames",
            args.frames.len()
        );
    }
    // Extra leading frames are allowed: the model reads the newest `t`.
    let used = &args.frames[args.frames.len() - t..];
    let mut planes = Vec::new();
    for f in used {
        let p = read_rgb8(f).with_context(|| format!("{}: not a readable image", f.display()))?;
        if let Some(first) = planes
            .first()
            .map(|(_, q): &(PathBuf, crate::data::io::Plane<u8>)| (q.height, q.width))
        {
            if (p.height, p.width) != first {
                bail!(
                    "{}: size {}x{} differs from {} ({}x{})",
                    f.display(),
                    p.width,
                    p.height,
                    used[0].display(),
                    first.1,
                    first.0
                );
            }
        }
        planes.push((f.clone(), p));
    }
    let (nh, nw) = (planes[0].1.height, planes[0].1.width);
    let [fh, fw] = feed.data.resize;
    let dev = task.vs.device();
    let frames: Vec<Tensor> = planes
        .iter()
        .map(|(_, p)| {
            let rgb = resize_image(&p.data, (p.height, p.width), 3, (fh, fw));
            Tensor::from_slice(&rgb)
                .view([fh as i64, fw as i64, 3])
                .permute([2, 0, 1])
                .to_kind(Kind::Float)
                / 255.0
        })
        .collect();
    let images = Tensor::stack(&frames, 0).unsqueeze(0).to_device(dev); // [1, T, 3, H, W]
    let horizons = feed.data.horizons.clone();
    let labels = cfg.data.label_set;
    let post = PostProcessConfig {
        stuff_area: args.stuff_area.unwrap_or(feed.postprocess.stuff_area),
        ..feed.postprocess
    };
    post.validate().context("--stuff-area")?;
    let out = forecast(task.model.as_ref(), &images, &horizons, labels, &post);
    let stem = used[t - 1]
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "frame".into());
    let mut cols = vec![];
    for h in &horizons {
        let f = out
            .get(h)
            .with_context(|| format!("the model gave no output for horizon {h}"))?;
        let pan = f
            .panoptic
            .panoptic
            .to_kind(Kind::Float)
            .unsqueeze(1)
            .upsample_nearest2d([nh as i64, nw as i64], None, None)
            .squeeze_dim(1);
        let dep = f
            .depth
            .upsample_bilinear2d([nh as i64, nw as i64], false, None, None);
        write_frame_pngs(
            &args.out.join(format!("t+{h}")),
            &stem,
            &pan.get(0).round(),
            &dep.get(0).get(0),
            labels.num_classes() as i64,
        )?;
        cols.push(Column {
            horizon: *h,
            panoptic: f.panoptic.panoptic.get(0).to_device(tch::Device::Cpu),
            depth: f.depth.get(0).to_device(tch::Device::Cpu),
            gt_image: None,
            gt_panoptic: None,
            gt_depth: None,
        });
    }
    let grid = labelled_grid(&frames, &cols, labels, task.model.depth_range());
    let pic = crate::viz::to_picture("grid", &grid)?;
    let grid_path = args.out.join("grid.png");
    atomic_write(&grid_path, &encode_rgb8(pic.height, pic.width, &pic.rgb)?)?;
    println!(
        "predict: horizons {:?} -> {}/t+Δ/{stem}{{{PANOPTIC_SUFFIX},{DEPTH_SUFFIX}}}; picture {}",
        horizons,
        args.out.display(),
        grid_path.display()
    );
    Ok(())
}
