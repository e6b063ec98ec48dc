//! Run configuration: strict YAML, `--set` overrides, defaults documented on the fields.
//!
//! Loading goes YAML text -> `serde_yaml::Value` -> overrides applied -> typed `Config` with
//! `deny_unknown_fields` everywhere, so an unknown or misspelt key is an error naming the key's
//! dotted path and the file. The resolved config (all defaults filled in) is what a run saves.
use crate::data::DataConfig;
use crate::device::{CudnnConfig, DeviceChoice, Precision};
use crate::loss::LossConfig;
use crate::model::ModelConfig;
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use serde_yaml::Value;
use std::path::Path;

mod engine;
pub use engine::{
    DistBackend, DistConfig, FlatDepthConfig, NonFinitePolicy, OptimConfig, OptimKind,
    ParamGroupConfig, PostProcessConfig, ScheduleConfig, ScheduleKind, TrainConfig,
};

/// A whole run: what to train, on what, and how.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// run name: the run directory is `checkpoints/<name>` unless `--run-dir` is given
    pub name: String,
    /// base seed of every random choice (torch generators, data order, augmentation)
    pub seed: u64,
    /// `auto` (CUDA if available), `cpu` or `cuda`
    pub device: DeviceChoice,
    /// `fp32` or `bf16` (autocast of the forward pass; weights and optimiser stay fp32)
    pub precision: Precision,
    /// cuDNN's algorithm choice (`default`, `deterministic`, `benchmark`) and TF32 (CUDA only)
    pub cudnn: CudnnConfig,
    /// libtorch intra-op threads; 0 = libtorch's default
    pub threads: i32,
    pub model: ModelConfig,
    pub data: DataConfig,
    pub loss: LossConfig,
    pub optim: OptimConfig,
    pub schedule: ScheduleConfig,
    pub train: TrainConfig,
    /// panoptic post-processing of validation, pictures, `eval` and `predict`
    pub postprocess: PostProcessConfig,
}

impl Config {
    /// Read `path`, apply `key=value` overrides, and check every key.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Config> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading config {}", path.display()))?;
        let blank = |l: &str| l.trim().is_empty() || l.trim_start().starts_with('#');
        if text.lines().all(blank) {
            bail!(
                "config {}: the file is empty (no keys; see configs/ for examples)",
                path.display()
            );
        }
        Self::from_yaml(&text, overrides).with_context(|| format!("config {}", path.display()))
    }

    /// Parse YAML text with overrides; errors name the dotted key.
    pub fn from_yaml(text: &str, overrides: &[String]) -> Result<Config> {
        let mut value: Value =
            serde_yaml::from_str(text).map_err(|e| anyhow!("invalid YAML: {e}"))?;
        if value.is_null() {
            value = Value::Mapping(Default::default());
        }
        for o in overrides {
            apply_override(&mut value, o)?;
        }
        apply_loss_preset(&mut value)?;
        let cfg: Config = serde_path_to_error::deserialize(value).map_err(|e| {
            let path = e.path().to_string();
            anyhow!("key `{path}`: {}", e.into_inner())
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The resolved config as YAML (every default written out).
    pub fn to_yaml(&self) -> String {
        // Serialising plain data structs cannot fail.
        serde_yaml::to_string(self).unwrap_or_default()
    }

    fn validate(&self) -> Result<()> {
        let t = &self.train;
        if t.steps == 0 {
            bail!("key `train.steps`: must be at least 1");
        }
        if t.accumulate == 0 {
            bail!("key `train.accumulate`: must be at least 1");
        }
        if t.checkpoint_every == 0 {
            bail!("key `train.checkpoint_every`: must be at least 1");
        }
        if t.keep_last == 0 {
            bail!("key `train.keep_last`: must be at least 1");
        }
        if t.clip_grad_norm < 0.0 {
            bail!("key `train.clip_grad_norm`: must be >= 0");
        }
        let f = &t.flat_depth;
        if !(f.spread >= 0.0 && f.spread.is_finite()) {
            bail!("key `train.flat_depth.spread`: must be >= 0 (0 turns the warning off)");
        }
        if f.logged_steps == 0 {
            bail!("key `train.flat_depth.logged_steps`: must be at least 1");
        }
        let d = &self.train.distributed;
        if !(d.bucket_mb > 0.0 && d.bucket_mb.is_finite()) {
            bail!("key `train.distributed.bucket_mb`: must be > 0");
        }
        if !(d.timeout_s > 0.0 && d.timeout_s.is_finite()) {
            bail!("key `train.distributed.timeout_s`: must be > 0");
        }
        match t.best_metric.as_str() {
            "loss" => {}
            "val_pdcq" if t.val_every > 0 => {}
            "val_pdcq" => bail!("key `train.best_metric`: `val_pdcq` needs `train.val_every` > 0"),
            other => bail!("key `train.best_metric`: `loss` or `val_pdcq` (got `{other}`)"),
        }
        if self.data.batch_size == 0 {
            bail!("key `data.batch_size`: must be at least 1");
        }
        if self.threads < 0 {
            bail!(
                "key `threads`: must be >= 0 (0 = libtorch's default), got {}",
                self.threads
            );
        }
        self.optim.validate()?;
        self.schedule.validate(t.steps)?;
        self.data.validate_values()?;
        self.postprocess.validate()?;
        self.model.validate(&self.data)?;
        Ok(())
    }
}

/// The `model.name` the config file `path` (with `overrides`) sets, the default name when its
/// `model` section gives none; `None` when it has no `model` section (a data-only config).
pub fn named_model(path: &Path, overrides: &[String]) -> Result<Option<String>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading config {}", path.display()))?;
    let mut value: Value = serde_yaml::from_str(&text)
        .map_err(|e| anyhow!("config {}: invalid YAML: {e}", path.display()))?;
    for o in overrides {
        apply_override(&mut value, o).with_context(|| format!("config {}", path.display()))?;
    }
    Ok(value.get("model").map(|m| {
        m.get("name")
            .and_then(Value::as_str)
            .map_or_else(|| ModelConfig::default().name, str::to_string)
    }))
}

/// The dotted keys whose values differ between two YAML texts (a key only one side has counts);
/// sorted. A text that does not parse differs as a whole (`<whole config>`).
pub fn differing_keys(a: &str, b: &str) -> Vec<String> {
    fn walk(prefix: &str, a: Option<&Value>, b: Option<&Value>, out: &mut Vec<String>) {
        match (a, b) {
            (Some(Value::Mapping(x)), Some(Value::Mapping(y))) => {
                let name = |k: &Value| match k {
                    Value::String(s) => s.clone(),
                    k => serde_yaml::to_string(k)
                        .unwrap_or_default()
                        .trim()
                        .to_string(),
                };
                let mut keys: Vec<&Value> = x.keys().chain(y.keys()).collect();
                keys.sort_by_key(|k| name(k));
                keys.dedup();
                for key in keys {
                    let path = match prefix {
                        "" => name(key),
                        p => format!("{p}.{}", name(key)),
                    };
                    walk(&path, x.get(key), y.get(key), out);
                }
            }
            (x, y) if x != y => out.push(prefix.to_string()),
            _ => {}
        }
    }
    let parse = |t: &str| serde_yaml::from_str::<Value>(t).ok();
    match (parse(a), parse(b)) {
        (Some(x), Some(y)) => {
            let mut out = Vec::new();
            walk("", Some(&x), Some(&y), &mut out);
            out
        }
        _ => vec!["<whole config>".into()],
    }
}

/// Apply one `a.b.c=value` override; `value` is parsed as YAML (`1e-4`, `true`, `[0, 1]`, `cpu`).
/// Fill the keys of `loss.preset`'s balance that the config leaves unset (the preset's values
/// are in `crate::loss::LossPreset`). A resolved config has every key set, so this is a no-op
/// when it is loaded again.
fn apply_loss_preset(root: &mut Value) -> Result<()> {
    let Some(loss) = root.get_mut("loss").filter(|l| l.is_mapping()) else {
        return Ok(());
    };
    let Some(preset) = loss.get("preset").cloned() else {
        return Ok(());
    };
    let preset: crate::loss::LossPreset = serde_yaml::from_value(preset)
        .map_err(|e| anyhow!("key `loss.preset`: {e} (paper, codeps or panoptic_deeplab)"))?;
    fill_unset(loss, &preset.defaults());
    Ok(())
}

/// Copy into `dst` every key of `defaults` it lacks (or holds as null), recursively; a value
/// that is not a mapping where `defaults` has one is left for deserialisation to name.
fn fill_unset(dst: &mut Value, defaults: &Value) {
    if dst.is_null() {
        *dst = defaults.clone();
        return;
    }
    if let (Value::Mapping(d), Value::Mapping(s)) = (dst, defaults) {
        for (k, v) in s {
            match d.get_mut(k) {
                Some(x) => fill_unset(x, v),
                None => {
                    d.insert(k.clone(), v.clone());
                }
            }
        }
    }
}

pub fn apply_override(root: &mut Value, spec: &str) -> Result<()> {
    let (key, raw) = spec
        .split_once('=')
        .ok_or_else(|| anyhow!("--set `{spec}`: expected key=value"))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|k| k.is_empty()) {
        bail!("--set `{spec}`: empty key segment");
    }
    let new: Value = serde_yaml::from_str(raw)
        .map_err(|e| anyhow!("--set `{spec}`: value is not valid YAML: {e}"))?;
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = root;
    for (i, part) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        if cur.is_null() {
            if part.parse::<usize>().is_ok() {
                // `model.init.3.file=x` where the config has no `model.init` list
                bail!(
                    "--set `{spec}`: index {part} is out of range: `{}` has no entries in the config",
                    parts[..i].join(".")
                );
            }
            *cur = Value::Mapping(Default::default());
        }
        cur = match cur {
            // a list element by index: `model.init.0.file=...`
            Value::Sequence(seq) => {
                let idx: usize = part.parse().map_err(|_| {
                    anyhow!(
                        "--set `{spec}`: `{}` is a list, `{part}` is not an index",
                        parts[..i].join(".")
                    )
                })?;
                let len = seq.len();
                seq.get_mut(idx).ok_or_else(|| {
                    anyhow!(
                        "--set `{spec}`: index {idx} is out of range: `{}` has {len} entries",
                        parts[..i].join(".")
                    )
                })?
            }
            Value::Mapping(map) => map
                .entry(Value::String(part.to_string()))
                .or_insert(Value::Null),
            _ => bail!(
                "--set `{spec}`: `{}` is not a mapping",
                parts[..i].join(".")
            ),
        };
        if last {
            *cur = new;
            return Ok(());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip() {
        let c = Config::from_yaml("", &[]).unwrap();
        let back = Config::from_yaml(&c.to_yaml(), &[]).unwrap();
        assert_eq!(c, back);
    }

    #[test]
    fn unknown_key_is_named_with_its_path() {
        let e = Config::from_yaml("train:\n  stepz: 3\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("train.stepz"), "{e}");
        let e = Config::from_yaml("optim:\n  lr: 1e-3\n  betaz: [0.9, 0.99]\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("betaz"), "{e}");
    }

    #[test]
    fn overrides_set_nested_keys_and_are_checked() {
        let c = Config::from_yaml(
            "train:\n  steps: 3\n",
            &["train.steps=7".into(), "optim.lr=0.5".into()],
        )
        .unwrap();
        assert_eq!(c.train.steps, 7);
        assert_eq!(c.optim.lr, 0.5);
        assert!(Config::from_yaml("", &["train.nope=1".into()]).is_err());
        assert!(Config::from_yaml("", &["train.steps".into()]).is_err());
        assert!(Config::from_yaml("", &["train.steps=abc".into()]).is_err());
        let c = Config::from_yaml(
            "model:\n  init:\n    - file: a\n",
            &["model.init.0.file=b".into()],
        )
        .unwrap();
        assert_eq!(c.model.init[0].file, "b");
        assert!(
            Config::from_yaml("model:\n  init: []\n", &["model.init.0.file=b".into()]).is_err()
        );
        assert!(Config::from_yaml("", &["model.init.x=b".into()]).is_err());
    }

    #[test]
    fn differing_keys_are_listed_by_path() {
        let a = "optim:\n  lr: 0.1\n  kind: adam\ntrain:\n  steps: 3\n";
        let b = "optim:\n  lr: 0.2\n  kind: adam\ntrain:\n  steps: 3\n  extra: 1\nseed: 4\n";
        assert_eq!(
            differing_keys(a, b),
            vec!["optim.lr", "seed", "train.extra"]
        );
        assert!(differing_keys(a, a).is_empty());
        assert_eq!(differing_keys(a, ": ["), vec!["<whole config>"]);
    }

    #[test]
    fn set_index_out_of_range_and_negative_threads_are_named() {
        let err = |yaml: &str, set: &str| {
            format!("{:#}", Config::from_yaml(yaml, &[set.into()]).unwrap_err())
        };
        let e = err("", "model.init.3.file=x");
        assert!(
            e.contains("index 3 is out of range") && e.contains("model.init"),
            "{e}"
        );
        let e = err("model:\n  init:\n    - file: a\n", "model.init.1.file=x");
        assert!(
            e.contains("index 1 is out of range: `model.init` has 1 entries"),
            "{e}"
        );
        let e = err("", "threads=-1");
        assert!(e.contains("key `threads`"), "{e}");
    }

    #[test]
    fn invalid_values_are_refused() {
        assert!(Config::from_yaml("train:\n  accumulate: 0\n", &[]).is_err());
        assert!(Config::from_yaml("device: tpu\n", &[]).is_err());
        assert!(Config::from_yaml("train:\n  best_metric: val_pdcq\n", &[]).is_err());
        assert!(
            Config::from_yaml("train:\n  best_metric: val_pdcq\n  val_every: 5\n", &[]).is_ok()
        );
        assert!(Config::from_yaml("train:\n  best_metric: accuracy\n", &[]).is_err());
        let err = |yaml: &str| format!("{:#}", Config::from_yaml(yaml, &[]).unwrap_err());
        // model and data values a constructor would panic on are refused at load, by key
        let e = err("model:\n  encoder:\n    num_heads: [3, 6, 12]\n");
        assert!(
            e.contains("model.encoder") && e.contains("num_heads"),
            "{e}"
        );
        let e = err("model:\n  encoder:\n    depths: [2, 2, 6]\n    num_heads: [3, 6, 12]\n");
        assert!(e.contains("model.encoder.depths"), "{e}");
        let e = err("model:\n  forecast:\n    num_heads: []\n");
        assert!(e.contains("model.forecast.num_heads"), "{e}");
        let e = err("model:\n  forecast:\n    embed_dim: 100\n");
        assert!(e.contains("model.forecast"), "{e}");
        let e = err("data:\n  past_frames: 1\n");
        assert!(e.contains("data.past_frames"), "{e}");
        assert!(Config::from_yaml("model: {name: oracle}\ndata:\n  past_frames: 1\n", &[]).is_ok());
        use crate::loss::{InstanceReduction, PhotometricImages};
        let c = Config::from_yaml(
            "loss:\n  instance_reduction: mean\n  photometric_images: augmented\n",
            &[],
        )
        .unwrap();
        assert_eq!(c.loss.instance_reduction, InstanceReduction::Mean);
        assert_eq!(c.loss.photometric_images, PhotometricImages::Augmented);
        let c = Config::from_yaml("model:\n  pose_input: imagenet\n", &[]).unwrap();
        assert_eq!(c.model.pose_input, crate::model::pose::PoseInput::Imagenet);
        let e = err("loss:\n  instance_reduction: median\n");
        assert!(e.contains("loss.instance_reduction"), "{e}");
        let e = err("postprocess:\n  nms_kernel: 6\n");
        assert!(e.contains("postprocess.nms_kernel"), "{e}");
        let c = Config::from_yaml("postprocess:\n  stuff_area: 2048\n", &[]).unwrap();
        assert_eq!((c.postprocess.stuff_area, c.postprocess.top_k), (2048, 200));
        let e = err("data:\n  crop_scale: [0.5, 2.0]\n");
        assert!(e.contains("data.crop_scale"), "{e}");
    }
}
