//! `BasicLayer`: one Swin stage = `depth` blocks alternating W-MSA / SW-MSA, then an optional
//! `PatchMerging` at the END of the stage (official layout `layers.{i}.downsample`).
//!
//! microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` `BasicLayer`; the mask is
//! built once per forward on the padded grid as Swin-Transformer-Semantic-Segmentation @ 87e6f905
//! `BasicLayer.forward` (docs/swin.md, "Decisions").
use tch::nn;
use tch::Tensor;

use super::block::{BlockConfig, SwinTransformerBlock};
use super::merging::PatchMerging;

/// The result of one stage on an `h`×`w` token map.
#[derive(Debug)]
pub struct StageOutput {
    /// stage output before merging, `[B, H*W, C]`
    pub x: Tensor,
    /// its resolution
    pub h: i64,
    pub w: i64,
    /// the merged tokens `[B, H'*W', 2C]` and their resolution, when the stage downsamples
    pub down: Option<(Tensor, i64, i64)>,
}

impl StageOutput {
    /// The pre-merge output as a feature map `[B, C, H, W]`.
    pub fn to_nchw(&self) -> Tensor {
        tokens_to_nchw(&self.x, self.h, self.w)
    }
}

/// `[B, H*W, C]` -> `[B, C, H, W]`.
pub fn tokens_to_nchw(x: &Tensor, h: i64, w: i64) -> Tensor {
    let (_, _, c) = x
        .size3()
        .expect("tokens_to_nchw: input must be [B, H*W, C]");
    x.view([-1, h, w, c]) // -1: no batch size in a TorchScript trace
        .permute([0, 3, 1, 2])
        .contiguous() // [B, C, H, W]
}

/// `[B, C, H, W]` -> (`[B, H*W, C]`, H, W).
pub fn nchw_to_tokens(x: &Tensor) -> (Tensor, i64, i64) {
    let (_, _, h, w) = x
        .size4()
        .expect("nchw_to_tokens: input must be [B, C, H, W]");
    (x.flatten(2, 3).transpose(1, 2).contiguous(), h, w) // [B, H*W, C]
}

/// A Swin stage: `blocks.{j}` (even j regular, odd j shifted) and optionally `downsample`.
#[derive(Debug)]
pub struct BasicLayer {
    blocks: Vec<SwinTransformerBlock>,
    downsample: Option<PatchMerging>,
}

impl BasicLayer {
    /// `depth` blocks of `cfg` at `p / "blocks" / j`, block j with stochastic depth
    /// `drop_path[j]` (missing entries are 0), and `PatchMerging(cfg.dim)` at `p / "downsample"`
    /// when `downsample`.
    pub fn new(
        p: nn::Path,
        cfg: &BlockConfig,
        depth: usize,
        drop_path: &[f64],
        downsample: bool,
    ) -> Self {
        let blocks = (0..depth)
            .map(|j| {
                let dp = drop_path.get(j).copied().unwrap_or(0.0);
                SwinTransformerBlock::new(&p / "blocks" / j, cfg, j % 2 == 1, dp)
            })
            .collect();
        let downsample = downsample.then(|| PatchMerging::new(&p / "downsample", cfg.dim));
        Self { blocks, downsample }
    }

    /// Number of blocks.
    pub fn depth(&self) -> usize {
        self.blocks.len()
    }

    /// Forward on tokens.
    ///
    /// # Shapes
    /// `x`: `[B, H*W, C]` of an `h`×`w` map -> [`StageOutput`] with `[B, H*W, C]` and, with a
    /// downsample, `[B, ceil(H/2)*ceil(W/2), 2C]`.
    pub fn forward_t(&self, x: &Tensor, h: i64, w: i64, train: bool) -> StageOutput {
        // [B, H*W, C] -> [B, H*W, C] (+ [B, H/2*W/2, 2C])
        // one mask for all shifted blocks of the stage (same window and shift)
        let mask = self.blocks.iter().find_map(|b| b.attn_mask(h, w, x));
        let mut y = x.shallow_clone();
        for block in &self.blocks {
            y = block.forward_tokens_t(&y, h, w, mask.as_ref(), train);
        }
        let down = self.downsample.as_ref().map(|d| {
            let (h2, w2) = PatchMerging::out_size(h, w);
            (d.forward(&y, h, w), h2, w2)
        });
        StageOutput { x: y, h, w, down }
    }

    /// Forward on a feature map: `[B, C, H, W]` -> (`[B, C, H, W]`, merged `[B, 2C, H', W']`).
    pub fn forward_nchw_t(&self, x: &Tensor, train: bool) -> (Tensor, Option<Tensor>) {
        // [B, C, H, W] -> [B, C, H, W] (+ [B, 2C, H/2, W/2])
        let (tokens, h, w) = nchw_to_tokens(x);
        let out = self.forward_t(&tokens, h, w, train);
        let down = out
            .down
            .as_ref()
            .map(|(t, h2, w2)| tokens_to_nchw(t, *h2, *w2));
        (out.to_nchw(), down)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// The reusable stage / block API: shapes on NCHW and token inputs, and the variable names.
    #[test]
    fn stage_and_block_on_nchw_and_tokens() {
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = BlockConfig::new(48, 3);
        let stage = BasicLayer::new(&vs.root() / "stage", &cfg, 2, &[0.0, 0.1], true);
        let blk = SwinTransformerBlock::new(&vs.root() / "blk", &cfg, true, 0.0);
        assert_eq!(stage.depth(), 2);
        let names = vs.variables();
        for k in [
            "stage.blocks.1.attn.relative_position_bias_table",
            "stage.blocks.0.mlp.fc2.bias",
            "stage.downsample.reduction.weight",
            "blk.norm1.weight",
            "blk.attn.qkv.weight",
        ] {
            assert!(names.contains_key(k), "missing {k}");
        }
        let x = Tensor::randn([2, 48, 9, 13], (Kind::Float, Device::Cpu));
        tch::no_grad(|| {
            let (y, merged) = stage.forward_nchw_t(&x, false);
            assert_eq!(y.size(), vec![2, 48, 9, 13]);
            assert_eq!(merged.unwrap().size(), vec![2, 96, 5, 7]);
            let (tokens, h, w) = nchw_to_tokens(&x);
            let a = tokens_to_nchw(&blk.forward_tokens_t(&tokens, h, w, None, false), h, w);
            let b = blk.forward_t(&x, false);
            assert!(a.allclose(&b, 1e-6, 1e-6, false));
            // a precomputed mask gives the same result as the block's own
            let mask = blk.attn_mask(h, w, &tokens);
            assert_eq!(mask.as_ref().unwrap().size(), vec![2 * 2, 49, 49]);
            let c = blk.forward_tokens_t(&tokens, h, w, mask.as_ref(), false);
            assert!(c.equal(&blk.forward_tokens_t(&tokens, h, w, None, false)));
        });
    }
}
