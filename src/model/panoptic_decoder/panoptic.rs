//! The panoptic decoder: CoDEPS's `semantic_head` and `instance_head` side by side on the same
//! encoder features (robot-learning-freiburg/CoDEPS @ 555c306 `codeps/online_adap.py`), with the
//! CoDEPS module names as prefixes (`semantic_head.*`, `instance_head.*`).
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::Tensor;

use super::{InstanceHead, SemanticHead};

/// Settings of the panoptic decoder (`model.panoptic_decoder` in a config).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PanopticDecoderConfig {
    /// semantic classes; CoDEPS label mode `codeps` (`datasets/dataset.py`), 14
    pub num_classes: i64,
    /// build the thing-mask sub-head; CoDEPS `instance_head.use_thing_mask`, False when adapting
    pub use_thing_mask: bool,
}

impl Default for PanopticDecoderConfig {
    fn default() -> Self {
        Self {
            num_classes: 14,
            use_thing_mask: false,
        }
    }
}

/// Outputs of the panoptic decoder at the input resolution.
#[derive(Debug)]
pub struct PanopticOutputs {
    /// semantic logits `[B, C, H, W]` (before CoDEPS's softmax)
    pub semantic: Tensor,
    /// centre heatmap `[B, 1, H, W]`
    pub center: Tensor,
    /// centre offsets (dy, dx) in pixels `[B, 2, H, W]`
    pub offset: Tensor,
    /// thing-mask logits `[B, 2, H, W]` when configured
    pub thing_mask: Option<Tensor>,
}

/// Semantic head + instance head.
#[derive(Debug)]
pub struct PanopticDecoder {
    semantic_head: SemanticHead,
    instance_head: InstanceHead,
}

impl PanopticDecoder {
    /// `num_ch_enc`: channels of the five encoder features (strides 2..32).
    pub fn new(p: nn::Path, num_ch_enc: &[i64; 5], cfg: &PanopticDecoderConfig) -> Self {
        Self {
            semantic_head: SemanticHead::new(&p / "semantic_head", num_ch_enc, cfg.num_classes),
            instance_head: InstanceHead::new(&p / "instance_head", num_ch_enc, cfg.use_thing_mask),
        }
    }

    /// # Shapes
    /// `feats`: five maps at strides 2..32 of an `[B, 3, H, W]` image (H, W multiples of 32) →
    /// `semantic [B, C, H, W]`, `center [B, 1, H, W]`, `offset [B, 2, H, W]`.
    pub fn forward_t(&self, feats: &[Tensor], train: bool) -> PanopticOutputs {
        let semantic = self.semantic_head.forward_t(feats, train);
        let inst = self.instance_head.forward_t(feats, train);
        PanopticOutputs {
            semantic,
            center: inst.center,
            offset: inst.offset,
            thing_mask: inst.thing_mask,
        }
    }
}
