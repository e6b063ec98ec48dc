//! The `model:` section of a run config: which network, its parts' settings (defaults = the
//! paper's), and where pretrained weights come from.
use crate::model::adapter::CODEPS_CHANNELS;
use crate::model::codeps_plus::CodepsPlusConfig;
use crate::model::depth_decoder::DepthDecoderConfig;
use crate::model::depth_ps_plus::DepthPsPlusConfig;
use crate::model::forecast::ForecastConfig;
use crate::model::panoptic_decoder::PanopticDecoderConfig;
use crate::model::swin::SwinConfig;
use crate::model::temporal::TemporalConfig;
use serde::{Deserialize, Serialize};

/// Models a config may name (docs/architecture.md, docs/baselines.md).
pub const MODELS: &[&str] = &["pdcast", "codeps_plus", "depth_ps_plus", "oracle"];

/// Which network a run trains and how it is built.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// `pdcast`, `codeps_plus`, `depth_ps_plus` or `oracle` (docs/architecture.md)
    pub name: String,
    /// Swin encoder; default Swin-T (`swin_tiny_patch4_window7_224`), dense mode
    pub encoder: SwinConfig,
    /// spatio-temporal module
    pub temporal: TemporalConfig,
    /// recursive forecasting module
    pub forecast: ForecastConfig,
    /// widths of the five decoder inputs (strides 2..32); default CoDEPS's ResNet-101 widths
    /// 64/256/512/1024/2048 so that CoDEPS decoders load unchanged
    pub decoder_channels: [i64; 5],
    pub depth_decoder: DepthDecoderConfig,
    /// `num_classes` is taken from `data.label_set`
    pub panoptic_decoder: PanopticDecoderConfig,
    /// safetensors files (from tools/convert_weights.py) loaded strictly after construction
    pub init: Vec<InitWeights>,
    /// CoDEPS(+) only: its own k and forecasting block (defaults: k = `data.past_frames`,
    /// reduction 4, two causal 3D convolutions)
    pub codeps_plus: CodepsPlusConfig,
    /// [Depth + PS](+) only: which branches a run trains (default `both`)
    pub depth_ps_plus: DepthPsPlusConfig,
    /// PoseNet's input normalisation: `monodepth2` (default) or `imagenet` (CoDEPS pose weights)
    pub pose_input: crate::model::pose::PoseInput,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            name: "pdcast".into(),
            encoder: SwinConfig::tiny(),
            temporal: TemporalConfig::default(),
            forecast: ForecastConfig::default(),
            decoder_channels: CODEPS_CHANNELS,
            depth_decoder: DepthDecoderConfig::default(),
            panoptic_decoder: PanopticDecoderConfig::default(),
            init: vec![],
            codeps_plus: CodepsPlusConfig::default(),
            depth_ps_plus: DepthPsPlusConfig::default(),
            pose_input: Default::default(),
        }
    }
}

/// One pretrained file and the variable prefix it initialises.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(default, deny_unknown_fields)]
pub struct InitWeights {
    /// path to a converted `.safetensors` file
    pub file: String,
    /// prefix of the model's variables this file fills (e.g. `encoder.`); empty = whole model
    pub prefix: String,
    /// model variables under `prefix` that the file may lack (name prefixes, e.g. `norm`)
    pub allow_missing: Vec<String>,
}

impl ModelConfig {
    /// Check what the constructors rely on, so a bad value is an `error:` naming the key instead
    /// of a panic while the network is built.
    pub fn validate(&self, data: &crate::data::config::DataConfig) -> anyhow::Result<()> {
        use anyhow::{bail, Context};
        // Unknown names are the registry's to reject (the engine also trains tasks of its own).
        if !MODELS.contains(&self.name.as_str()) {
            return Ok(());
        }
        self.depth_decoder
            .validate()
            .context("key `model.depth_decoder`")?;
        if self.name == "codeps_plus" {
            // its k against data.past_frames is checked where k is resolved (registry)
            return Ok(());
        }
        // The Swin-based models: encoder, (temporal), forecasting module, adapter.
        self.encoder.validate().context("key `model.encoder`")?;
        let stages = self.encoder.depths.len();
        if stages != 4 {
            bail!("key `model.encoder.depths`: the decoders need 4 Swin stages (strides 4..32), got {stages}");
        }
        if self.name == "oracle" {
            return Ok(());
        }
        if data.past_frames < 2 {
            bail!(
                "key `data.past_frames`: `{}` needs at least 2 (the DPC runs over the frames before t)",
                self.name
            );
        }
        let f = &self.forecast;
        if f.num_heads.len() != stages {
            bail!(
                "key `model.forecast.num_heads`: one entry per encoder stage ({stages}), got {:?}",
                f.num_heads
            );
        }
        if f.embed_dim < 1 || f.num_heads.iter().any(|&h| h < 1 || f.embed_dim % h != 0) {
            bail!(
                "key `model.forecast`: `embed_dim` ({}) must be a positive multiple of every head count {:?}",
                f.embed_dim,
                f.num_heads
            );
        }
        if f.depth < 1 {
            bail!("key `model.forecast.depth`: must be at least 1");
        }
        if !(0.0..=1.0).contains(&f.reading_grad) {
            bail!(
                "key `model.forecast.reading_grad`: a share in [0, 1], got {}",
                f.reading_grad
            );
        }
        if self.temporal.depth < 1 {
            bail!("key `model.temporal.depth`: must be at least 1");
        }
        if self.temporal.dpc_branch_mult.is_nan() || self.temporal.dpc_branch_mult <= 0.0 {
            bail!("key `model.temporal.dpc_branch_mult`: must be > 0");
        }
        Ok(())
    }
}
