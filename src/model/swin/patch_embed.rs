//! `PatchEmbed` (Swin paper §3.1): non-overlapping `patch`×`patch` convolution, then LayerNorm.
//!
//! microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` `PatchEmbed` (names
//! `proj`, `norm`); right/bottom zero padding of the (already normalised) image to a multiple of
//! the patch as Swin-Transformer-Semantic-Segmentation @ 87e6f905 `PatchEmbed.forward`
//! (docs/swin.md).
use tch::nn::{self, Module};
use tch::Tensor;

use super::block::layer_norm;

/// Image -> patch tokens.
#[derive(Debug)]
pub struct PatchEmbed {
    proj: nn::Conv2D,
    norm: Option<nn::LayerNorm>,
    patch_size: i64,
}

impl PatchEmbed {
    /// `proj` = Conv2d(in_chans -> embed_dim, kernel = stride = patch), `norm` = LayerNorm(embed_dim)
    /// when `patch_norm`, at `p`.
    pub fn new(
        p: nn::Path,
        in_chans: i64,
        embed_dim: i64,
        patch_size: i64,
        patch_norm: bool,
    ) -> Self {
        let cfg = nn::ConvConfig {
            stride: patch_size,
            ..Default::default()
        };
        Self {
            proj: nn::conv2d(&p / "proj", in_chans, embed_dim, patch_size, cfg),
            norm: patch_norm.then(|| layer_norm(&p / "norm", embed_dim)),
            patch_size,
        }
    }

    /// # Shapes
    /// `[B, 3, H, W]` -> (`[B, H/4*W/4, 96]`, H/4, W/4), with H/4 and W/4 rounded up (the image
    /// is zero-padded at the bottom/right to a multiple of the patch; a no-op when it already is).
    pub fn forward(&self, x: &Tensor) -> (Tensor, i64, i64) {
        // [B, 3, H, W] -> [B, H/4*W/4, 96]
        let (_, _, h, w) = x.size4().expect("PatchEmbed: input must be [B, C, H, W]");
        let (ph, pw) = (
            (-h).rem_euclid(self.patch_size),
            (-w).rem_euclid(self.patch_size),
        );
        let x = if ph > 0 || pw > 0 {
            x.constant_pad_nd([0, pw, 0, ph])
        } else {
            x.shallow_clone()
        };
        let x = self.proj.forward(&x); // [B, 96, H/4, W/4]
        let (_, _, hp, wp) = x.size4().expect("conv output is 4-d");
        let x = x.flatten(2, 3).transpose(1, 2); // [B, H/4*W/4, 96]
        let x = match &self.norm {
            Some(norm) => norm.forward(&x),
            None => x,
        };
        (x, hp, wp)
    }
}
