//! Spatio-temporal feature extraction (PDCast paper §III-A, Fig. 3a–b).
//!
//! Spatial: the Swin-T encoder runs on every past frame (shared weights; the frames are batched
//! through it as one `[B*T, 3, H, W]` tensor). Temporal, per scale s with C_s channels:
//! `DPC(cat[F_{t-3}, F_{t-2}, F_{t-1}])` (3·C_s -> C_s), concatenated with `F_t` (2·C_s), then a
//! Swin stage: Swin blocks at 2·C_s (W-MSA then SW-MSA) and a patch merging layer. PDCast keeps
//! multi-scale outputs at strides 4/8/16/32 with the encoder's widths, so the merging here is
//! *temporal*: like Swin's `PatchMerging` (LayerNorm over the concatenated patches, then a linear
//! reduction) but over the two temporal halves of a position (context, current) rather than over a
//! 2×2 spatial neighbourhood: 2·C_s -> C_s at the same resolution (docs/architecture.md).
//!
//! Names: `temporal.{s}.dpc.…`, `temporal.{s}.blocks.{j}.…` (Swin block names), `temporal.{s}.merge.{norm,reduction}`.
use crate::model::dpc::Dpc;
use crate::model::swin::{nchw_to_tokens, tokens_to_nchw, BlockConfig, SwinTransformerBlock};
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module, ModuleT};
use tch::Tensor;

/// The `model.temporal:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TemporalConfig {
    /// Swin blocks of the temporal stage (paper: "a Swin Transformer block"; 2 = one W-MSA +
    /// SW-MSA pair, Swin paper Fig. 3b)
    pub depth: usize,
    /// DPC branch width as a multiple of the scale's channels C_s (APSNet pattern, see
    /// docs/architecture.md)
    pub dpc_branch_mult: f64,
    /// initialisation (the paper gives none): `default` = random (timm's Swin init, tch's
    /// Kaiming-uniform reduction); `copy` = the module starts as the newest frame's features
    /// normalised per position: Swin blocks with zeroed residual branches and a merge reduction
    /// that selects the F_t half, so an untrained module passes F_t on as the Oracle's encoder
    /// output reaches its decoders
    pub init: TemporalInit,
}

/// `model.temporal.init`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum TemporalInit {
    #[default]
    Default,
    Copy,
}

impl Default for TemporalConfig {
    fn default() -> Self {
        Self {
            depth: 2,
            dpc_branch_mult: 1.0,
            init: TemporalInit::Default,
        }
    }
}

/// One scale of the temporal module.
#[derive(Debug)]
pub struct TemporalScale {
    dpc: Dpc,
    blocks: Vec<SwinTransformerBlock>,
    merge_norm: nn::LayerNorm,
    merge_reduction: nn::Linear,
    past: i64,
}

impl TemporalScale {
    /// Scale with `c` channels and `heads` attention heads in the encoder; `past` frames (k).
    pub fn new(p: nn::Path, c: i64, heads: i64, past: i64, cfg: &TemporalConfig) -> Self {
        let branch = ((c as f64 * cfg.dpc_branch_mult).round() as i64).max(1);
        let dpc = Dpc::new(&p / "dpc", (past - 1) * c, branch, c);
        let bcfg = BlockConfig::new(2 * c, 2 * heads);
        let blocks: Vec<SwinTransformerBlock> = (0..cfg.depth)
            .map(|j| SwinTransformerBlock::new(&p / "blocks" / j, &bcfg, j % 2 == 1, 0.0))
            .collect();
        let ln = nn::LayerNormConfig {
            eps: 1e-5,
            ..Default::default()
        };
        let merge_norm = nn::layer_norm(&p / "merge" / "norm", vec![2 * c], ln);
        let merge_reduction = nn::linear(
            &p / "merge" / "reduction",
            2 * c,
            c,
            nn::LinearConfig {
                bias: false,
                ..Default::default()
            },
        );
        if cfg.init == TemporalInit::Copy {
            for b in &blocks {
                b.zero_residual_branches();
            }
            // input LN(cat[context (C), F_t (C)]) -> its F_t half
            crate::model::layers::select_input_init(&merge_reduction, c);
        }
        Self {
            dpc,
            blocks,
            merge_norm,
            merge_reduction,
            past,
        }
    }

    /// # Shapes
    /// `frames`: `[B, T, C, H, W]` (oldest first, T = k) -> `F_t`: `[B, C, H, W]`
    pub fn forward_t(&self, frames: &Tensor, train: bool) -> Tensor {
        let (_, t, c, h, w) = frames.size5().expect("temporal: [B, T, C, H, W]");
        debug_assert_eq!(t, self.past);
        // -1: the batch size stays out of a TorchScript trace
        let earlier = frames.narrow(1, 0, t - 1).reshape([-1, (t - 1) * c, h, w]); // [B, (T-1)C, H, W]
        let current = frames.select(1, t - 1); // [B, C, H, W]
        let context = self.dpc.forward_t(&earlier, train); // [B, C, H, W]
        let (mut x, h, w) = nchw_to_tokens(&Tensor::cat(&[context, current], 1)); // [B, H*W, 2C]
        for blk in &self.blocks {
            x = blk.forward_tokens_t(&x, h, w, None, train);
        }
        let x = self.merge_reduction.forward(&self.merge_norm.forward(&x)); // [B, H*W, C]
        tokens_to_nchw(&x, h, w)
    }
}

/// The temporal module over all scales.
#[derive(Debug)]
pub struct TemporalModule {
    scales: Vec<TemporalScale>,
}

impl TemporalModule {
    /// `channels`/`heads` per scale, as the encoder reports them; `past` = k frames.
    pub fn new(
        p: nn::Path,
        channels: &[i64],
        heads: &[i64],
        past: i64,
        cfg: &TemporalConfig,
    ) -> Self {
        let scales = channels
            .iter()
            .zip(heads)
            .enumerate()
            .map(|(s, (&c, &hd))| TemporalScale::new(&p / s, c, hd, past, cfg))
            .collect();
        Self { scales }
    }

    /// # Shapes
    /// per scale `[B, T, C_s, H_s, W_s]` -> per scale `[B, C_s, H_s, W_s]`
    pub fn forward_t(&self, per_scale: &[Tensor], train: bool) -> Vec<Tensor> {
        self.scales
            .iter()
            .zip(per_scale)
            .map(|(m, f)| m.forward_t(f, train))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn keeps_scale_shape_and_uses_every_frame() {
        let vs = nn::VarStore::new(Device::Cpu);
        let m = TemporalScale::new(vs.root(), 8, 2, 4, &TemporalConfig::default());
        let f = Tensor::randn([2, 4, 8, 5, 9], (Kind::Float, Device::Cpu));
        let y = m.forward_t(&f, false);
        assert_eq!(y.size(), vec![2, 8, 5, 9]);
        for t in 0..4 {
            let g = f.copy();
            let _ = g.select(1, t).g_add_scalar_(1.0);
            let d = (m.forward_t(&g, false) - &y).abs().max().double_value(&[]);
            assert!(d > 1e-6, "frame {t} has no influence");
        }
        // batch elements stay independent
        let g = f.copy();
        let _ = g.select(0, 1).g_add_scalar_(1.0);
        let d0 = (m.forward_t(&g, false).select(0, 0) - y.select(0, 0))
            .abs()
            .max()
            .double_value(&[]);
        assert_eq!(d0, 0.0);
        assert!(vs.variables().contains_key("merge.reduction.weight"));
        assert!(vs.variables().contains_key("blocks.1.attn.qkv.weight"));
    }

    #[test]
    fn copy_init_passes_the_normalised_current_frame() {
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = TemporalConfig {
            init: TemporalInit::Copy,
            ..Default::default()
        };
        let m = TemporalScale::new(vs.root(), 8, 2, 4, &cfg);
        let f = Tensor::randn([2, 4, 8, 5, 9], (Kind::Float, Device::Cpu));
        let y = m.forward_t(&f, false);
        // the merge LayerNorm over cat[context, F_t] (weight 1, bias 0), its F_t half
        let ctx = m
            .dpc
            .forward_t(&f.narrow(1, 0, 3).reshape([2, 24, 5, 9]), false);
        let (x, h, w) = nchw_to_tokens(&Tensor::cat(&[ctx, f.select(1, 3)], 1));
        let want = tokens_to_nchw(&m.merge_norm.forward(&x).narrow(2, 8, 8), h, w);
        let d = (&y - &want).abs().max().double_value(&[]);
        assert!(d < 1e-5, "{d}");
        // trainable: every parameter of the blocks and the reduction gets a gradient
        let loss = m.forward_t(&f, true).pow_tensor_scalar(2).sum(Kind::Float);
        loss.backward();
        let g = vs.variables()["merge.reduction.weight"].grad();
        assert!(g.narrow(1, 0, 8).abs().sum(Kind::Float).double_value(&[]) > 0.0);
        let g = vs.variables()["blocks.0.mlp.fc2.weight"].grad();
        assert!(g.abs().sum(Kind::Float).double_value(&[]) > 0.0);
    }
}
