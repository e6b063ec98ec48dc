//! Checkpoints (docs/formats.md): one self-contained safetensors file per saved step.
//!
//! `checkpoints/<run>/step-<00000123>.safetensors` holds the model variables (`model.<name>`),
//! the optimiser moments (`optim.exp_avg.<name>`, `optim.exp_avg_sq.<name>`) and, in its
//! metadata, the [`TrainState`] record (step, epoch, data order, RNG scheme, optimiser step
//! counts, schedule, best metric) as JSON, the resolved config as YAML, and a CRC32 of the
//! content. The file is written atomically; a file that fails to parse or to verify is corrupt,
//! and `--resume auto` falls back to the previous one with a warning.
//!
//! What to keep is decided by pure functions ([`plan_deletions`]); the I/O is separate.
use crate::data::loader::LoaderState;
use crate::tensor_io;
use crate::train::optim::OptimRecord;
use crate::train::schedule::ScheduleConfig;
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::{nn::VarStore, Tensor};

pub use crate::tensor_io::CHECKPOINT_FORMAT as FORMAT;

/// Everything besides tensors needed to continue a run exactly.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    /// optimiser steps done
    pub step: u64,
    /// where the data order continues
    pub loader: LoaderState,
    pub optim: OptimRecord,
    pub schedule: ScheduleConfig,
    /// base seed; torch generators are re-seeded from (seed, step) before every step
    pub seed: u64,
    /// value of the ranking metric for this checkpoint (lower is better)
    pub metric: Option<f64>,
    /// samples consumed so far
    pub samples: u64,
}

/// A checkpoint read back from disk.
pub struct Checkpoint {
    pub path: PathBuf,
    pub state: TrainState,
    pub config_yaml: String,
    pub model: HashMap<String, Tensor>,
    pub optim: HashMap<String, Tensor>,
}

pub fn step_file(run_dir: &Path, step: u64) -> PathBuf {
    run_dir.join(format!("step-{step:08}.safetensors"))
}

fn parse_step(p: &Path) -> Option<u64> {
    let name = p.file_name()?.to_str()?;
    name.strip_prefix("step-")?
        .strip_suffix(".safetensors")?
        .parse()
        .ok()
}

/// Step checkpoints present in a run directory, newest first.
pub fn list(run_dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    if !run_dir.exists() {
        return Ok(vec![]);
    }
    let rd =
        std::fs::read_dir(run_dir).with_context(|| format!("listing {}", run_dir.display()))?;
    let mut v: Vec<(u64, PathBuf)> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter_map(|p| parse_step(&p).map(|s| (s, p)))
        .collect();
    v.sort_by_key(|e| std::cmp::Reverse(e.0));
    Ok(v)
}

/// Write a checkpoint atomically.
pub fn save(
    path: &Path,
    vs: &VarStore,
    optim: Vec<(String, Tensor)>,
    state: &TrainState,
    config_yaml: &str,
) -> Result<()> {
    let mut tensors: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .map(|(n, t)| (format!("model.{n}"), t))
        .collect();
    tensors.extend(optim.into_iter().map(|(n, t)| (format!("optim.{n}"), t)));
    let meta = HashMap::from([
        ("format".to_string(), FORMAT.to_string()),
        ("state".to_string(), serde_json::to_string(state)?),
        ("config".to_string(), config_yaml.to_string()),
    ]);
    tensor_io::write_checkpoint(path, &tensors, meta)
        .with_context(|| format!("saving checkpoint {}", path.display()))
}

/// Read and verify a checkpoint.
pub fn load(path: &Path) -> Result<Checkpoint> {
    let l = tensor_io::read(path)?;
    let ctx = || format!("checkpoint {}", path.display());
    if l.metadata.get("format").map(String::as_str) != Some(FORMAT) {
        bail!(
            "{}: not a pdcast checkpoint (metadata `format` is not {FORMAT})",
            ctx()
        );
    }
    let state: TrainState = serde_json::from_str(
        l.metadata
            .get("state")
            .ok_or_else(|| anyhow!("{}: no state", ctx()))?,
    )
    .with_context(ctx)?;
    let config_yaml = l.metadata.get("config").cloned().unwrap_or_default();
    let (mut model, mut optim) = (HashMap::new(), HashMap::new());
    for (k, t) in l.tensors {
        if let Some(n) = k.strip_prefix("model.") {
            model.insert(n.to_string(), t);
        } else if let Some(n) = k.strip_prefix("optim.") {
            optim.insert(n.to_string(), t);
        } else {
            bail!("{}: unexpected tensor `{k}`", ctx());
        }
    }
    Ok(Checkpoint {
        path: path.to_path_buf(),
        state,
        config_yaml,
        model,
        optim,
    })
}

/// The newest checkpoint of a run that reads and verifies; corrupt ones are skipped with a
/// warning on stderr. `Ok(None)` when the run has no checkpoint at all.
pub fn latest_valid(run_dir: &Path) -> Result<Option<Checkpoint>> {
    let all = list(run_dir)?;
    let n = all.len();
    for (_, p) in all {
        match load(&p) {
            Ok(c) => return Ok(Some(c)),
            Err(e) => eprintln!(
                "warning: skipping corrupt checkpoint {}: {e:#}; trying the previous one",
                p.display()
            ),
        }
    }
    if n > 0 {
        bail!("no valid checkpoint in {} ({n} corrupt)", run_dir.display());
    }
    Ok(None)
}

/// Copy checkpoint weights into the model's variables: exact names, shapes; dtype kept.
pub fn restore_model(vs: &VarStore, saved: &HashMap<String, Tensor>, file: &Path) -> Result<()> {
    let vars = vs.variables();
    let mut missing: Vec<&String> = vars.keys().filter(|k| !saved.contains_key(*k)).collect();
    let mut extra: Vec<&String> = saved.keys().filter(|k| !vars.contains_key(*k)).collect();
    missing.sort();
    extra.sort();
    if !missing.is_empty() || !extra.is_empty() {
        bail!(
            "checkpoint {} does not match the model: missing {:?}, unexpected {:?}",
            file.display(),
            &missing[..missing.len().min(5)],
            &extra[..extra.len().min(5)]
        );
    }
    let _g = tch::no_grad_guard();
    for (name, var) in vars {
        let src = &saved[&name];
        if src.size() != var.size() {
            bail!(
                "checkpoint {}: `{name}` has shape {:?}, model has {:?}",
                file.display(),
                src.size(),
                var.size()
            );
        }
        var.shallow_clone()
            .f_copy_(&src.to_device(var.device()).to_kind(var.kind()))?;
    }
    Ok(())
}

/// Which step checkpoints to delete so that the newest `keep_last` remain, plus the best one
/// (lowest metric) when `keep_best`. `existing` is `(step, metric)`.
pub fn plan_deletions(
    existing: &[(u64, Option<f64>)],
    keep_last: usize,
    keep_best: bool,
) -> Vec<u64> {
    let mut steps: Vec<u64> = existing.iter().map(|e| e.0).collect();
    steps.sort_unstable_by(|a, b| b.cmp(a));
    let best = existing
        .iter()
        .filter_map(|(s, m)| m.filter(|m| m.is_finite()).map(|m| (*s, m)))
        .min_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
        .map(|b| b.0);
    steps
        .into_iter()
        .skip(keep_last)
        .filter(|s| !(keep_best && Some(*s) == best))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keep_last_and_best() {
        let ex = [
            (10, Some(3.0)),
            (20, Some(1.0)),
            (30, Some(2.0)),
            (40, Some(2.5)),
            (50, None),
        ];
        let mut d = plan_deletions(&ex, 2, true);
        d.sort();
        assert_eq!(d, vec![10, 30]);
        let mut d = plan_deletions(&ex, 2, false);
        d.sort();
        assert_eq!(d, vec![10, 20, 30]);
        assert!(plan_deletions(&ex, 10, true).is_empty());
        // a NaN metric is never "best": the older NaN checkpoint goes
        assert_eq!(
            plan_deletions(&[(1, Some(f64::NAN)), (2, Some(5.0))], 1, true),
            vec![1]
        );
        assert_eq!(
            plan_deletions(&[(1, Some(4.0)), (2, Some(f64::NAN))], 1, true),
            Vec::<u64>::new()
        );
    }

    #[test]
    fn step_file_names_parse_back() {
        let p = step_file(Path::new("/x"), 42);
        assert_eq!(parse_step(&p), Some(42));
        assert_eq!(
            parse_step(Path::new("/x/.step-00000042.safetensors.tmp-1")),
            None
        );
    }
}
