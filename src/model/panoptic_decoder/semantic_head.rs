//! Semantic head: robot-learning-freiburg/CoDEPS @ 555c306 `models/semantic_head.py`
//! (`SemanticHead`, `use_guda_fusion=True`); see docs/decoders.md.
//! The paper calls the panoptic decoder "Panoptic-DeepLab-based"; the pretrained decoder it loads
//! (CoDEPS) is not a DeepLab/ASPP head but the Monodepth2 upconv trunk with multi-scale fusion:
//!
//! * `upconvs_0.{i}.0`, `upconvs_1.{i}.0`: the CoDEPS `DepthHead` trunk (zero-padded 3×3 + ELU,
//!   nearest ×2, skips), shared code: `depth_decoder::UpconvDecoder`;
//! * GUDA fusion: the `upconvs_1` outputs of levels 3, 2, 1, 0 (128, 64, 32, 16 channels, strides
//!   8, 4, 2, 1) resized bilinearly (align_corners=False) to full resolution and concatenated in
//!   that order (240 channels);
//! * `semconv_guda`: 3×3 conv, zero padding, 240 → num_classes, with bias.
//!
//! CoDEPS ends with `Softmax(dim=1)` and trains its cross-entropy on those probabilities; this head
//! returns the logits before that softmax (docs/decoders.md).
use tch::nn;
use tch::Tensor;

use crate::model::depth_decoder::{DecoderLayout, UpconvDecoder, NUM_CH_DEC};
use crate::model::layers::{conv3x3, upsample_bilinear, Pad};

/// Trunk levels fused by GUDA, in concatenation order.
const GUDA_LEVELS: [usize; 4] = [3, 2, 1, 0];

/// CoDEPS `SemanticHead` with GUDA fusion.
#[derive(Debug)]
pub struct SemanticHead {
    trunk: UpconvDecoder,
    semconv_guda: nn::Conv2D,
    num_classes: i64,
}

impl SemanticHead {
    /// `num_ch_enc`: channels of the five encoder features (strides 2..32).
    pub fn new(p: nn::Path, num_ch_enc: &[i64; 5], num_classes: i64) -> Self {
        let c_fused: i64 = GUDA_LEVELS.iter().map(|&i| NUM_CH_DEC[i]).sum();
        Self {
            trunk: UpconvDecoder::new(&p, num_ch_enc, DecoderLayout::Codeps),
            semconv_guda: conv3x3(&p / "semconv_guda", c_fused, num_classes, Pad::Zero),
            num_classes,
        }
    }

    pub fn num_classes(&self) -> i64 {
        self.num_classes
    }

    /// # Shapes
    /// `feats`: five maps at strides 2..32 of an `[B, 3, H, W]` image → logits
    /// `[B, num_classes, H, W]`. No batch norm: `train` is unused.
    pub fn forward_t(&self, feats: &[Tensor], _train: bool) -> Tensor {
        let x = self.trunk.forward(feats);
        let (h, w) = (x[0].size()[2], x[0].size()[3]);
        let fused: Vec<Tensor> = GUDA_LEVELS
            .iter()
            .map(|&i| upsample_bilinear(&x[i], [h, w], false))
            .collect();
        // 4 x [B, c_i, H, W] -> [B, 240, H, W]
        Tensor::cat(&fused, 1).apply(&self.semconv_guda)
    }
}
