//! The engine's own config sections: `train` (loop, checkpoints, logging, distributed),
//! `optim`, `schedule` and `postprocess`. Their code lives in `train/` (optim.rs, schedule.rs
//! implement the behaviour on these types) and `metrics/postprocess.rs`; the types live here so
//! that `config` imports no engine code and the engine imports the config, never both ways.
use serde::{Deserialize, Serialize};

/// Post-processing parameters (CoDEPS `panoptic_fusion` defaults); the `postprocess:` config
/// section, used by validation, the TensorBoard pictures, `eval` and `predict`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PostProcessConfig {
    /// centre score threshold; Panoptic-DeepLab 0.1
    pub center_threshold: f64,
    /// NMS max-pool kernel; 7
    pub nms_kernel: i64,
    /// most centres kept per image; 200
    pub top_k: i64,
    /// stuff segments smaller than this many pixels become void; CoDEPS 0 (Panoptic-DeepLab 2048)
    pub stuff_area: i64,
}

impl PostProcessConfig {
    /// Ranges the fusion relies on (an even NMS kernel would shift the pooled map).
    pub fn validate(&self) -> anyhow::Result<()> {
        if self.nms_kernel < 1 || self.nms_kernel % 2 == 0 {
            anyhow::bail!(
                "key `postprocess.nms_kernel`: must be odd and >= 1 (got {})",
                self.nms_kernel
            );
        }
        if self.top_k < 1 {
            anyhow::bail!("key `postprocess.top_k`: must be >= 1 (got {})", self.top_k);
        }
        if !(0.0..1.0).contains(&self.center_threshold) {
            anyhow::bail!(
                "key `postprocess.center_threshold`: must lie in [0, 1) (got {})",
                self.center_threshold
            );
        }
        if self.stuff_area < 0 {
            anyhow::bail!(
                "key `postprocess.stuff_area`: must be >= 0 (got {})",
                self.stuff_area
            );
        }
        Ok(())
    }
}

impl Default for PostProcessConfig {
    fn default() -> Self {
        Self {
            center_threshold: 0.1,
            nms_kernel: 7,
            top_k: 200,
            stuff_area: 0,
        }
    }
}

/// What happens when the loss (or the gradient norm) is NaN or infinite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum NonFinitePolicy {
    /// skip the optimiser step, log it, go on
    #[default]
    Skip,
    /// write a checkpoint of the last good state and stop with an error
    Stop,
}

/// The `train:` section: loop length, accumulation, logging and checkpointing.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// optimiser steps of the whole run
    pub steps: u64,
    /// micro-batches per optimiser step (gradient accumulation)
    pub accumulate: u64,
    /// clip the global L2 gradient norm to this value; 0 = no clipping
    pub clip_grad_norm: f64,
    /// policy for a non-finite loss or gradient norm
    pub non_finite: NonFinitePolicy,
    /// variables whose name starts with one of these prefixes are frozen (no grad, no update)
    pub freeze: Vec<String>,
    /// write a checkpoint every N optimiser steps (and at the end)
    pub checkpoint_every: u64,
    /// keep the newest N step checkpoints
    pub keep_last: usize,
    /// also keep the checkpoint with the best `best_metric`
    pub keep_best: bool,
    /// metric that ranks checkpoints: `loss` = mean training loss since the previous checkpoint
    /// (lower is better), `val_pdcq` = the mean PDC-Q of the latest validation (higher is better;
    /// needs `val_every`)
    pub best_metric: String,
    /// validate every N optimiser steps (PDC-Q, PQ, depth on the val split); 0 = never
    pub val_every: u64,
    /// validation samples per run (the first ones of the val split, fixed order); 0 = the whole split
    pub val_samples: usize,
    /// log scalars to TensorBoard every N steps
    pub log_every: u64,
    /// log prediction pictures to TensorBoard every N steps; 0 = never
    pub image_every: u64,
    /// progress on stderr: an indicatif bar on a terminal, else a line every 10 % of the run
    /// (`crate::progress`); default true
    pub progress: bool,
    /// training-mode BatchNorm statistics over the global batch of all ranks (SyncBatchNorm);
    /// false = per-rank statistics, DistributedDataParallel's default
    pub sync_batchnorm: bool,
    /// data-parallel settings, used when launched with several ranks (torchrun)
    pub distributed: DistConfig,
    /// the warning for a depth map gone flat (docs/config.md, `train.flat_depth`)
    pub flat_depth: FlatDepthConfig,
}

/// `train.distributed`: how ranks talk (docs/config.md, "Distributed training").
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DistConfig {
    /// gradient all-reduce bucket size in MiB (DDP's `bucket_cap_mb`)
    pub bucket_mb: f64,
    /// seconds a collective (or the rendezvous) may wait for the other ranks before the run
    /// stops with an error naming the missing ranks
    pub timeout_s: f64,
    /// `auto` (NCCL for CUDA tensors when built in, else Gloo), `gloo`
    pub backend: DistBackend,
    /// rank 0's BatchNorm running statistics to every rank before each step (DDP's default)
    pub broadcast_buffers: bool,
    /// also form a process group when the job has one process (`torchrun --nproc-per-node 1`):
    /// the backend and SyncBatchNorm's all-reduce then run on one rank, which checks them on a
    /// machine with one GPU (`make gpu-check`); default false (a plain single-process run)
    pub single_rank: bool,
}

impl Default for DistConfig {
    fn default() -> Self {
        Self {
            bucket_mb: 25.0,
            timeout_s: 1800.0,
            backend: DistBackend::Auto,
            broadcast_buffers: true,
            single_rank: false,
        }
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum DistBackend {
    #[default]
    Auto,
    Gloo,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 1000,
            accumulate: 1,
            clip_grad_norm: 0.0,
            non_finite: NonFinitePolicy::Skip,
            freeze: vec![],
            checkpoint_every: 500,
            keep_last: 3,
            keep_best: true,
            best_metric: "loss".into(),
            val_every: 0,
            val_samples: 16,
            log_every: 10,
            image_every: 0,
            progress: true,
            sync_batchnorm: false,
            distributed: DistConfig::default(),
            flat_depth: FlatDepthConfig::default(),
        }
    }
}

/// `train.flat_depth`: warn once when the spatial spread of the predicted log-depth (the
/// `depth_spread` term: its standard deviation over an image's pixels, averaged over the
/// batch) stays below `spread` for `logged_steps` logged steps in a row.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FlatDepthConfig {
    /// spread of the log-depth below which a map counts as flat; 0 turns the warning off
    pub spread: f64,
    /// logged steps (every `train.log_every`) in a row below `spread` before the warning
    pub logged_steps: u64,
}

impl Default for FlatDepthConfig {
    fn default() -> Self {
        Self {
            spread: 0.005,
            logged_steps: 5,
        }
    }
}

/// `adam` (L2 weight decay added to the gradient) or `adamw` (decoupled decay).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OptimKind {
    #[default]
    Adam,
    Adamw,
}

/// A parameter group: every trainable variable whose name starts with `prefix`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ParamGroupConfig {
    /// variable-name prefix, e.g. `encoder.`; the first matching group wins
    pub prefix: String,
    /// learning-rate multiplier of the group (e.g. 0.1 for a pretrained backbone)
    pub lr_mult: f64,
    /// weight decay of the group; none = the optimiser's
    pub weight_decay: Option<f64>,
}

impl Default for ParamGroupConfig {
    fn default() -> Self {
        Self {
            prefix: String::new(),
            lr_mult: 1.0,
            weight_decay: None,
        }
    }
}

/// The `optim:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    /// `adam` (the paper) or `adamw`
    pub kind: OptimKind,
    /// base learning rate; the paper trains PDCast with Adam at 1e-4
    pub lr: f64,
    /// Adam (beta1, beta2); PyTorch default (0.9, 0.999)
    pub betas: [f64; 2],
    /// Adam epsilon; PyTorch default 1e-8
    pub eps: f64,
    /// weight decay (L2 for adam, decoupled for adamw); default 0
    pub weight_decay: f64,
    /// parameter groups by name prefix (others use the base settings)
    pub groups: Vec<ParamGroupConfig>,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            kind: OptimKind::Adam,
            lr: 1e-4,
            betas: [0.9, 0.999],
            eps: 1e-8,
            weight_decay: 0.0,
            groups: vec![],
        }
    }
}

/// `constant`, `poly` or `cosine`, each after an optional linear warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ScheduleKind {
    /// the base rate throughout (the paper: Adam at a fixed 1e-4)
    #[default]
    Constant,
    /// (1 - progress)^power decay to `min_lr`
    Poly,
    /// half-cosine decay to `min_lr`
    Cosine,
}

/// The `schedule:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ScheduleConfig {
    pub kind: ScheduleKind,
    /// linear warm-up steps from `warmup_factor * lr` to `lr`; 0 = none
    pub warmup_steps: u64,
    /// starting fraction of the base rate during warm-up
    pub warmup_factor: f64,
    /// exponent of `poly` (Panoptic-DeepLab uses 0.9)
    pub power: f64,
    /// final learning rate of `poly`/`cosine`
    pub min_lr: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self {
            kind: ScheduleKind::Constant,
            warmup_steps: 0,
            warmup_factor: 0.001,
            power: 0.9,
            min_lr: 0.0,
        }
    }
}
