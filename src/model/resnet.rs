//! torchvision ResNet (He et al., "Deep Residual Learning for Image Recognition", CVPR 2016) as
//! the multi-scale encoder of Monodepth2 / CoDEPS: pytorch/vision v0.26 `torchvision/models/resnet.py`
//! (`BasicBlock`, `Bottleneck` v1.5 with the stride on the 3×3 conv, `ResNet._make_layer`), used
//! through nianticlabs/monodepth2 @ b676244 `networks/resnet_encoder.py` (`ResnetEncoder`,
//! `ResNetMultiImageInput`) and robot-learning-freiburg/CoDEPS @ 555c306 `models/resnet_encoder.py`.
//!
//! Names follow torchvision exactly at the path the network is built at: `conv1.weight`,
//! `bn1.running_mean`, `layer3.4.conv2.weight`, `layer2.0.downsample.{0,1}.*`. There is no `fc`
//! (the encoders never use it; `tools/convert_weights.py resnet` drops it) and no BN
//! `num_batches_tracked` (tch does not keep it). Monodepth2 and CoDEPS put the torchvision module
//! at attribute `encoder`, so build this at `&p / "encoder"` to reproduce their keys.
//!
//! The forward pass returns the five features of `ResnetEncoder.forward` (strides 2..32). The
//! input is used as given: Monodepth2's `(x - 0.45) / 0.225` and CoDEPS's ImageNet normalisation
//! belong to the data pipeline (docs/decoders.md).
use tch::nn::{self, ModuleT};
use tch::Tensor;

use super::layers::{batch_norm2d, BatchNorm2d};

/// ResNet depth: the torchvision variants (`resnet18` ... `resnet152`). Variants are data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResNetDepth {
    R18,
    R34,
    R50,
    R101,
    R152,
}

impl ResNetDepth {
    /// Blocks per stage (torchvision `resnet18` = [2,2,2,2] ... `resnet152` = [3,8,36,3]).
    pub fn blocks(self) -> [usize; 4] {
        match self {
            Self::R18 => [2, 2, 2, 2],
            Self::R34 => [3, 4, 6, 3],
            Self::R50 => [3, 4, 6, 3],
            Self::R101 => [3, 4, 23, 3],
            Self::R152 => [3, 8, 36, 3],
        }
    }

    /// Bottleneck (expansion 4) for 50 layers and more, BasicBlock (expansion 1) below.
    pub fn bottleneck(self) -> bool {
        matches!(self, Self::R50 | Self::R101 | Self::R152)
    }

    /// Monodepth2 `num_ch_enc`: [64, 64, 128, 256, 512], ×4 for levels 1.. with bottlenecks.
    pub fn num_ch_enc(self) -> [i64; 5] {
        let e = if self.bottleneck() { 4 } else { 1 };
        [64, 64 * e, 128 * e, 256 * e, 512 * e]
    }
}

/// Output strides of the five features (f0 = relu(bn1(conv1)), f1 = layer1, ..., f4 = layer4).
pub const RESNET_STRIDES: [i64; 5] = [2, 4, 8, 16, 32];

/// torchvision's conv init: `kaiming_normal_(mode="fan_out", nonlinearity="relu")`.
const CONV_INIT: nn::Init = nn::Init::Kaiming {
    dist: nn::init::NormalOrUniform::Normal,
    fan: nn::init::FanInOut::FanOut,
    non_linearity: nn::init::NonLinearity::ReLU,
};

fn conv(p: nn::Path, c_in: i64, c_out: i64, k: i64, stride: i64) -> nn::Conv2D {
    let cfg = nn::ConvConfig {
        stride,
        padding: k / 2,
        bias: false,
        ws_init: CONV_INIT,
        ..Default::default()
    };
    nn::conv2d(p, c_in, c_out, k, cfg)
}

/// `downsample = Sequential(conv1x1(stride), BatchNorm2d)` of a stage's first block.
#[derive(Debug)]
struct Downsample {
    conv: nn::Conv2D,
    bn: BatchNorm2d,
}

impl Downsample {
    fn new(p: nn::Path, c_in: i64, c_out: i64, stride: i64) -> Self {
        Self {
            conv: conv(&p / 0, c_in, c_out, 1, stride),
            bn: batch_norm2d(&p / 1, c_out),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.apply(&self.conv).apply_t(&self.bn, train)
    }
}

/// torchvision `BasicBlock` (expansion 1): 3×3 (stride) → BN → ReLU → 3×3 → BN, + identity, ReLU.
#[derive(Debug)]
pub struct BasicBlock {
    conv1: nn::Conv2D,
    bn1: BatchNorm2d,
    conv2: nn::Conv2D,
    bn2: BatchNorm2d,
    downsample: Option<Downsample>,
}

impl BasicBlock {
    /// `zero_last`: torchvision's `zero_init_residual` (bn2 starts at weight 0).
    pub fn new(p: nn::Path, c_in: i64, planes: i64, stride: i64, zero_last: bool) -> Self {
        let downsample = (stride != 1 || c_in != planes)
            .then(|| Downsample::new(&p / "downsample", c_in, planes, stride));
        let bn2 = batch_norm2d(&p / "bn2", planes);
        if zero_last {
            bn2.zero_affine();
        }
        Self {
            conv1: conv(&p / "conv1", c_in, planes, 3, stride),
            bn1: batch_norm2d(&p / "bn1", planes),
            conv2: conv(&p / "conv2", planes, planes, 3, 1),
            bn2,
            downsample,
        }
    }
}

impl ModuleT for BasicBlock {
    /// `[B, C_in, H, W] -> [B, planes, H/stride, W/stride]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let identity = match &self.downsample {
            Some(d) => d.forward_t(x, train),
            None => x.shallow_clone(),
        };
        let y = x.apply(&self.conv1).apply_t(&self.bn1, train).relu();
        let y = y.apply(&self.conv2).apply_t(&self.bn2, train);
        (y + identity).relu()
    }
}

/// torchvision `Bottleneck` v1.5 (expansion 4): 1×1 → BN → ReLU → 3×3 (stride) → BN → ReLU →
/// 1×1 (×4) → BN, + identity, ReLU.
#[derive(Debug)]
pub struct Bottleneck {
    conv1: nn::Conv2D,
    bn1: BatchNorm2d,
    conv2: nn::Conv2D,
    bn2: BatchNorm2d,
    conv3: nn::Conv2D,
    bn3: BatchNorm2d,
    downsample: Option<Downsample>,
}

impl Bottleneck {
    pub const EXPANSION: i64 = 4;

    /// `zero_last`: torchvision's `zero_init_residual` (bn3 starts at weight 0).
    pub fn new(p: nn::Path, c_in: i64, planes: i64, stride: i64, zero_last: bool) -> Self {
        let c_out = planes * Self::EXPANSION;
        let downsample = (stride != 1 || c_in != c_out)
            .then(|| Downsample::new(&p / "downsample", c_in, c_out, stride));
        let bn3 = batch_norm2d(&p / "bn3", c_out);
        if zero_last {
            bn3.zero_affine();
        }
        Self {
            conv1: conv(&p / "conv1", c_in, planes, 1, 1),
            bn1: batch_norm2d(&p / "bn1", planes),
            conv2: conv(&p / "conv2", planes, planes, 3, stride),
            bn2: batch_norm2d(&p / "bn2", planes),
            conv3: conv(&p / "conv3", planes, c_out, 1, 1),
            bn3,
            downsample,
        }
    }
}

impl ModuleT for Bottleneck {
    /// `[B, C_in, H, W] -> [B, 4·planes, H/stride, W/stride]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let identity = match &self.downsample {
            Some(d) => d.forward_t(x, train),
            None => x.shallow_clone(),
        };
        let y = x.apply(&self.conv1).apply_t(&self.bn1, train).relu();
        let y = y.apply(&self.conv2).apply_t(&self.bn2, train).relu();
        let y = y.apply(&self.conv3).apply_t(&self.bn3, train);
        (y + identity).relu()
    }
}

/// A torchvision ResNet without its classifier, returning the Monodepth2 `ResnetEncoder`
/// features. `num_input_images` > 1 gives Monodepth2's `ResNetMultiImageInput` (PoseNet): conv1
/// takes `3·num_input_images` channels, the frames concatenated on channels.
#[derive(Debug)]
pub struct ResNet {
    conv1: nn::Conv2D,
    bn1: BatchNorm2d,
    layer1: Vec<Box<dyn ModuleT>>,
    layer2: Vec<Box<dyn ModuleT>>,
    layer3: Vec<Box<dyn ModuleT>>,
    layer4: Vec<Box<dyn ModuleT>>,
    depth: ResNetDepth,
    num_input_images: i64,
}

impl ResNet {
    /// `num_input_images` ≥ 1 (1 for the depth/panoptic encoder, 2 for PoseNet).
    pub fn new(p: nn::Path, depth: ResNetDepth, num_input_images: i64) -> Self {
        Self::with_init(p, depth, num_input_images, false)
    }

    /// `zero_init_residual`: torchvision's option of that name (Goyal et al., "Accurate, Large
    /// Minibatch SGD", 2017): the last BN of every residual block starts at weight 0, so each
    /// block starts as its shortcut. Off in torchvision and here by default; it only changes a
    /// network trained from random weights (loaded weights overwrite it).
    pub fn with_init(
        p: nn::Path,
        depth: ResNetDepth,
        num_input_images: i64,
        zero_init_residual: bool,
    ) -> Self {
        let z = zero_init_residual;
        let mut c_in = 64;
        let mut stages = Vec::with_capacity(4);
        for (s, (&n, planes)) in depth
            .blocks()
            .iter()
            .zip([64i64, 128, 256, 512])
            .enumerate()
        {
            let sp = &p / format!("layer{}", s + 1);
            let mut blocks: Vec<Box<dyn ModuleT>> = Vec::with_capacity(n);
            for b in 0..n {
                // torchvision: stride 2 on the first block of layer2..4
                let stride = if b == 0 && s > 0 { 2 } else { 1 };
                if depth.bottleneck() {
                    blocks.push(Box::new(Bottleneck::new(&sp / b, c_in, planes, stride, z)));
                    c_in = planes * Bottleneck::EXPANSION;
                } else {
                    blocks.push(Box::new(BasicBlock::new(&sp / b, c_in, planes, stride, z)));
                    c_in = planes;
                }
            }
            stages.push(blocks);
        }
        let mut stages = stages.into_iter();
        // unwraps: exactly four stages were pushed above
        Self {
            conv1: conv(&p / "conv1", 3 * num_input_images, 64, 7, 2),
            bn1: batch_norm2d(&p / "bn1", 64),
            layer1: stages.next().unwrap(),
            layer2: stages.next().unwrap(),
            layer3: stages.next().unwrap(),
            layer4: stages.next().unwrap(),
            depth,
            num_input_images,
        }
    }

    /// torchvision `resnet18` (BasicBlock [2,2,2,2]).
    pub fn resnet18(p: nn::Path, num_input_images: i64) -> Self {
        Self::new(p, ResNetDepth::R18, num_input_images)
    }

    /// torchvision `resnet101` (Bottleneck [3,4,23,3]).
    pub fn resnet101(p: nn::Path, num_input_images: i64) -> Self {
        Self::new(p, ResNetDepth::R101, num_input_images)
    }

    pub fn depth(&self) -> ResNetDepth {
        self.depth
    }

    pub fn num_input_images(&self) -> i64 {
        self.num_input_images
    }

    /// Channels of the five features (Monodepth2 `num_ch_enc`).
    pub fn out_channels(&self) -> [i64; 5] {
        self.depth.num_ch_enc()
    }

    /// Strides of the five features.
    pub fn strides(&self) -> [i64; 5] {
        RESNET_STRIDES
    }

    /// The five encoder features of Monodepth2 `ResnetEncoder.forward`.
    ///
    /// # Shapes
    /// `x`: [B, 3·n, H, W] → `[f0 [B,64,H/2,W/2], f1 [B,c1,H/4,W/4], f2 [.., H/8], f3 [.., H/16],
    /// f4 [B,c4,H/32,W/32]]` with c = `out_channels()` (sizes are ceiling divisions).
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Vec<Tensor> {
        // [B, 3n, H, W] -> [B, 64, H/2, W/2]
        let f0 = x.apply(&self.conv1).apply_t(&self.bn1, train).relu();
        let mut feats = vec![f0];
        // [B, 64, H/2, W/2] -> [B, 64, H/4, W/4]
        let mut x = feats[0].max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false);
        for stage in [&self.layer1, &self.layer2, &self.layer3, &self.layer4] {
            for block in stage.iter() {
                x = block.forward_t(&x, train);
            }
            feats.push(x.shallow_clone());
        }
        feats
    }
}

/// Monodepth2's pretrained-weight adaptation for `ResNetMultiImageInput`: the 3-channel conv1
/// weight [64, 3, 7, 7] repeated `num_input_images` times along the input channels and divided by
/// `num_input_images` → [64, 3n, 7, 7] (`torch.cat([w] * n, 1) / n`), so that n identical frames
/// give the features of one. `tools/convert_weights.py resnet --num-input-images` does the same.
pub fn adapt_conv1_weight(w: &Tensor, num_input_images: i64) -> anyhow::Result<Tensor> {
    let (o, c, kh, kw) = w
        .size4()
        .map_err(|e| anyhow::anyhow!("conv1 weight: {e}"))?;
    anyhow::ensure!(
        c == 3 && num_input_images >= 1,
        "conv1 weight: expected [O, 3, kh, kw] and num_input_images >= 1, got [{o}, {c}, {kh}, {kw}] and {num_input_images}"
    );
    Ok(w.repeat([1, num_input_images, 1, 1]) / num_input_images as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn count(depth: ResNetDepth, n: i64) -> i64 {
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = ResNet::new(vs.root(), depth, n);
        vs.trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum()
    }

    /// torchvision's published counts minus the fc layer (512·e·1000 + 1000).
    #[test]
    fn parameter_counts_match_torchvision() {
        assert_eq!(count(ResNetDepth::R18, 1), 11_689_512 - 513_000);
        assert_eq!(count(ResNetDepth::R34, 1), 21_797_672 - 513_000);
        assert_eq!(count(ResNetDepth::R50, 1), 25_557_032 - 2_049_000);
        assert_eq!(count(ResNetDepth::R101, 1), 44_549_160 - 2_049_000);
        // 6-channel PoseNet encoder: 64·3·7·7 = 9408 more conv1 weights
        assert_eq!(count(ResNetDepth::R18, 2), 11_689_512 - 513_000 + 9_408);
    }

    #[test]
    fn features_have_monodepth2_shapes() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = ResNet::resnet18(vs.root(), 1);
        let x = Tensor::randn([1, 3, 64, 96], (Kind::Float, Device::Cpu));
        let f = tch::no_grad(|| net.forward_t(&x, false));
        let shapes: Vec<Vec<i64>> = f.iter().map(|t| t.size()).collect();
        assert_eq!(
            shapes,
            [
                [1, 64, 32, 48],
                [1, 64, 16, 24],
                [1, 128, 8, 12],
                [1, 256, 4, 6],
                [1, 512, 2, 3]
            ]
        );
    }

    /// With `zero_init_residual` every block starts as its shortcut: layer1 of a ResNet-18 (no
    /// downsample) passes the max-pooled stem through unchanged, in training mode too; the same
    /// weights without it do not.
    #[test]
    fn zero_init_residual_blocks_start_as_their_shortcut() {
        let x = Tensor::randn([2, 3, 32, 48], (Kind::Float, Device::Cpu));
        for (zero, identity) in [(true, true), (false, false)] {
            let vs = nn::VarStore::new(Device::Cpu);
            let net = ResNet::with_init(vs.root(), ResNetDepth::R18, 1, zero);
            let f = tch::no_grad(|| net.forward_t(&x, true));
            let pooled = f[0].max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false);
            let diff = (&f[1] - &pooled).abs().max().double_value(&[]);
            assert_eq!(
                diff < 1e-6,
                identity,
                "zero_init_residual {zero}: layer1 − stem = {diff}"
            );
        }
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = ResNet::with_init(vs.root(), ResNetDepth::R50, 1, true);
        let named = vs.variables();
        assert_eq!(
            named["layer3.2.bn3.weight"]
                .abs()
                .sum(Kind::Float)
                .double_value(&[]),
            0.0
        );
        assert_eq!(
            named["layer3.2.bn2.weight"]
                .mean(Kind::Float)
                .double_value(&[]),
            1.0
        );
    }

    #[test]
    fn adapted_conv1_sees_identical_frames_as_one() {
        let w = Tensor::randn([64, 3, 7, 7], (Kind::Float, Device::Cpu));
        let w2 = adapt_conv1_weight(&w, 2).unwrap();
        assert_eq!(w2.size(), [64, 6, 7, 7]);
        let x = Tensor::randn([1, 3, 16, 16], (Kind::Float, Device::Cpu));
        let one = x.conv2d(&w, None::<Tensor>, [2, 2], [3, 3], [1, 1], 1);
        let two = Tensor::cat(&[&x, &x], 1).conv2d(&w2, None::<Tensor>, [2, 2], [3, 3], [1, 1], 1);
        let diff = (&one - &two).abs().max().double_value(&[]);
        assert!(diff < 1e-4, "max diff {diff}");
        assert!(adapt_conv1_weight(&w2, 2).is_err());
    }
}
