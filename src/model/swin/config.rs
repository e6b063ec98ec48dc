//! `SwinConfig`: the hyperparameters of the Swin encoder and the two forward modes.
//!
//! Defaults follow microsoft/Swin-Transformer @ f82860bf `configs/swin/swin_tiny_patch4_window7_224.yaml`
//! and `config.py` (see docs/swin.md).
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

/// Which upstream behaviour the encoder reproduces (docs/swin.md, "Decisions").
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum SwinMode {
    /// Swin-Transformer-Semantic-Segmentation @ 87e6f905 `mmseg/models/backbones/swin_transformer.py`:
    /// image padded to a multiple of the patch, tokens padded to a multiple of the window *before*
    /// the cyclic shift, shift always on, per-stage output norms `norm0..norm3`.
    #[default]
    Dense,
    /// microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` (= timm at 224): no
    /// padding, shift and window shrink off where `min(H, W) <= window`, raw stage outputs.
    Official,
}

impl std::str::FromStr for SwinMode {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "dense" => Ok(Self::Dense),
            "official" => Ok(Self::Official),
            other => bail!("unknown Swin mode `{other}` (expected `dense` or `official`)"),
        }
    }
}

/// Swin Transformer encoder hyperparameters (the `swin:` config section).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SwinConfig {
    /// patch size in pixels; Swin-T yaml `PATCH_SIZE`, 4
    pub patch_size: i64,
    /// input image channels; Swin-T yaml `IN_CHANS`, 3
    pub in_chans: i64,
    /// channels of stage 0 (doubled per stage); Swin-T yaml `EMBED_DIM`, 96
    pub embed_dim: i64,
    /// blocks per stage; Swin-T yaml `DEPTHS`, [2, 2, 6, 2]
    pub depths: Vec<i64>,
    /// attention heads per stage; Swin-T yaml `NUM_HEADS`, [3, 6, 12, 24]
    pub num_heads: Vec<i64>,
    /// attention window side in tokens; Swin-T yaml `WINDOW_SIZE`, 7
    pub window_size: i64,
    /// MLP hidden width / channels; OFF `config.py` `MLP_RATIO`, 4.0
    pub mlp_ratio: f64,
    /// bias in the qkv projection; OFF `config.py` `QKV_BIAS`, true
    pub qkv_bias: bool,
    /// dropout after patch embedding and in the MLP / projection; OFF `DROP_RATE`, 0.0
    pub drop_rate: f64,
    /// dropout on the attention weights; OFF `ATTN_DROP_RATE` (model default), 0.0
    pub attn_drop_rate: f64,
    /// stochastic depth, linear from 0 to this over all blocks; Swin-T yaml `DROP_PATH_RATE`, 0.2
    pub drop_path_rate: f64,
    /// LayerNorm after the patch projection; OFF `PATCH_NORM`, true
    pub patch_norm: bool,
    /// `dense` (SEG backbone, pdcast's encoder) or `official` (classification model); pdcast, dense
    pub mode: SwinMode,
}

impl Default for SwinConfig {
    fn default() -> Self {
        Self::tiny()
    }
}

impl SwinConfig {
    /// Swin-T, `swin_tiny_patch4_window7_224` (OFF `configs/swin/swin_tiny_patch4_window7_224.yaml`,
    /// timm `swin_tiny_patch4_window7_224`), in dense mode.
    pub fn tiny() -> Self {
        Self {
            patch_size: 4,
            in_chans: 3,
            embed_dim: 96,
            depths: vec![2, 2, 6, 2],
            num_heads: vec![3, 6, 12, 24],
            window_size: 7,
            mlp_ratio: 4.0,
            qkv_bias: true,
            drop_rate: 0.0,
            attn_drop_rate: 0.0,
            drop_path_rate: 0.2,
            patch_norm: true,
            mode: SwinMode::Dense,
        }
    }

    /// The same preset in the given mode.
    pub fn with_mode(mut self, mode: SwinMode) -> Self {
        self.mode = mode;
        self
    }

    /// Number of stages (`len(depths)`).
    pub fn num_stages(&self) -> usize {
        self.depths.len()
    }

    /// Channels of each stage output: `embed_dim * 2^i` (96, 192, 384, 768 for Swin-T).
    pub fn out_channels(&self) -> Vec<i64> {
        (0..self.num_stages())
            .map(|i| self.embed_dim << i)
            .collect()
    }

    /// Nominal stride of each stage output in pixels: `patch_size * 2^i` (4, 8, 16, 32).
    pub fn strides(&self) -> Vec<i64> {
        (0..self.num_stages())
            .map(|i| self.patch_size << i)
            .collect()
    }

    /// Channels of the last stage (768 for Swin-T).
    pub fn num_features(&self) -> i64 {
        self.embed_dim << (self.num_stages().saturating_sub(1))
    }

    /// Stochastic-depth rate of every block in order: `linspace(0, drop_path_rate, sum(depths))`,
    /// as OFF `SwinTransformer.__init__` (`dpr`) and timm `calculate_drop_path_rates`.
    pub fn drop_path_rates(&self) -> Vec<f64> {
        let n: i64 = self.depths.iter().sum();
        match n {
            0 => vec![],
            1 => vec![0.0],
            n => (0..n)
                .map(|i| self.drop_path_rate * i as f64 / (n - 1) as f64)
                .collect(),
        }
    }

    /// Checks the values a constructor relies on; call once when the config is loaded.
    pub fn validate(&self) -> Result<()> {
        if self.depths.is_empty() || self.depths.len() != self.num_heads.len() {
            bail!(
                "swin: `depths` ({:?}) and `num_heads` ({:?}) must be non-empty and of equal length",
                self.depths,
                self.num_heads
            );
        }
        if self.depths.iter().any(|&d| d < 1) {
            bail!(
                "swin: every entry of `depths` must be >= 1, got {:?}",
                self.depths
            );
        }
        for (i, (&c, &h)) in self.out_channels().iter().zip(&self.num_heads).enumerate() {
            if h < 1 || c % h != 0 {
                bail!("swin: stage {i}: {c} channels are not divisible by {h} heads");
            }
        }
        if self.patch_size < 1 || self.in_chans < 1 || self.embed_dim < 1 {
            bail!("swin: `patch_size`, `in_chans` and `embed_dim` must be >= 1");
        }
        if self.window_size < 2 {
            bail!("swin: `window_size` must be >= 2, got {}", self.window_size);
        }
        if self.mlp_ratio <= 0.0 {
            bail!("swin: `mlp_ratio` must be > 0, got {}", self.mlp_ratio);
        }
        for (name, v) in [
            ("drop_rate", self.drop_rate),
            ("attn_drop_rate", self.attn_drop_rate),
            ("drop_path_rate", self.drop_path_rate),
        ] {
            if !(0.0..1.0).contains(&v) {
                bail!("swin: `{name}` must be in [0, 1), got {v}");
            }
        }
        Ok(())
    }

    /// Checks that an input of `h`×`w` pixels can go through the encoder in this mode.
    ///
    /// Dense mode takes any size >= 1 (padding). Official mode, like OFF, needs every stage map to
    /// tile into windows without padding, to be at least one window wide (so the window never
    /// shrinks below the checkpoint's bias table) and to be even before each patch merging.
    pub fn check_input_size(&self, h: i64, w: i64) -> Result<()> {
        if h < 1 || w < 1 {
            bail!("swin: input size {h}x{w} is empty");
        }
        if self.mode == SwinMode::Dense {
            return Ok(());
        }
        if h % self.patch_size != 0 || w % self.patch_size != 0 {
            bail!(
                "swin official mode: input {h}x{w} is not a multiple of the patch size {} \
                 (use --mode dense for padding)",
                self.patch_size
            );
        }
        let (mut sh, mut sw) = (h / self.patch_size, w / self.patch_size);
        for i in 0..self.num_stages() {
            let win = self.window_size;
            if sh < win || sw < win {
                bail!(
                    "swin official mode: input {h}x{w}: stage {i} map {sh}x{sw} is smaller than \
                     the {win}x{win} window (OFF would rebuild a smaller bias table; use --mode \
                     dense for padding)"
                );
            }
            if sh % win != 0 || sw % win != 0 {
                bail!(
                    "swin official mode: input {h}x{w}: stage {i} map {sh}x{sw} does not tile into \
                     {win}x{win} windows (use --mode dense for padding)"
                );
            }
            if i + 1 < self.num_stages() {
                if sh % 2 != 0 || sw % 2 != 0 {
                    bail!(
                        "swin official mode: input {h}x{w}: stage {i} map {sh}x{sw} is odd before \
                         patch merging (use --mode dense for padding)"
                    );
                }
                sh /= 2;
                sw /= 2;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiny_derived_values() {
        let c = SwinConfig::tiny();
        c.validate().unwrap();
        assert_eq!(c.out_channels(), vec![96, 192, 384, 768]);
        assert_eq!(c.strides(), vec![4, 8, 16, 32]);
        assert_eq!(c.num_features(), 768);
        let dpr = c.drop_path_rates();
        assert_eq!(dpr.len(), 12);
        assert_eq!(dpr[0], 0.0);
        assert!((dpr[11] - 0.2).abs() < 1e-12);
        assert!((dpr[1] - 0.2 / 11.0).abs() < 1e-12);
    }

    #[test]
    fn yaml_defaults_and_unknown_keys() {
        let c: SwinConfig = serde_yaml::from_str("mode: official\ndrop_path_rate: 0.3\n").unwrap();
        assert_eq!(c.mode, SwinMode::Official);
        assert_eq!(c.drop_path_rate, 0.3);
        assert_eq!(c.depths, vec![2, 2, 6, 2]);
        let err = serde_yaml::from_str::<SwinConfig>("depth: [2]\n").unwrap_err();
        assert!(err.to_string().contains("depth"), "{err}");
    }

    #[test]
    fn official_sizes() {
        let c = SwinConfig::tiny().with_mode(SwinMode::Official);
        c.check_input_size(224, 224).unwrap();
        c.check_input_size(224, 448).unwrap();
        assert!(c.check_input_size(192, 704).is_err());
        assert!(c.check_input_size(226, 224).is_err());
        SwinConfig::tiny().check_input_size(191, 703).unwrap();
    }
}
