//! `pdcast stream --config CFG --checkpoint CKPT --frames DIR|FILES… --out DIR`: forecast over a
//! video, frame by frame. Every new frame is encoded once; the encoder features of the last k
//! frames wait in a ring buffer (`model::stream::FrameRing`), and only the temporal module, the
//! forecaster and the decoders run per step. A model of `data.frame_stride` s (Cityscapes: 3)
//! reads every s-th frame: one ring per phase, so from frame (k−1)·s on every frame ends a
//! window of frames s apart. Each step writes `DIR/t+Δs/<stem>_{panoptic,depth}.png` for every
//! horizon Δ (named in video frames ahead; `<stem>` = the newest frame's file stem, as
//! `predict` names them; docs/formats.md) and one labelled picture
//! (`viz::labelled_grid`); the pictures of all steps become `DIR/stream.gif`.
//!
//! When the frames lie in the tree of the config's dataset (either of its splits) and the
//! dataset has the window as a sample, the picture shows the real frame t+Δ, its GT panoptic
//! map and its GT depth next to the forecast of that frame.
use super::forecast_io::{
    check_same_size, frame_name, load_forecaster, read_feed_frame, stem_of, write_horizons,
    ForecastRunArgs, Forecaster,
};
use crate::config::Config;
use crate::data::batch::{collate, Batch};
use crate::data::loader::{Dataset, Draw};
use crate::data::pipeline::{build_dataset, PdDataset, Role};
use crate::metrics::depth::DepthConfig;
use crate::metrics::evaluate::postprocess;
use crate::model::stream::FrameRing;
use crate::progress::Progress;
use crate::train::log::Picture;
use crate::viz::{labelled_grid_every, to_picture, write_gif, Column};
use anyhow::{bail, Context, Result};
use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Tensor};

#[derive(clap::Args, Debug)]
pub struct StreamArgs {
    #[command(flatten)]
    pub run: ForecastRunArgs,
    /// the video: one folder (its PNG / JPEG files in name order) or the frame files in order
    #[arg(long, num_args = 1.., required = true)]
    pub frames: Vec<PathBuf>,
    /// how long the GIF shows each step, in milliseconds
    #[arg(long, default_value_t = 250)]
    pub gif_delay_ms: u32,
}

/// The frame files of `--frames`: a folder's images in name order, or the files as given.
fn frame_files(args: &[PathBuf]) -> Result<Vec<PathBuf>> {
    if let [dir] = args {
        if dir.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
                .with_context(|| format!("--frames {}: cannot list the folder", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                        matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                    })
                })
                .collect();
            v.sort();
            if v.is_empty() {
                bail!(
                    "--frames {}: no PNG or JPEG file in the folder",
                    dir.display()
                );
            }
            return Ok(v);
        }
    }
    for f in args {
        if !f.is_file() {
            bail!("--frames {}: no such file", f.display());
        }
    }
    Ok(args.to_vec())
}

/// The samples of the config's dataset (both splits, unaugmented), found by frame file: a
/// sample named `<dataset>/<dir>…/<frame>` is the window whose newest frame is a file with stem
/// `<frame>` (Cityscapes' `_leftImg8bit` suffix dropped, [`frame_name`]) under folders that
/// include every `<dir>` (the readers' names, e.g. `kitti360/<sequence>/<frame>`,
/// `cityscapes/<city>_<seq>_<frame>`).
struct GtIndex {
    sets: Vec<PdDataset>,
    /// frame stem -> (set, sample, the name's folders)
    by_stem: HashMap<String, Vec<(usize, usize, Vec<String>)>>,
}

impl GtIndex {
    /// `None` when the config's dataset cannot be opened (no tree at `data.root`).
    fn open(feed: &Config) -> Option<Self> {
        let mut splits = vec![feed.data.val_split.clone(), feed.data.split.clone()];
        splits.retain(|s| !s.is_empty());
        splits.dedup();
        let mut sets = vec![];
        let mut by_stem: HashMap<String, Vec<(usize, usize, Vec<String>)>> = HashMap::new();
        for split in splits {
            let mut data = feed.data.clone();
            data.val_split = split;
            let Ok(ds) = build_dataset(&data, Role::Val) else {
                continue;
            };
            let si = sets.len();
            for i in 0..ds.len() {
                let Ok(name) = ds.name(i) else { continue };
                let mut parts: Vec<String> = name.split('/').map(str::to_string).collect();
                if parts.len() < 2 {
                    continue;
                }
                let stem = parts.pop().unwrap_or_default();
                parts.remove(0); // the dataset tag
                by_stem.entry(stem).or_default().push((si, i, parts));
            }
            sets.push(ds);
        }
        (!sets.is_empty()).then_some(Self { sets, by_stem })
    }

    /// The sample whose newest frame is `path`, collated.
    fn sample(&self, path: &Path) -> Result<Option<Batch>> {
        let comps: Vec<String> = path
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        let Some(cands) = self.by_stem.get(&frame_name(path)) else {
            return Ok(None);
        };
        let Some(&(si, i, _)) = cands
            .iter()
            .find(|(_, _, dirs)| dirs.iter().all(|d| comps.contains(d)))
        else {
            return Ok(None);
        };
        let draw = Draw {
            sample_seed: 0,
            batch_seed: 0,
        };
        let s = self.sets[si].sample(i, draw)?;
        Ok(Some(collate(&[s], Device::Cpu)?))
    }
}

/// The GT cells of `cols` (horizons in video frames, `every` per model step) from the
/// dataset's sample of the window, the depth drawn as `depth` scores it (median-scaled for a
/// self-supervised model).
fn add_gt(cols: Vec<Column>, b: &Batch, every: i64, depth: &DepthConfig) -> Vec<Column> {
    cols.into_iter()
        .map(|c| {
            match b
                .targets
                .iter()
                .position(|t| t.horizon * every == c.horizon)
            {
                Some(k) => c.with_gt(b, k).median_scaled(depth).to_cpu(),
                None => c,
            }
        })
        .collect()
}

/// Pads every picture with black to the largest size among them (a GIF has one size; windows
/// with and without GT rows differ in height).
fn pad_to_common(pics: &mut [Picture]) {
    let (h, w) = pics
        .iter()
        .fold((0, 0), |(h, w), p| (h.max(p.height), w.max(p.width)));
    for p in pics.iter_mut().filter(|p| (p.height, p.width) != (h, w)) {
        let mut rgb = vec![0u8; h * w * 3];
        for (y, row) in p.rgb.chunks_exact(p.width * 3).enumerate() {
            rgb[y * w * 3..y * w * 3 + row.len()].copy_from_slice(row);
        }
        (p.height, p.width, p.rgb) = (h, w, rgb);
    }
}

pub fn run(args: &StreamArgs) -> Result<()> {
    let _g = tch::no_grad_guard();
    let Forecaster {
        feed,
        post,
        cfg,
        task,
        lock: _lock,
    } = load_forecaster(&args.run)?;
    let files = frame_files(&args.frames)?;
    let k = task.model.past_frames() as usize;
    if files.len() < k {
        bail!(
            "--frames: {} frames given, the model reads {k} past frames",
            files.len()
        );
    }
    let horizons = feed.data.horizons.clone();
    let labels = cfg.data.label_set;
    let gt = GtIndex::open(&feed);
    let depth_cfg = DepthConfig::for_run(&cfg);
    let model = task.model.as_ref();
    let dev = task.vs.device();
    // a model of `data.frame_stride` s reads every s-th video frame: one ring per phase
    // (frame index mod s), so each frame is encoded once and every frame from the
    // ((k−1)·s)-th on ends a window
    let every = feed.data.frame_stride.max(1);
    let steps = every as i64; // video frames per model step, as `write_horizons` names them
    let mut rings: Vec<FrameRing> = (0..every).map(|_| FrameRing::new(k)).collect();
    let mut windows: Vec<VecDeque<Tensor>> =
        (0..every).map(|_| VecDeque::with_capacity(k + 1)).collect();
    let mut pictures = vec![];
    let (mut native, mut with_gt) = ((0, 0), 0usize);
    // seconds spent encoding new frames, forecasting + post-processing, writing outputs
    let (mut t_enc, mut t_fc, mut t_out) = (0.0, 0.0, 0.0);
    let t0 = Instant::now();
    let progress = Progress::new("stream", "frame", 0, files.len() as u64, true);
    for (i, path) in files.iter().enumerate() {
        progress.set(i as u64, &format!("{} steps", pictures.len()));
        let (img, size) = read_feed_frame(path, feed.data.resize)?;
        if i == 0 {
            native = size;
        }
        check_same_size(path, size, (&files[0], native))?;
        let ts = Instant::now();
        let (ring, inputs) = (&mut rings[i % every], &mut windows[i % every]);
        ring.push(model.encode_frames(&img.unsqueeze(0).to_device(dev), false));
        t_enc += ts.elapsed().as_secs_f64();
        inputs.push_back(img);
        if inputs.len() > k {
            inputs.pop_front();
        }
        if !ring.is_full() {
            continue;
        }
        let ts = Instant::now();
        let out = postprocess(model, &ring.forecast(model, &horizons), labels, &post);
        let tw = Instant::now();
        t_fc += (tw - ts).as_secs_f64();
        let stem = stem_of(path);
        let mut cols =
            write_horizons(&args.run.out, &horizons, steps, &stem, &out, native, labels)?;
        if let Some(b) = gt.as_ref().map(|g| g.sample(path)).transpose()?.flatten() {
            cols = add_gt(cols, &b, steps, &depth_cfg);
            with_gt += 1;
        }
        let frames: Vec<Tensor> = inputs.iter().map(Tensor::shallow_clone).collect();
        let grid = labelled_grid_every(&frames, steps, &cols, labels, model.depth_range());
        pictures.push(to_picture(&stem, &grid)?);
        t_out += tw.elapsed().as_secs_f64();
    }
    let steps = pictures.len();
    progress.set(files.len() as u64, &format!("{steps} steps"));
    progress.finish();
    let secs = t0.elapsed().as_secs_f64();
    pad_to_common(&mut pictures);
    let gif = args.run.out.join("stream.gif");
    let tg = Instant::now();
    write_gif(&gif, &pictures, args.gif_delay_ms)?;
    let t_gif = tg.elapsed().as_secs_f64();
    println!(
        "stream: {} frames, {steps} steps (k = {k}, horizons {:?}) in {secs:.1} s (encoding \
         {t_enc:.1} s, forecasting {t_fc:.1} s, PNGs + pictures {t_out:.1} s; GIF {t_gif:.1} s) \
         -> {}/t+Δ/; GT shown for {with_gt} steps; animation {}",
        files.len(),
        horizons,
        args.run.out.display(),
        gif.display()
    );
    Ok(())
}
