//! `SwinTransformer`: the encoder (patch embedding, four `BasicLayer` stages, stage outputs).
//!
//! Names as microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` (`patch_embed`,
//! `layers.{i}`, downsample at the end of stage i) plus the per-stage output norms `norm{i}` of
//! Swin-Transformer-Semantic-Segmentation @ 87e6f905 `mmseg/models/backbones/swin_transformer.py`
//! in dense mode. No classification `norm` / `head` (docs/swin.md).
use tch::nn::{self, Module};
use tch::Tensor;

use super::block::{layer_norm, BlockConfig};
use super::config::{SwinConfig, SwinMode};
use super::ops::dropout;
use super::patch_embed::PatchEmbed;
use super::stage::{tokens_to_nchw, BasicLayer};

/// Swin encoder producing one feature map per stage.
#[derive(Debug)]
pub struct SwinTransformer {
    patch_embed: PatchEmbed,
    layers: Vec<BasicLayer>,
    /// `norm0..norm{n-1}`, dense mode only
    stage_norms: Vec<nn::LayerNorm>,
    cfg: SwinConfig,
    out_channels: Vec<i64>,
    strides: Vec<i64>,
}

impl SwinTransformer {
    /// Builds the encoder at `p` (`cfg` validated by [`SwinConfig::validate`]).
    pub fn new(p: nn::Path, cfg: &SwinConfig) -> Self {
        let patch_embed = PatchEmbed::new(
            &p / "patch_embed",
            cfg.in_chans,
            cfg.embed_dim,
            cfg.patch_size,
            cfg.patch_norm,
        );
        let dpr = cfg.drop_path_rates();
        let mut start = 0usize;
        let n = cfg.num_stages();
        let layers = (0..n)
            .map(|i| {
                let depth = cfg.depths[i] as usize;
                let rates = &dpr[start..start + depth];
                start += depth;
                BasicLayer::new(
                    &p / "layers" / i,
                    &BlockConfig::for_stage(cfg, i),
                    depth,
                    rates,
                    i + 1 < n,
                )
            })
            .collect();
        let out_channels = cfg.out_channels();
        let stage_norms = match cfg.mode {
            SwinMode::Dense => out_channels
                .iter()
                .enumerate()
                .map(|(i, &c)| layer_norm(&p / format!("norm{i}"), c))
                .collect(),
            SwinMode::Official => vec![],
        };
        Self {
            patch_embed,
            layers,
            stage_norms,
            cfg: cfg.clone(),
            out_channels,
            strides: cfg.strides(),
        }
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &SwinConfig {
        &self.cfg
    }

    /// Channels of the stage outputs (96, 192, 384, 768 for Swin-T).
    pub fn out_channels(&self) -> &[i64] {
        &self.out_channels
    }

    /// Nominal strides of the stage outputs (4, 8, 16, 32).
    pub fn strides(&self) -> &[i64] {
        &self.strides
    }

    /// Variable-name prefixes that ImageNet checkpoints lack and that keep their initial value
    /// (LayerNorm weight 1, bias 0) when loading one, as SEG's `load_checkpoint(strict=False)`:
    /// `norm0.`..`norm3.` in dense mode, none in official mode. Pass to `weights::load_strict`.
    pub fn pretrained_allow_missing(&self) -> Vec<String> {
        (0..self.stage_norms.len())
            .map(|i| format!("norm{i}."))
            .collect()
    }

    /// Stage outputs.
    ///
    /// # Shapes
    /// `[B, 3, H, W]` (normalised image) -> `[B, C_i, H_i, W_i]` for i = 0..3 with
    /// `C_i = 96·2^i`, `H_i = ceil(H / 2^(i+2))` (dense; exact division in official mode).
    /// Dense outputs are after `norm{i}`; official outputs are the raw stage outputs. Official
    /// mode equals OFF only for sizes accepted by [`SwinConfig::check_input_size`].
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Vec<Tensor> {
        // [B, 3, H, W] -> 4 x [B, C_i, H/2^(i+2), W/2^(i+2)]
        let (tokens, h, w) = self.patch_embed.forward(x); // [B, H/4*W/4, 96]
        let mut x = dropout(&tokens, self.cfg.drop_rate, train); // OFF `pos_drop`
        let (mut h, mut w) = (h, w);
        let mut outs = Vec::with_capacity(self.layers.len());
        for (i, layer) in self.layers.iter().enumerate() {
            let out = layer.forward_t(&x, h, w, train);
            let y = match self.stage_norms.get(i) {
                Some(norm) => norm.forward(&out.x),
                None => out.x.shallow_clone(),
            };
            outs.push(tokens_to_nchw(&y, out.h, out.w)); // [B, C_i, H_i, W_i]
            if let Some((next, h2, w2)) = out.down {
                (x, h, w) = (next, h2, w2);
            }
        }
        outs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// The variable set equals the official checkpoint's parameter keys (OFF state dict): 173
    /// parameters minus `norm.*` and `head.*` (4) = 169, plus `norm0..3` (8) in dense mode.
    #[test]
    fn variable_names_match_official_layout() {
        let vs = nn::VarStore::new(Device::Cpu);
        let _m = SwinTransformer::new(vs.root(), &SwinConfig::tiny().with_mode(SwinMode::Official));
        let vars = vs.variables();
        assert_eq!(vars.len(), 169);
        let shape = |k: &str| vars.get(k).unwrap_or_else(|| panic!("missing {k}")).size();
        assert_eq!(shape("patch_embed.proj.weight"), vec![96, 3, 4, 4]);
        assert_eq!(shape("patch_embed.norm.bias"), vec![96]);
        assert_eq!(
            shape("layers.0.blocks.1.attn.relative_position_bias_table"),
            vec![169, 3]
        );
        assert_eq!(shape("layers.2.blocks.5.attn.qkv.weight"), vec![1152, 384]);
        assert_eq!(shape("layers.3.blocks.1.mlp.fc2.weight"), vec![768, 3072]);
        assert_eq!(
            shape("layers.0.downsample.reduction.weight"),
            vec![192, 384]
        );
        assert_eq!(shape("layers.2.downsample.norm.weight"), vec![1536]);
        assert!(!vars.contains_key("layers.3.downsample.reduction.weight"));
        assert!(!vars
            .keys()
            .any(|k| k.contains("relative_position_index") || k.contains("__")));
        let n: i64 = vars.values().map(|t| t.numel() as i64).sum();
        // 28,288,354 with head (768*1000 + 1000) and final norm (2*768)
        assert_eq!(n, 28_288_354 - 769_000 - 1536);

        let vs = nn::VarStore::new(Device::Cpu);
        let m = SwinTransformer::new(vs.root(), &SwinConfig::tiny());
        let vars = vs.variables();
        assert_eq!(vars.len(), 177);
        assert_eq!(vars["norm3.weight"].size(), vec![768]);
        assert_eq!(
            m.pretrained_allow_missing(),
            vec!["norm0.", "norm1.", "norm2.", "norm3."]
        );
        let n: i64 = vars.values().map(|t| t.numel() as i64).sum();
        assert_eq!(n, 27_520_698); // SEG backbone's state dict
    }

    #[test]
    fn dense_output_shapes() {
        let vs = nn::VarStore::new(Device::Cpu);
        let m = SwinTransformer::new(vs.root(), &SwinConfig::tiny());
        let x = Tensor::randn([1, 3, 75, 250], (Kind::Float, Device::Cpu));
        let outs = tch::no_grad(|| m.forward_t(&x, false));
        let sizes: Vec<Vec<i64>> = outs.iter().map(|t| t.size()).collect();
        // 75x250 -> pad 76x252 -> 19x63 -> 10x32 -> 5x16 -> 3x8
        assert_eq!(
            sizes,
            vec![
                vec![1, 96, 19, 63],
                vec![1, 192, 10, 32],
                vec![1, 384, 5, 16],
                vec![1, 768, 3, 8]
            ]
        );
        assert_eq!(m.out_channels(), &[96, 192, 384, 768]);
        assert_eq!(m.strides(), &[4, 8, 16, 32]);
    }

    #[test]
    fn gradients_reach_every_variable() {
        let vs = nn::VarStore::new(Device::Cpu);
        let m = SwinTransformer::new(vs.root(), &SwinConfig::tiny());
        let x = Tensor::randn([1, 3, 30, 34], (Kind::Float, Device::Cpu));
        let loss = m
            .forward_t(&x, true)
            .iter()
            .map(|t| t.square().mean(Kind::Float))
            .fold(Tensor::zeros([], (Kind::Float, Device::Cpu)), |a, b| a + b);
        loss.backward();
        for (name, v) in vs.variables() {
            let g = v.grad();
            assert!(g.defined(), "{name}: no gradient");
            assert!(
                bool::try_from(g.isfinite().all()).unwrap(),
                "{name}: non-finite gradient"
            );
        }
    }

    #[test]
    fn eval_is_deterministic_and_train_drops_paths() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(Device::Cpu);
        let m = SwinTransformer::new(vs.root(), &SwinConfig::tiny());
        let x = Tensor::randn([2, 3, 32, 32], (Kind::Float, Device::Cpu));
        tch::no_grad(|| {
            let a = m.forward_t(&x, false);
            let b = m.forward_t(&x, false);
            assert!(a[3].equal(&b[3]));
            let c = m.forward_t(&x, true);
            assert!(
                !a[3].allclose(&c[3], 1e-5, 1e-5, false),
                "drop path had no effect in training"
            );
        });
    }
}
