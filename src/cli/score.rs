//! `pdcast score --gt DIR --pred DIR --labels codeps14|cityscapes19 [--out FILE]`: the model-free
//! evaluator over PNG folders (docs/formats.md, "`pdcast score` folders"). Prints the report; with
//! `--out`, writes `metrics.json` to FILE and `report.md` beside it (atomically).
use crate::data::labels::LabelSet;
use crate::metrics::depth::DepthConfig;
use crate::metrics::forecast::MetricsConfig;
use crate::metrics::report::markdown;
use crate::metrics::score::{score_dirs, ScoreOptions};
use crate::util::atomic_write;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct ScoreArgs {
    /// GT folder: GT/t+Δ/<stem>_panoptic.png and <stem>_depth.png
    #[arg(long)]
    pub gt: PathBuf,
    /// prediction folder, same layout
    #[arg(long)]
    pub pred: PathBuf,
    /// label set of the class ids: codeps14 | cityscapes19
    #[arg(long)]
    pub labels: String,
    /// metrics.json path; report.md is written beside it
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// per-image median scaling of the predicted depth (self-supervised protocol)
    #[arg(long)]
    pub median_scaling: bool,
    /// score depth only inside the Garg crop (Monodepth2's KITTI Eigen protocol)
    #[arg(long)]
    pub garg_crop: bool,
    /// depth range of the depth metrics, metres
    #[arg(long, default_value_t = 1e-3)]
    pub min_depth: f64,
    #[arg(long, default_value_t = 80.0)]
    pub max_depth: f64,
    /// PNG decoding threads; 0 = all cores
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// `codeps14` / `cityscapes19`.
pub fn parse_labels(s: &str) -> Result<LabelSet> {
    match s {
        "codeps14" => Ok(LabelSet::Codeps14),
        "cityscapes19" => Ok(LabelSet::Cityscapes19),
        other => bail!("--labels {other}: unknown label set (codeps14 | cityscapes19)"),
    }
}

/// Write `metrics.json` at `json_path` and `report.md` beside it.
pub fn write_outputs(json_path: &Path, json: &serde_json::Value, report: &str) -> Result<PathBuf> {
    let text = serde_json::to_string_pretty(json).context("serialising metrics")?;
    atomic_write(json_path, format!("{text}\n").as_bytes())?;
    let md = json_path.with_file_name("report.md");
    atomic_write(&md, report.as_bytes())?;
    Ok(md)
}

pub fn run(args: &ScoreArgs) -> Result<()> {
    let labels = parse_labels(&args.labels)?;
    if !(args.min_depth > 0.0 && args.max_depth > args.min_depth) {
        bail!(
            "--min-depth {} / --max-depth {}: need 0 < min < max",
            args.min_depth,
            args.max_depth
        );
    }
    let depth = DepthConfig {
        min_depth: args.min_depth,
        max_depth: args.max_depth,
        median_scaling: args.median_scaling,
        garg_crop: args.garg_crop,
    };
    let opts = ScoreOptions {
        metrics: MetricsConfig::new(labels, depth),
        threads: args.threads,
    };
    if let Some(out) = &args.out {
        // checked before the scoring, with the report beside it
        for o in [out.clone(), out.with_file_name("report.md")] {
            crate::util::check_output_file(&o, &[]).context("--out")?;
            // an existing file of the scored trees is an input, whatever its name
            for (flag, tree) in [("--gt", &args.gt), ("--pred", &args.pred)] {
                if let (Ok(f), Ok(t)) = (o.canonicalize(), tree.canonicalize()) {
                    if f.starts_with(&t) {
                        bail!(
                            "--out: {} is a file of the {flag} folder {}; refusing to write over it",
                            o.display(),
                            tree.display()
                        );
                    }
                }
            }
        }
    }
    let t0 = Instant::now();
    let report = score_dirs(&args.gt, &args.pred, &opts)?;
    let secs = t0.elapsed().as_secs_f64();
    let frames: u64 = report.horizons.iter().map(|h| h.frames).sum();
    let note = format!(
        "scored {} against {}: {frames} frames in {secs:.2} s",
        args.pred.display(),
        args.gt.display()
    );
    let md = markdown(
        "pdcast score",
        &[("prediction", &report)],
        std::slice::from_ref(&note),
    );
    print!("{md}");
    if let Some(out) = &args.out {
        let md_path = write_outputs(out, &report.to_json(), &md)?;
        eprintln!("score: wrote {} and {}", out.display(), md_path.display());
    }
    eprintln!(
        "score: {note} ({:.1} frames/s)",
        frames as f64 / secs.max(1e-9)
    );
    Ok(())
}
