//! `pdcast train --config CFG [--set key=value]... [--run-dir DIR] [--resume auto|PATH]`.
use crate::config::Config;
use crate::train::trainer::{Resume, TrainOptions};
use anyhow::{bail, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// run config (YAML)
    #[arg(long)]
    pub config: PathBuf,
    /// override a config key: --set optim.lr=3e-4 (repeatable)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// run directory (default checkpoints/<name>)
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// `auto` (newest valid checkpoint of the run directory) or a checkpoint file
    #[arg(long)]
    pub resume: Option<String>,
    /// stop with a checkpoint after this many optimiser steps (the schedule still spans
    /// train.steps); 0 on a fresh run writes the initialisation as `step-00000000`
    #[arg(long)]
    pub stop_at_step: Option<u64>,
}

pub fn run(args: &TrainArgs) -> Result<()> {
    let cfg = Config::load(&args.config, &args.set)?;
    let run_dir = args
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("checkpoints").join(run_name(&cfg, &args.config)));
    let resume = match args.resume.as_deref() {
        None => Resume::No,
        Some(s) => s.parse()?,
    };
    if let Resume::Path(p) = &resume {
        if !p.is_file() {
            bail!("--resume {}: no such checkpoint file", p.display());
        }
    }
    let opts = TrainOptions {
        run_dir,
        resume,
        stop_at: args.stop_at_step,
    };
    let summary = crate::model::registry::train(&cfg, &opts)?;
    match &summary.last_checkpoint {
        Some(p) => println!(
            "trained to step {}; checkpoint {}",
            summary.step,
            p.display()
        ),
        None => println!("trained to step {} (nothing left to do)", summary.step),
    }
    Ok(())
}

fn run_name(cfg: &Config, path: &std::path::Path) -> String {
    if cfg.name.is_empty() {
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into())
    } else {
        cfg.name.clone()
    }
}
