//! Instance head (centre and offset sub-heads): robot-learning-freiburg/CoDEPS @ 555c306
//! `models/instance_head.py` (`InstanceHead`, `_InstanceDecoder`, `_InstanceHead`), a variant of
//! bowenc0221/panoptic-deeplab @ cf8e20b `segmentation/model/decoder/panoptic_deeplab.py`;
//! see docs/decoders.md. Names follow CoDEPS:
//!
//! * `decoder.net.conv.0`: 1×1 conv f4 → 256, no bias, no BN, no ReLU (CoDEPS's stand-in for
//!   Panoptic-DeepLab's ASPP);
//! * stage i = 0, 1, 2 on skips f3, f2, f1: `decoder.net.project_i` (1×1 → 64/32/16 + BN + ReLU),
//!   bilinear resize (align_corners=True) of the running feature to the skip, concat
//!   [feature, skip], `decoder.net.fuse_i` (depthwise 5×5 + BN + ReLU + 1×1 → 256/128/128 + BN +
//!   ReLU), giving 128 channels at stride 4;
//! * `{center,offset,thing_mask.0}_head.net`: bilinear ×2 (align_corners=True), `depth_conv`
//!   (depthwise 5×5 128 + BN + ReLU + 1×1 → 32 + BN + ReLU), bilinear ×2, `conv` 1×1 → 1/2/2 with
//!   bias. The outputs are at full input resolution: the offsets are in full-resolution pixels
//!   (dy, dx) and are not rescaled (Panoptic-DeepLab upsamples predictions instead).
use tch::nn::{self, ModuleT};
use tch::Tensor;

use crate::model::layers::{
    conv, conv_no_bias, upsample_bilinear, ConvBnRelu, SeparableConvBnRelu,
};

/// Output channels of `decoder.net.conv` (Panoptic-DeepLab's ASPP width).
const CONV_CH: i64 = 256;
/// Skip projections of stages 0, 1, 2 (on f3, f2, f1).
const PROJECT_CH: [i64; 3] = [64, 32, 16];
/// Outputs of `fuse_0..2` (CoDEPS: the first stage keeps 256).
const DECODER_CH: [i64; 3] = [256, 128, 128];
/// Channels of each sub-head's `depth_conv`.
const HEAD_CH: i64 = 32;
/// Depthwise kernel of every separable conv.
const DW_KERNEL: i64 = 5;

/// The same values in channels-last strides (`x.contiguous(memory_format=torch.channels_last)`;
/// tch has no memory-format argument, so through a permuted copy): convolutions, batch norms and
/// resizes on such a tensor keep that layout.
pub fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

fn up2(x: &Tensor) -> Tensor {
    let (h, w) = (x.size()[2], x.size()[3]);
    upsample_bilinear(x, [2 * h, 2 * w], true)
}

/// CoDEPS `_InstanceDecoder` (prefix `decoder.net`).
#[derive(Debug)]
struct InstanceDecoder {
    conv: nn::Conv2D,
    project: Vec<ConvBnRelu>,
    fuse: Vec<SeparableConvBnRelu>,
}

impl InstanceDecoder {
    fn new(p: nn::Path, num_ch_enc: &[i64; 5]) -> Self {
        let mut c = CONV_CH;
        let (mut project, mut fuse) = (Vec::new(), Vec::new());
        for i in 0..3 {
            // stage i takes the skip f_{3-i}
            project.push(ConvBnRelu::new(
                &p / format!("project_{i}"),
                num_ch_enc[3 - i],
                PROJECT_CH[i],
            ));
            let c_in = c + PROJECT_CH[i];
            fuse.push(SeparableConvBnRelu::new(
                &p / format!("fuse_{i}"),
                c_in,
                DECODER_CH[i],
                DW_KERNEL,
            ));
            c = DECODER_CH[i];
        }
        Self {
            conv: conv_no_bias(&p / "conv" / 0, num_ch_enc[4], CONV_CH, 1, 1),
            project,
            fuse,
        }
    }

    /// five features → `[B, 128, H/4, W/4]`
    fn forward_t(&self, feats: &[Tensor], train: bool) -> Tensor {
        let mut x = feats[4].apply(&self.conv);
        for i in 0..3 {
            let skip = self.project[i].forward_t(&feats[3 - i], train);
            let size = [skip.size()[2], skip.size()[3]];
            // [B, c, h, w] -> [B, c, 2h, 2w] ++ [B, p_i, 2h, 2w]
            x = Tensor::cat(&[upsample_bilinear(&x, size, true), skip], 1);
            x = self.fuse[i].forward_t(&x, train);
        }
        x
    }
}

/// CoDEPS `_InstanceHead` (prefix `<name>_head.net`).
#[derive(Debug)]
struct InstanceSubHead {
    depth_conv: SeparableConvBnRelu,
    conv: nn::Conv2D,
}

impl InstanceSubHead {
    fn new(p: nn::Path, c_out: i64) -> Self {
        let c_dec = DECODER_CH[2];
        Self {
            depth_conv: SeparableConvBnRelu::new(&p / "depth_conv", c_dec, HEAD_CH, DW_KERNEL),
            conv: conv(&p / "conv", HEAD_CH, c_out, 1),
        }
    }

    /// `[B, 128, H/4, W/4] -> [B, c_out, H, W]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        up2(&self.depth_conv.forward_t(&up2(x), train)).apply(&self.conv)
    }
}

/// Outputs of the instance head, all at the input resolution.
#[derive(Debug)]
pub struct InstanceOutputs {
    /// centre heatmap (raw, no sigmoid), `[B, 1, H, W]`
    pub center: Tensor,
    /// offset to the instance centre in pixels, channels (dy, dx), `[B, 2, H, W]`
    pub offset: Tensor,
    /// thing-mask logits `[B, 2, H, W]` when built (CoDEPS pretraining; CoDEPS applies a softmax)
    pub thing_mask: Option<Tensor>,
}

/// CoDEPS `InstanceHead`.
#[derive(Debug)]
pub struct InstanceHead {
    decoder: InstanceDecoder,
    center_head: InstanceSubHead,
    offset_head: InstanceSubHead,
    thing_mask_head: Option<InstanceSubHead>,
}

impl InstanceHead {
    /// `num_ch_enc`: channels of the five encoder features (f0 is unused); `use_thing_mask`:
    /// build CoDEPS's optional `thing_mask_head.0` (its pretraining config has it).
    pub fn new(p: nn::Path, num_ch_enc: &[i64; 5], use_thing_mask: bool) -> Self {
        Self {
            decoder: InstanceDecoder::new(&p / "decoder" / "net", num_ch_enc),
            center_head: InstanceSubHead::new(&p / "center_head" / "net", 1),
            offset_head: InstanceSubHead::new(&p / "offset_head" / "net", 2),
            thing_mask_head: use_thing_mask
                .then(|| InstanceSubHead::new(&p / "thing_mask_head" / 0 / "net", 2)),
        }
    }

    /// # Shapes
    /// `feats`: five maps at strides 2..32 of an `[B, 3, H, W]` image → center `[B, 1, H, W]`,
    /// offset `[B, 2, H, W]`, thing_mask `[B, 2, H, W]`.
    ///
    /// The head runs in channels-last layout (its depthwise 5×5 convolutions, batch norms and
    /// bilinear resizes are ≈ 2× faster so on CPU, measured in docs/benchmarks.md); the outputs
    /// come back contiguous.
    pub fn forward_t(&self, feats: &[Tensor], train: bool) -> InstanceOutputs {
        let nhwc: Vec<Tensor> = feats.iter().map(channels_last).collect();
        let x = self.decoder.forward_t(&nhwc, train);
        let head = |h: &InstanceSubHead| h.forward_t(&x, train).contiguous();
        InstanceOutputs {
            center: head(&self.center_head),
            offset: head(&self.offset_head),
            thing_mask: self.thing_mask_head.as_ref().map(head),
        }
    }
}
