//! Feature adapter: Swin-T's four maps (96/192/384/768 channels at strides 4–32) to the five
//! maps CoDEPS's decoders were built for (ResNet-101: 64/256/512/1024/2048 at strides 2–32), so
//! that the pretrained CoDEPS depth / semantic / instance decoders load unchanged
//! (docs/architecture.md, "Feeding the decoders").
//!
//! Stride 4..32: a 1×1 convolution with bias per scale, `adapter.{1..4}`. Stride 2 (ResNet's
//! `relu(bn1(conv1))` map, which Swin has no counterpart of): the stride-4 map upsampled ×2
//! bilinearly, then a 1×1 convolution, `adapter.0`.
use crate::model::layers::conv;
use tch::nn::{self, Module};
use tch::Tensor;

/// Channels of CoDEPS's ResNet-101 features, strides 2..32 (CoDEPS `ResnetEncoder.num_ch_enc`).
pub const CODEPS_CHANNELS: [i64; 5] = [64, 256, 512, 1024, 2048];

#[derive(Debug)]
pub struct FeatureAdapter {
    convs: Vec<nn::Conv2D>,
    out: [i64; 5],
}

impl FeatureAdapter {
    /// `enc`: the encoder's four channel counts (strides 4..32); `out`: the five decoder widths.
    pub fn new(p: nn::Path, enc: &[i64], out: [i64; 5]) -> Self {
        let ins = [enc[0], enc[0], enc[1], enc[2], enc[3]];
        let convs = (0..5).map(|i| conv(&p / i, ins[i], out[i], 1)).collect();
        Self { convs, out }
    }

    pub fn out_channels(&self) -> [i64; 5] {
        self.out
    }

    /// # Shapes
    /// four maps `[B, C_s, H/s, W/s]`, s = 4..32 -> five maps `[B, out_i, H/2^(i+1), W/2^(i+1)]`
    pub fn forward(&self, feats: &[Tensor]) -> Vec<Tensor> {
        let (h, w) = (feats[0].size()[2], feats[0].size()[3]);
        let up = feats[0].upsample_bilinear2d([2 * h, 2 * w], false, None, None); // [B, C_0, H/2, W/2]
        let mut outs = vec![self.convs[0].forward(&up)];
        outs.extend(
            feats
                .iter()
                .zip(&self.convs[1..])
                .map(|(f, c)| c.forward(f)),
        );
        outs
    }
}
