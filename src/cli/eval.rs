//! `pdcast eval --config CFG --checkpoint CKPT [--checkpoint CKPT2 ...] [--out DIR]`: the model of
//! each checkpoint on the validation split of the config's data, every horizon post-processed and
//! scored, with the last-seen-frame baseline; writes `metrics.json` (the first checkpoint's numbers
//! at the top level, the others under `rows`, the table's last-seen row under `last_seen`) and
//! `report.md` (one table row per checkpoint) to DIR.
//!
//! The table's "Last seen frame" row is the paper's: a single-frame model's prediction of the last
//! observed frame t copied to every horizon. When an Oracle checkpoint is among the rows it is that
//! model (its Δ = 0 output is its prediction of frame t); otherwise the first checkpoint's own t+0
//! forecast. Every row also keeps its own t+0 copy (`last_seen_frame`).
use super::score::write_outputs;
use crate::config::Config;
use crate::config::PostProcessConfig;
use crate::data::config::{DatasetKind, EntryFrame};
use crate::data::loader::Dataset;
use crate::metrics::depth::DepthConfig;
use crate::metrics::evaluate::{eval_dataset, evaluate_with, EvalOptions};
use crate::metrics::native::ScoreResolution;
use crate::metrics::report::{markdown_with, Layout};
use crate::metrics::score::encode_rgb8;
use crate::metrics::EvalSample;
use crate::model::task::FrameInput;
use crate::progress::Progress;
use crate::run::{load_checkpoint_task, warn_unused_model};
use crate::util::atomic_write;
use crate::viz::{labelled_grid, to_picture};
use anyhow::{bail, Context, Result};
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// config giving the data (its `data:` section and validation split are used)
    #[arg(long)]
    pub config: PathBuf,
    /// checkpoint (`step-*.safetensors` of a run); the model is the one it was trained as.
    /// Repeatable: every checkpoint becomes a row of one table (e.g. Oracle, CoDEPS(+),
    /// [Depth + PS](+), PDCast, as in the paper's tables), on the same frames
    #[arg(long, required = true)]
    pub checkpoint: Vec<PathBuf>,
    /// output folder (default: `eval/` beside the checkpoint)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// override a key of the config: --set data.val_split=val (repeatable)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// per-image median scaling of the depth: auto (on when the model has no supervised depth
    /// loss, i.e. self-supervised depth), on, off
    #[arg(long, default_value = "auto")]
    pub median_scaling: String,
    /// depth pixels scored: auto (the Garg crop for kind kitti-raw, as Monodepth2 scores the
    /// Eigen split; everything otherwise), garg, none
    #[arg(long, default_value = "auto")]
    pub depth_crop: String,
    /// metres: GT depth below this is not scored, and predictions are clamped up to it
    /// (Monodepth2 MIN_DEPTH)
    #[arg(long, default_value_t = 1e-3)]
    pub min_depth: f64,
    /// metres: GT depth above this is not scored, and predictions are clamped down to it
    /// (Monodepth2 MAX_DEPTH, the KITTI 80 m cap)
    #[arg(long, default_value_t = 80.0)]
    pub max_depth: f64,
    /// stuff segments below this many pixels become void (CoDEPS 0, Panoptic-DeepLab 2048);
    /// default: the config's `postprocess.stuff_area`
    #[arg(long)]
    pub stuff_area: Option<i64>,
    /// where forecasts are scored: feed (against GT resized to the feed size), native (the
    /// forecast upsampled to the GT's own size: logits, centres, offsets and disparity bilinear,
    /// then post-processed there; LiDAR projected at native size), or auto (native for kinds
    /// cityscapes and kitti-raw, as Graber et al.'s Tab. II and Monodepth2's Tab. III score
    /// them; feed otherwise)
    #[arg(long, default_value = "auto")]
    pub score_resolution: String,
    /// evaluate at most N samples (0 = all)
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// run the models on this device (`auto`, `cpu`, `cuda`) instead of the one their
    /// checkpoints were trained on
    #[arg(long)]
    pub device: Option<String>,
    /// also write every scored frame as PNGs (docs/formats.md) under OUT/frames/{gt,pred}/t+Δ/
    /// (with several checkpoints OUT/frames/<k>-<model>/...), which `pdcast score --gt
    /// OUT/frames/gt --pred OUT/frames/pred` re-scores
    #[arg(long)]
    pub save_predictions: bool,
    /// encode every window's frames anew instead of reusing the features of frames that
    /// consecutive windows share (the outputs are the same up to float rounding; for timing)
    #[arg(long)]
    pub no_feature_cache: bool,
}

/// One evaluated checkpoint.
struct Row {
    name: String,
    checkpoint: PathBuf,
    model: String,
    outcome: crate::metrics::evaluate::EvalOutcome,
    median_scaling: bool,
    /// the model's (min, max) depth, for the picture's colour bar
    depth_range: (f64, f64),
}

pub fn run(args: &EvalArgs) -> Result<()> {
    for c in &args.checkpoint {
        if !c.is_file() {
            bail!("{}: no such checkpoint file", c.display());
        }
    }
    if !(args.min_depth > 0.0 && args.max_depth > args.min_depth) {
        bail!(
            "--min-depth {} / --max-depth {}: need 0 < min < max",
            args.min_depth,
            args.max_depth
        );
    }
    if !["auto", "on", "off"].contains(&args.median_scaling.as_str()) {
        bail!(
            "--median-scaling {}: expected auto, on or off",
            args.median_scaling
        );
    }
    if !["auto", "garg", "none"].contains(&args.depth_crop.as_str()) {
        bail!(
            "--depth-crop {}: expected auto, garg or none",
            args.depth_crop
        );
    }
    let data_cfg = Config::load(&args.config, &args.set)?;
    data_cfg.data.check_forecast_horizons()?;
    let resolution = match args.score_resolution.as_str() {
        "auto" => match data_cfg.data.kind {
            DatasetKind::Cityscapes | DatasetKind::KittiRaw => ScoreResolution::Native,
            _ => ScoreResolution::Feed,
        },
        r => ScoreResolution::parse(r)?,
    };
    let garg_crop = match args.depth_crop.as_str() {
        "auto" => data_cfg.data.kind == DatasetKind::KittiRaw,
        c => c == "garg",
    };
    let layout = Layout::for_data(&data_cfg.data);
    let post = PostProcessConfig {
        stuff_area: args.stuff_area.unwrap_or(data_cfg.postprocess.stuff_area),
        ..data_cfg.postprocess
    };
    post.validate().context("--stuff-area")?;
    let out = args.out.clone().unwrap_or_else(|| {
        args.checkpoint[0]
            .parent()
            .map(|p| p.join("eval"))
            .unwrap_or_else(|| PathBuf::from("eval"))
    });
    // before any evaluation: a folder that cannot be written is found now, not at the end
    crate::util::check_output_dir(&out).context("--out")?;
    // one process per output folder, for the whole evaluation (docs/formats.md, "Errors")
    let _lock = crate::dir_lock::lock_dir(&out)?;
    crate::temps::clean_output_dir(&out)?;
    let several = args.checkpoint.len() > 1;
    let mut rows: Vec<Row> = Vec::new();
    // one display over every checkpoint's samples, made once the first checkpoint is accepted
    let mut progress: Option<Progress> = None;
    for (k, ckpt) in args.checkpoint.iter().enumerate() {
        let device: Vec<String> = args.device.iter().map(|d| format!("device={d}")).collect();
        let (mut cfg, task) = load_checkpoint_task(ckpt, &device)?;
        warn_unused_model(&args.config, &args.set, &cfg.model.name, ckpt)?;
        for (what, ours, theirs) in [(
            "data.label_set",
            data_cfg.data.label_set.name().to_string(),
            cfg.data.label_set.name().to_string(),
        )] {
            if ours != theirs {
                bail!(
                    "{}: {what} {ours} differs from {theirs} of checkpoint {}",
                    args.config.display(),
                    ckpt.display()
                );
            }
        }
        // every row on the same frames: the config's data.past_frames may exceed a model's k
        // (it reads the newest k), never fall short of it
        let reads = task.model.past_frames() as usize;
        if task.model.input() == FrameInput::Past && data_cfg.data.past_frames < reads {
            bail!(
                "{}: data.past_frames {} is fewer than the {reads} past frames checkpoint {} reads",
                args.config.display(),
                data_cfg.data.past_frames,
                ckpt.display()
            );
        }
        let median_scaling = match args.median_scaling.as_str() {
            "auto" => DepthConfig::for_run(&cfg).median_scaling,
            m => m == "on",
        };
        cfg.data = data_cfg.data.clone();
        let frames_dir = if several {
            out.join("frames").join(format!("{k}-{}", cfg.model.name))
        } else {
            out.join("frames")
        };
        let opts = EvalOptions {
            post,
            depth: DepthConfig {
                min_depth: args.min_depth,
                max_depth: args.max_depth,
                median_scaling,
                garg_crop,
            },
            max_samples: args.limit,
            save: args.save_predictions.then_some(frames_dir),
            feature_cache: !args.no_feature_cache,
            resolution,
        };
        let evaluating = || format!("evaluating {}", ckpt.display());
        let shown = match &progress {
            Some(p) => p,
            None => {
                let n = eval_dataset(&cfg, resolution)
                    .with_context(evaluating)?
                    .len();
                let n = if args.limit > 0 { n.min(args.limit) } else { n };
                let total = (n * args.checkpoint.len()) as u64;
                progress.insert(Progress::new("eval", "sample", 0, total, true))
            }
        };
        shown.message(&format!(
            "{} ({}/{})",
            cfg.model.name,
            k + 1,
            args.checkpoint.len()
        ));
        let outcome = evaluate_with(&cfg, &task, &opts, shown).with_context(evaluating)?;
        let model = cfg.model.name.clone();
        let name = if rows.iter().any(|r| r.model == model) {
            format!("{model} ({})", k + 1)
        } else {
            model.clone()
        };
        rows.push(Row {
            name,
            checkpoint: ckpt.clone(),
            model,
            outcome,
            median_scaling,
            depth_range: task.model.depth_range(),
        });
    }
    if let Some(p) = &progress {
        p.finish();
    }
    let first = &rows[0];
    let last_seen = rows.iter().find(|r| r.model == "oracle").unwrap_or(first);
    let mut notes: Vec<String> = rows
        .iter()
        .map(|r| {
            format!(
                "{}: checkpoint {} (model {}), {} samples in {:.1} s (feature cache {}), median scaling {}",
                r.name,
                r.checkpoint.display(),
                r.model,
                r.outcome.samples,
                r.outcome.seconds,
                if args.no_feature_cache { "off" } else { "on" },
                if r.median_scaling { "on" } else { "off" }
            )
        })
        .collect();
    notes.push(format!(
        "data {} split `{}`; Last seen frame = the t+0 prediction of {} copied to every horizon",
        data_cfg.data.root, data_cfg.data.val_split, last_seen.name
    ));
    let mut table: Vec<(&str, &crate::metrics::forecast::ForecastReport)> = rows
        .iter()
        .map(|r| (r.name.as_str(), &r.outcome.model))
        .collect();
    table.push(("Last seen frame", &last_seen.outcome.last_seen));
    notes.extend(
        first
            .outcome
            .groups
            .iter()
            .map(|g| format!("samples of {g}")),
    );
    if data_cfg.data.kind == DatasetKind::CityscapesDvps {
        notes.push("Cityscapes-DVPS: t+1 and t+2 are the next two labelled frames (5 and 10 video frames ahead), the paper's Tab. I columns \"Δt = 3\" and \"Δt = 5\"".into());
    }
    notes.push(match resolution {
        ScoreResolution::Native => "scored at the GT's native size: the forecast upsampled to it (semantic logits, centre heatmap and disparity bilinear, offsets bilinear and scaled), post-processed there with stuff_area and the NMS kernel scaled with the image; LiDAR depth projected at native size".into(),
        ScoreResolution::Feed => "scored at the feed size: GT resized to it (labels nearest, LiDAR pooled to the closest point per feed pixel)".into(),
    });
    if data_cfg.data.entry_frame != EntryFrame::Anchor {
        for g in &first.outcome.entries {
            let hs: Vec<String> = g.horizons.iter().map(|&h| layout.name(h)).collect();
            notes.push(format!(
                "{}: {} of the {} entries of the split have every frame it needs (the others lack a past frame or the target)",
                hs.join(", "),
                g.kept,
                g.listed
            ));
        }
    }
    if layout.frames_per_step > 1 {
        notes.push(format!(
            "Δt counts video frames: one horizon step is data.frame_stride = {} frames",
            layout.frames_per_step
        ));
    }
    let mut md = markdown_with("pdcast eval", &table, &notes, layout);
    let common = common_section(&rows, last_seen, layout);
    if let Some(c) = &common {
        // right after the headline table
        md.insert_str(headline_range(&md).end, c);
    }
    let row_json = |r: &Row| {
        let mut j = r.outcome.model.to_json();
        if let Some(o) = j.as_object_mut() {
            o.insert("last_seen_frame".into(), r.outcome.last_seen.to_json());
            o.insert(
                "checkpoint".into(),
                json!(r.checkpoint.display().to_string()),
            );
            o.insert("model".into(), json!(r.model));
            o.insert("name".into(), json!(r.name));
            o.insert("samples".into(), json!(r.outcome.samples));
            o.insert("score_resolution".into(), json!(resolution));
            let entries: Vec<_> = r
                .outcome
                .entries
                .iter()
                .map(|g| json!({"horizons": g.horizons, "samples": g.kept, "listed": g.listed}))
                .collect();
            o.insert("entries".into(), json!(entries));
            if let Some(c) = &r.outcome.common {
                o.insert(
                    "common".into(),
                    json!({"frames": c.frames, "model": c.model.to_json(), "last_seen_frame": c.last_seen.to_json()}),
                );
            }
            o.insert("postprocess".into(), json!(post));
        }
        j
    };
    // the first checkpoint's numbers at the top level (`metrics.json` keys), the others in `rows`
    let mut j = row_json(first);
    if let Some(o) = j.as_object_mut() {
        let mut ls = last_seen.outcome.last_seen.to_json();
        if let Some(l) = ls.as_object_mut() {
            l.insert("source".into(), json!(last_seen.name));
        }
        o.insert("last_seen".into(), ls);
        if several {
            o.insert("rows".into(), rows[1..].iter().map(row_json).collect());
        }
    }
    let md_path = write_outputs(&out.join("metrics.json"), &j, &md)?;
    // the labelled picture of the first validation sample, one per checkpoint
    let mut pictures = vec![];
    for (k, r) in rows.iter().enumerate() {
        let Some(s) = &r.outcome.first else { continue };
        let path = if several {
            out.join(format!("grid-{k}-{}.png", r.model))
        } else {
            out.join("grid.png")
        };
        write_picture(&path, s, data_cfg.data.label_set, r.depth_range)?;
        pictures.push(path.display().to_string());
    }
    print!("{}", headline(&md));
    if let Some(c) = &common {
        print!("{c}");
    }
    println!(
        "eval: full report (per threshold, per class, depth errors, protocol) {} and {}; \
         pictures of the first sample: {}",
        md_path.display(),
        out.join("metrics.json").display(),
        pictures.join(", ")
    );
    Ok(())
}

/// The headline table on only the target frames that every horizon scored (with a heading
/// saying how many), when some horizon scored frames another did not.
fn common_section(rows: &[Row], last_seen: &Row, layout: Layout) -> Option<String> {
    let c = rows[0].outcome.common.as_ref()?;
    let mut table: Vec<(&str, &crate::metrics::forecast::ForecastReport)> = rows
        .iter()
        .filter_map(|r| {
            r.outcome
                .common
                .as_ref()
                .map(|c| (r.name.as_str(), &c.model))
        })
        .collect();
    table.push((
        "Last seen frame",
        &last_seen.outcome.common.as_ref()?.last_seen,
    ));
    let md = markdown_with("", &table, &[], layout);
    let section = headline(&md);
    let body = section.split_once('\n')?.1;
    Some(format!(
        "## The same on the {} target frames that every horizon scores\n{body}",
        c.frames
    ))
}

/// The report's first table (its headline: PDC-Q, PQ and RMSE per horizon, or the paper
/// table's layout), what `eval` prints; the rest is in the report file.
fn headline(md: &str) -> &str {
    &md[headline_range(md)]
}

/// Where in `md` its first `## ` section lies (to the start of the next one).
fn headline_range(md: &str) -> std::ops::Range<usize> {
    let Some(start) = md.find("\n## ").map(|i| i + 1) else {
        return 0..md.len();
    };
    match md[start + 3..].find("\n## ") {
        Some(end) => start..start + 3 + end + 1,
        None => start..md.len(),
    }
}

/// The labelled picture (inputs, GT and forecast per horizon) of one evaluated sample.
fn write_picture(
    path: &std::path::Path,
    s: &EvalSample,
    labels: crate::data::labels::LabelSet,
    depth_range: (f64, f64),
) -> Result<()> {
    let pic = to_picture(
        "grid",
        &labelled_grid(&s.inputs, &s.columns, labels, depth_range),
    )?;
    atomic_write(path, &encode_rgb8(pic.height, pic.width, &pic.rgb)?)
}
