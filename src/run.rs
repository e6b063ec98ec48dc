//! The composition root: from a run config to the task the engine trains (`model.name` → network,
//! PoseNet, objective, `model.init` weights), to a task restored from a checkpoint, and to a
//! training run. The only place that matches on a model's name; it sits above `model/`, `train/`
//! and `data/`, which import nothing from it (docs/architecture.md).
use crate::config::Config;
use crate::data::pipeline::{build_shared, Role};
use crate::device;
use crate::model::codeps_plus::CodepsPlus;
use crate::model::config::MODELS;
use crate::model::depth_ps_plus::DepthPsPlus;
use crate::model::oracle::Oracle;
use crate::model::pdcast::Pdcast;
use crate::model::pose::PoseNet;
use crate::model::task::{ForecastTask, Forecaster, Objective};
use crate::train::checkpoint;
use crate::train::trainer::{train as run_training, TrainOptions, TrainSummary};
use crate::weights::load_strict_prefixed;
use anyhow::{bail, Context, Result};
use std::path::Path;
use tch::nn;

fn check_name(cfg: &Config) -> Result<&str> {
    let name = cfg.model.name.as_str();
    if !MODELS.contains(&name) {
        bail!(
            "key `model.name`: unknown model `{name}` (known: {})",
            MODELS.join(", ")
        );
    }
    Ok(name)
}

/// CoDEPS(+)'s k: `model.codeps_plus.past_frames`, 0 = `data.past_frames`, at most that.
fn codeps_plus_past(cfg: &Config) -> Result<i64> {
    let (k, t) = (cfg.model.codeps_plus.past_frames, cfg.data.past_frames);
    if k > t {
        bail!("key `model.codeps_plus.past_frames`: {k} frames, but `data.past_frames` loads only {t}");
    }
    Ok(if k == 0 { t } else { k } as i64)
}

/// Load the `model.init` files into a freshly built store.
pub fn apply_init(cfg: &Config, vs: &mut nn::VarStore) -> Result<()> {
    for (i, w) in cfg.model.init.iter().enumerate() {
        let rep = load_strict_prefixed(vs, Path::new(&w.file), &w.prefix, &w.allow_missing)
            .with_context(|| format!("key `model.init.{i}`"))?;
        let kept = &rep.missing_allowed;
        let shown: Vec<&str> = kept.iter().take(6).map(String::as_str).collect();
        let more = if kept.len() > shown.len() {
            ", ..."
        } else {
            ""
        };
        eprintln!(
            "init: {} -> `{}`: {} tensors loaded, {} left at their initial values{}",
            w.file,
            w.prefix,
            rep.loaded.len(),
            kept.len(),
            if kept.is_empty() {
                String::new()
            } else {
                format!(" ({}{more})", shown.join(", "))
            }
        );
    }
    Ok(())
}

/// Build the task of `model.name` (network + PoseNet + losses) on the configured device, with
/// the `model.init` weights loaded. Torch is seeded first, so initialisation is reproducible.
pub fn build_task(cfg: &Config) -> Result<ForecastTask> {
    build_task_on(cfg, 0)
}

/// [`build_task`] on CUDA device `cuda_index` when the config's device resolves to CUDA (a
/// distributed rank uses its LOCAL_RANK).
pub fn build_task_on(cfg: &Config, cuda_index: usize) -> Result<ForecastTask> {
    let name = check_name(cfg)?;
    if cfg.threads > 0 {
        tch::set_num_threads(cfg.threads);
    }
    let dev = match cfg.device.resolve()? {
        tch::Device::Cuda(_) => {
            let n = tch::Cuda::device_count() as usize;
            if cuda_index >= n {
                bail!("LOCAL_RANK {cuda_index} has no CUDA device (this machine has {n})");
            }
            tch::Device::Cuda(cuda_index)
        }
        d => d,
    };
    device::apply_cudnn(&cfg.cudnn);
    device::seed_torch(cfg.seed);
    let mut vs = nn::VarStore::new(dev);
    let classes = cfg.data.label_set.num_classes() as i64;
    let past = cfg.data.past_frames as i64;
    let mut frozen = vec![];
    let model: Box<dyn Forecaster> = match name {
        "pdcast" => Box::new(Pdcast::new(&vs.root(), &cfg.model, past, classes)),
        "codeps_plus" => Box::new(CodepsPlus::new(&vs.root(), &cfg.model, codeps_plus_past(cfg)?, classes)),
        "depth_ps_plus" => {
            frozen = cfg.model.depth_ps_plus.frozen_prefixes();
            Box::new(DepthPsPlus::new(&vs.root(), &cfg.model, past, classes))
        }
        "oracle" => Box::new(Oracle::new(&vs.root(), &cfg.model, classes)),
        other => bail!("key `model.name`: model `{other}` is not available in this build yet (its issue has not landed)"),
    };
    let pose = PoseNet::new(vs.root() / "pose");
    apply_init(cfg, &mut vs)?;
    crate::train::optim::freeze_prefixes(&vs, &frozen)
        .context("key `model.depth_ps_plus.train`")?;
    let objective = Objective {
        loss: cfg.loss.clone(),
        horizons: cfg.data.horizons.clone(),
        labels: cfg.data.label_set,
        pose_input: cfg.model.pose_input,
    };
    ForecastTask::new(objective, vs, model, pose)
}

/// A trained task from a checkpoint: its saved config (with `overrides`), weights restored.
pub fn load_checkpoint_task(path: &Path, overrides: &[String]) -> Result<(Config, ForecastTask)> {
    let ck = checkpoint::load(path)?;
    let mut cfg = Config::from_yaml(&ck.config_yaml, overrides)
        .with_context(|| format!("config saved in {}", path.display()))?;
    // pretrained files are not needed (and may be absent) when the weights come from a checkpoint
    cfg.model.init.clear();
    let task = build_task(&cfg)?;
    checkpoint::restore_model(&task.vs, &ck.model, path)?;
    Ok((cfg, task))
}

/// The rule of a command that takes its model from `checkpoint` while its `--config` (with
/// `sets`) names another (docs/formats.md, "Errors"): a warning, not a refusal, since one data
/// config serves the checkpoints of every model (`eval`'s table rows). A config without a
/// `model` section names none.
pub fn warn_unused_model(
    config: &Path,
    sets: &[String],
    ckpt_model: &str,
    checkpoint: &Path,
) -> Result<()> {
    match crate::config::named_model(config, sets)? {
        Some(named) if named != ckpt_model => eprintln!(
            "warning: the checkpoint holds {ckpt_model}; the config's model section ({named}) is \
             not used ({} with {})",
            config.display(),
            checkpoint.display()
        ),
        _ => {}
    }
    Ok(())
}

/// Build the model and dataset a config describes and train it.
pub fn train(cfg: &Config, opts: &TrainOptions) -> Result<TrainSummary> {
    let task = build_task_on(cfg, opts.dist.as_ref().map_or(0, |d| d.local_rank))?;
    let ds = build_shared(&cfg.data, Role::Train)?;
    run_training(cfg, &task, ds, opts)
}
