//! `pdcast train --config CFG [--set key=value]... [--run-dir DIR] [--resume auto|PATH]`.
use crate::config::Config;
use crate::config::DistBackend;
use crate::dist::{has_nccl, DistEnv, ProcessGroup};
use crate::train::trainer::{Resume, TrainOptions};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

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
    /// write the first training batch (as collated for step 1) to this safetensors file before
    /// training: the input of `tools/reference/pdcast.py bench|parity` (docs/formats.md)
    #[arg(long)]
    pub dump_batch: Option<PathBuf>,
}

pub fn run(args: &TrainArgs) -> Result<()> {
    let mut cfg = Config::load(&args.config, &args.set)?;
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
    let env = DistEnv::from_env(cfg.train.distributed.single_rank)?;
    // one process per run directory for the whole run (docs/formats.md, "Errors"); under
    // torchrun rank 0 holds it, taken before the other ranks are met
    let _lock = match env.as_ref().is_none_or(|e| e.rank == 0) {
        true => {
            crate::util::check_output_dir(&run_dir).context("--run-dir")?;
            Some(crate::dir_lock::lock_dir(&run_dir)?)
        }
        false => None,
    };
    // a torchrun worker (WORLD_SIZE > 1): meet the other ranks
    let dist = match env {
        None => None,
        Some(env) => Some(Arc::new(join(&mut cfg, &env)?)),
    };
    if let Some(p) = &args.dump_batch {
        dump_first_batch(&cfg, p).context("--dump-batch")?;
    }
    // SIGINT / SIGTERM end the run after the current step, with a checkpoint
    crate::train::interrupt::install();
    let opts = TrainOptions {
        run_dir,
        resume,
        stop_at: args.stop_at_step,
        dist,
    };
    let summary = crate::run::train(&cfg, &opts)?;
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

/// Join the job described by the environment; splits the CPU threads between the local ranks
/// when neither the config nor OMP_NUM_THREADS sets them.
fn join(cfg: &mut Config, env: &DistEnv) -> Result<ProcessGroup> {
    if cfg.threads == 0 && std::env::var_os("OMP_NUM_THREADS").is_none() {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        cfg.threads = (cpus / env.local_world).max(1) as i32;
    }
    let d = &cfg.train.distributed;
    let cuda = cfg.device.resolve()?.is_cuda();
    let nccl = cuda && d.backend == DistBackend::Auto && has_nccl();
    let pg = ProcessGroup::init(env, Duration::from_secs_f64(d.timeout_s), nccl)?;
    if env.rank == 0 {
        eprintln!(
            "process group: {} rank(s), backend {}",
            env.world,
            if nccl { "nccl" } else { "gloo" }
        );
    }
    Ok(pg)
}

/// The first batch of the training order (rank 0's shard), collated on the CPU, to `path`.
fn dump_first_batch(cfg: &Config, path: &std::path::Path) -> Result<()> {
    use crate::data::loader::{Loader, LoaderState};
    use crate::data::pipeline::{build_shared, loader_options, Role};
    crate::util::check_output_file(path, &[])?;
    let ds = build_shared(&cfg.data, Role::Train)?;
    let loader = Loader::new(ds, loader_options(&cfg.data, Role::Train, cfg.seed));
    let samples = loader
        .epoch(LoaderState::default())
        .next()
        .context("the training split yields no batch")??;
    crate::data::batch::collate(&samples, tch::Device::Cpu)?.save(path)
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
