//! `PatchMerging` (Swin paper §3.1): 2×2 neighbourhood concatenation, LayerNorm(4C), Linear 4C -> 2C.
//!
//! microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` `PatchMerging` (names
//! `norm`, `reduction`; sub-grid order x0, x1, x2, x3); odd sizes zero-padded at the bottom/right
//! as Swin-Transformer-Semantic-Segmentation @ 87e6f905 `PatchMerging` (docs/swin.md).
use tch::nn::{self, Module};
use tch::Tensor;

use super::attention::linear_init;
use super::block::layer_norm;
use super::ops::pad_bottom_right_nhwc;

/// Halves the resolution and doubles the channels of a token map.
#[derive(Debug)]
pub struct PatchMerging {
    norm: nn::LayerNorm,
    reduction: nn::Linear,
}

impl PatchMerging {
    /// `norm` = LayerNorm(4·dim), `reduction` = Linear(4·dim -> 2·dim, no bias), at `p`.
    pub fn new(p: nn::Path, dim: i64) -> Self {
        Self {
            norm: layer_norm(&p / "norm", 4 * dim),
            reduction: linear_init(&p / "reduction", 4 * dim, 2 * dim, false),
        }
    }

    /// Output resolution for an `h`×`w` input: `((h+1)/2, (w+1)/2)`.
    pub fn out_size(h: i64, w: i64) -> (i64, i64) {
        ((h + 1) / 2, (w + 1) / 2)
    }

    /// # Shapes
    /// `[B, H*W, C]` (an `h`×`w` map) -> `[B, ceil(H/2)*ceil(W/2), 2C]`
    pub fn forward(&self, x: &Tensor, h: i64, w: i64) -> Tensor {
        // [B, H*W, C] -> [B, H/2*W/2, 2C]
        let (_, _, c) = x.size3().expect("PatchMerging: input must be [B, H*W, C]");
        // -1 for B: the batch size stays out of a TorchScript trace
        let x = pad_bottom_right_nhwc(&x.view([-1, h, w, c]), h % 2, w % 2); // [B, Hp, Wp, C]
        let (h2, w2) = Self::out_size(h, w);
        // channel order (dw, dh, C) with dh fastest = x0 (0,0), x1 (1,0), x2 (0,1), x3 (1,1)
        let x = x
            .view([-1, h2, 2, w2, 2, c]) // [B, H/2, dh, W/2, dw, C]
            .permute([0, 1, 3, 4, 2, 5]) // [B, H/2, W/2, dw, dh, C]
            .reshape([-1, h2 * w2, 4 * c]); // [B, H/2*W/2, 4C]
        self.reduction.forward(&self.norm.forward(&x)) // [B, H/2*W/2, 2C]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// The concatenation order must be x0 = [0::2, 0::2], x1 = [1::2, 0::2], x2 = [0::2, 1::2],
    /// x3 = [1::2, 1::2] (OFF), with odd sizes zero-padded at the bottom/right: compared with
    /// explicit slicing through the same norm and reduction.
    #[test]
    fn subgrid_order_and_odd_padding() {
        let vs = nn::VarStore::new(Device::Cpu);
        let pm = PatchMerging::new(vs.root(), 1);
        tch::no_grad(|| {
            let x = Tensor::randn([2, 5 * 7, 1], (Kind::Float, Device::Cpu));
            let y = pm.forward(&x, 5, 7);
            assert_eq!(y.size(), vec![2, 3 * 4, 2]);
            let g = pad_bottom_right_nhwc(&x.view([2, 5, 7, 1]), 1, 1); // [2, 6, 8, 1]
            let sub = |r: i64, c: i64| g.slice(1, r, None, 2).slice(2, c, None, 2);
            let cat =
                Tensor::cat(&[sub(0, 0), sub(1, 0), sub(0, 1), sub(1, 1)], -1).view([2, 12, 4]);
            let expect = pm.reduction.forward(&pm.norm.forward(&cat));
            assert!(y.allclose(&expect, 1e-6, 1e-6, false));
        });
    }
}
