//! Shared small blocks of the decoders, the counterpart of Monodepth2's `layers.py`
//! (nianticlabs/monodepth2 @ b676244, `layers.py`: `Conv3x3`, `ConvBlock`, `upsample`) and of the
//! `nn.Sequential` pieces of CoDEPS (robot-learning-freiburg/CoDEPS @ 555c306,
//! `models/instance_head.py`: 1×1 projection + BN + ReLU, depthwise-separable conv + BN + ReLU).
//!
//! Every block builds its variables at the path it is given, with the same relative names as the
//! PyTorch module it mirrors (`conv.weight` for `Conv3x3`, Sequential positions `0`, `1`, `3`, `4`
//! for the CoDEPS blocks), so the decoders that use them load upstream checkpoints unchanged.
use tch::nn::{self, ModuleT};
use tch::Tensor;

/// How a 3×3 convolution pads its input by one pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pad {
    /// `nn.Conv2d(..., padding=1)`: zeros (CoDEPS `upconvs_*`, `semconv_guda`, pose convs)
    Zero,
    /// `nn.ReflectionPad2d(1)` then an unpadded conv (Monodepth2 `Conv3x3`, CoDEPS `dispconvs`)
    Reflect,
}

pub use super::sync_batchnorm::BatchNorm as BatchNorm2d;

/// PyTorch's `BatchNorm2d(c)` (eps 1e-5, momentum 0.1, weight 1, bias 0; tch's default weight
/// init is U(0,1), torchvision's and CoDEPS's is 1), synchronised under `train.sync_batchnorm`.
pub fn batch_norm2d(p: nn::Path, c: i64) -> BatchNorm2d {
    BatchNorm2d::new_2d(p, c)
}

/// PyTorch's default `nn.Conv2d` init for a layer with `fan_in` = C_in/groups·k·k inputs:
/// weight and bias U(−1/√fan_in, 1/√fan_in) (`kaiming_uniform_(a=√5)`); tch's own default is
/// √6 times wider with zero bias. Returns `(ws_init, bs_init)`; used by every decoder conv.
pub fn torch_default_init(fan_in: i64) -> (nn::Init, nn::Init) {
    let bound = 1.0 / (fan_in as f64).sqrt();
    let ws = nn::Init::Kaiming {
        dist: nn::init::NormalOrUniform::Uniform,
        fan: nn::init::FanInOut::FanIn,
        non_linearity: nn::init::NonLinearity::ExplicitGain(1.0 / 3f64.sqrt()),
    };
    (
        ws,
        nn::Init::Uniform {
            lo: -bound,
            up: bound,
        },
    )
}

/// A k×k convolution with bias and PyTorch's default init, stride 1, zero padding k/2.
pub fn conv(p: nn::Path, c_in: i64, c_out: i64, k: i64) -> nn::Conv2D {
    let (ws_init, bs_init) = torch_default_init(c_in * k * k);
    let cfg = nn::ConvConfig {
        padding: k / 2,
        ws_init,
        bs_init,
        ..Default::default()
    };
    nn::conv2d(p, c_in, c_out, k, cfg)
}

/// A k×k convolution, stride 1, k/2 pixels of zero padding, no bias (the BN that follows
/// carries it), `groups` groups: the convolutions inside the CoDEPS Sequentials.
pub fn conv_no_bias(p: nn::Path, c_in: i64, c_out: i64, k: i64, groups: i64) -> nn::Conv2D {
    let (ws_init, _) = torch_default_init(c_in / groups * k * k);
    let cfg = nn::ConvConfig {
        padding: k / 2,
        groups,
        bias: false,
        ws_init,
        ..Default::default()
    };
    nn::conv2d(p, c_in, c_out, k, cfg)
}

/// A 3×3 convolution with bias, stride 1, padded by one pixel as `pad` says. Its variables are
/// `weight` [c_out, c_in, 3, 3] and `bias` [c_out] directly at `p`.
pub fn conv3x3(p: nn::Path, c_in: i64, c_out: i64, pad: Pad) -> nn::Conv2D {
    let padding_mode = match pad {
        Pad::Zero => nn::PaddingMode::Zeros,
        Pad::Reflect => nn::PaddingMode::Reflect,
    };
    let (ws_init, bs_init) = torch_default_init(c_in * 9);
    let cfg = nn::ConvConfig {
        padding: 1,
        padding_mode,
        ws_init,
        bs_init,
        ..Default::default()
    };
    nn::conv2d(p, c_in, c_out, 3, cfg)
}

/// Monodepth2 `ConvBlock` (`Conv3x3` + ELU) and the CoDEPS `Sequential(Conv2d 3×3, ELU)`: a 3×3
/// conv with bias whose `weight`/`bias` sit at the path it is given (Monodepth2 puts that path at
/// `<block>.conv.conv`, CoDEPS at `<block>.0`; the decoders choose, see `depth_decoder.rs`).
#[derive(Debug)]
pub struct ConvBlock {
    conv: nn::Conv2D,
}

impl ConvBlock {
    pub fn new(conv_path: nn::Path, c_in: i64, c_out: i64, pad: Pad) -> Self {
        Self {
            conv: conv3x3(conv_path, c_in, c_out, pad),
        }
    }
}

impl nn::Module for ConvBlock {
    /// `[B, C_in, H, W] -> [B, C_out, H, W]`
    fn forward(&self, x: &Tensor) -> Tensor {
        x.apply(&self.conv).elu()
    }
}

/// Monodepth2 `upsample`: nearest-neighbour ×2 (`F.interpolate(scale_factor=2, mode="nearest")`).
/// `[B, C, H, W] -> [B, C, 2H, 2W]`
pub fn upsample_nearest2x(x: &Tensor) -> Tensor {
    let (h, w) = (x.size()[2], x.size()[3]);
    x.upsample_nearest2d([2 * h, 2 * w], None, None)
}

/// Bilinear resize to `size` = [H', W'] (`F.interpolate(size=..., mode="bilinear")`).
/// `[B, C, H, W] -> [B, C, H', W']`
pub fn upsample_bilinear(x: &Tensor, size: [i64; 2], align_corners: bool) -> Tensor {
    x.upsample_bilinear2d(size, align_corners, None, None)
}

/// CoDEPS 1×1 projection `Sequential(Conv2d(1×1, bias=False), BatchNorm2d, ReLU)`: variables at
/// `0.weight` and `1.{weight,bias,running_mean,running_var}` (ReLU occupies position 2).
#[derive(Debug)]
pub struct ConvBnRelu {
    conv: nn::Conv2D,
    bn: BatchNorm2d,
}

impl ConvBnRelu {
    pub fn new(p: nn::Path, c_in: i64, c_out: i64) -> Self {
        Self {
            conv: conv_no_bias(&p / 0, c_in, c_out, 1, 1),
            bn: batch_norm2d(&p / 1, c_out),
        }
    }
}

impl ModuleT for ConvBnRelu {
    /// `[B, C_in, H, W] -> [B, C_out, H, W]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.apply(&self.conv).apply_t(&self.bn, train).relu()
    }
}

/// CoDEPS / Panoptic-DeepLab depthwise-separable conv: `Sequential(depthwise k×k (groups=C_in, no
/// bias), BN, ReLU, pointwise 1×1 (no bias), BN, ReLU)`; variables at positions 0, 1, 3, 4.
#[derive(Debug)]
pub struct SeparableConvBnRelu {
    depthwise: nn::Conv2D,
    depthwise_bn: BatchNorm2d,
    pointwise: nn::Conv2D,
    pointwise_bn: BatchNorm2d,
}

impl SeparableConvBnRelu {
    /// `k` is the depthwise kernel (5 in CoDEPS), padded by k/2 with zeros.
    pub fn new(p: nn::Path, c_in: i64, c_out: i64, k: i64) -> Self {
        Self {
            depthwise: conv_no_bias(&p / 0, c_in, c_in, k, c_in),
            depthwise_bn: batch_norm2d(&p / 1, c_in),
            pointwise: conv_no_bias(&p / 3, c_in, c_out, 1, 1),
            pointwise_bn: batch_norm2d(&p / 4, c_out),
        }
    }
}

impl ModuleT for SeparableConvBnRelu {
    /// `[B, C_in, H, W] -> [B, C_out, H, W]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.apply(&self.depthwise)
            .apply_t(&self.depthwise_bn, train)
            .relu()
            .apply(&self.pointwise)
            .apply_t(&self.pointwise_bn, train)
            .relu()
    }
}

/// Initialise `l` (`out` = C outputs) to pass on the C inputs starting at `start`, times `gain`:
/// weight zero except `gain`·identity on those columns, bias zero. A module whose output layer
/// this is starts as a (scaled) copy of that part of its input.
pub fn select_input_init(l: &nn::Linear, start: i64, gain: f64) {
    tch::no_grad(|| {
        let mut w = l.ws.shallow_clone();
        let c = w.size()[0];
        let _ = w.zero_();
        w.narrow(1, start, c)
            .copy_(&(Tensor::eye(c, (w.kind(), w.device())) * gain));
        if let Some(b) = &l.bs {
            let _ = b.shallow_clone().zero_();
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn nearest_upsample_repeats_pixels() {
        let x = Tensor::arange(4, (Kind::Float, Device::Cpu)).view([1, 1, 2, 2]);
        let y = upsample_nearest2x(&x);
        assert_eq!(y.size(), [1, 1, 4, 4]);
        let expect = Tensor::from_slice(&[0f32, 0., 1., 1.]).view([1, 1, 1, 4]);
        assert!(y.narrow(2, 1, 1).allclose(&expect, 0., 0., false));
    }

    #[test]
    fn reflect_conv_uses_reflection() {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut conv = conv3x3(vs.root() / "c", 1, 1, Pad::Reflect);
        let mut zero = conv3x3(vs.root() / "z", 1, 1, Pad::Zero);
        tch::no_grad(|| {
            let _ = conv.ws.fill_(1.);
            let _ = zero.ws.fill_(1.);
        });
        let x = Tensor::ones([1, 1, 3, 3], (Kind::Float, Device::Cpu));
        // reflection keeps a constant image constant at the border; zero padding does not
        let r = x.apply(&conv) - conv.bs.as_ref().map(|b| b.view([1, 1, 1, 1])).unwrap();
        assert!(r.allclose(&(x.ones_like() * 9.), 1e-6, 1e-6, false));
        let z = x.apply(&zero) - zero.bs.as_ref().map(|b| b.view([1, 1, 1, 1])).unwrap();
        assert!((z.double_value(&[0, 0, 0, 0]) - 4.).abs() < 1e-6);
    }
}
