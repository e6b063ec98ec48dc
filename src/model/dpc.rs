//! Dense Prediction Cell (Chen et al., NeurIPS 2018) as EfficientPS builds it, the context block
//! of PDCast's temporal module (paper §III-A, Fig. 3b).
//!
//! DeepSceneSeg/EfficientPS @ e1c92c3 `mmdet/models/mask_heads/efficientps_semantic_head.py`
//! `DPC` (`__init__`, `forward`): five 3×3 depthwise-separable units with
//! dilations (1,6), (1,1), (6,21), (18,15), (6,3) in module order; unit 0 reads the input, units
//! 1–3 read unit 0, unit 4 reads unit 3; concat [u0, u1, u2, u3, u4]; 1×1 projection. Every conv is
//! bias-free and followed by BN + leaky ReLU(0.01) (EfficientPS's InPlace-ABN; here plain BN,
//! since no pretrained DPC weights are imported, see docs/architecture.md). Zero padding equal to
//! the dilation per axis keeps the spatial size.
//!
//! Widths follow the APSNet pattern (robot-learning-freiburg/APSNet @ 46f95ea `DPC` in
//! `mmdet/models/mask_heads/new_semantic_head_depth.py`): unit 0 maps `in -> branch`, the others
//! `branch -> branch`, the projection `5·branch -> out`. Names as EfficientPS:
//! `convs.{i}.{depthwise_conv,pointwise_conv}.{conv,bn}`, `conv.{conv,bn}`.
use crate::model::layers::{batch_norm2d, BatchNorm2d};
use tch::nn::{self, ModuleT};
use tch::Tensor;

/// (vertical, horizontal) dilation of unit i, EfficientPS module order.
pub const DILATIONS: [(i64, i64); 5] = [(1, 6), (1, 1), (6, 21), (18, 15), (6, 3)];
/// Which earlier output each unit reads (`None` = the cell input).
const INPUTS: [Option<usize>; 5] = [None, Some(0), Some(0), Some(0), Some(3)];
const LEAKY_SLOPE: f64 = 0.01;

/// conv (no bias) + BN + leaky ReLU: mmcv's `ConvModule` with an activated norm.
#[derive(Debug)]
struct ConvModule {
    conv: nn::Conv<[i64; 2]>,
    bn: BatchNorm2d,
}

impl ConvModule {
    fn new(p: nn::Path, c_in: i64, c_out: i64, k: i64, dilation: (i64, i64), groups: i64) -> Self {
        let (dh, dw) = dilation;
        let pad = if k == 1 { [0, 0] } else { [dh, dw] };
        let cfg = nn::ConvConfigND::<[i64; 2]> {
            stride: [1, 1],
            padding: pad,
            dilation: [dh, dw],
            groups,
            bias: false,
            ws_init: nn::Init::Kaiming {
                dist: nn::init::NormalOrUniform::Normal,
                fan: nn::init::FanInOut::FanOut,
                non_linearity: nn::init::NonLinearity::ReLU,
            },
            bs_init: nn::Init::Const(0.),
            padding_mode: nn::PaddingMode::Zeros,
        };
        let conv = nn::conv(&p / "conv", c_in, c_out, [k, k], cfg);
        Self {
            conv,
            bn: batch_norm2d(&p / "bn", c_out),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.apply(&self.conv)
            .apply_t(&self.bn, train)
            .leaky_relu_with_slope(LEAKY_SLOPE)
    }
}

trait LeakySlope {
    fn leaky_relu_with_slope(&self, slope: f64) -> Tensor;
}

impl LeakySlope for Tensor {
    fn leaky_relu_with_slope(&self, slope: f64) -> Tensor {
        // tch's `leaky_relu()` has PyTorch's default slope 0.01; spelled out for clarity
        self.maximum(&(self * slope))
    }
}

/// One depthwise-separable unit: depthwise 3×3 (dilated) + BN/act, pointwise 1×1 + BN/act.
#[derive(Debug)]
struct SeparableUnit {
    depthwise_conv: ConvModule,
    pointwise_conv: ConvModule,
}

impl SeparableUnit {
    fn new(p: nn::Path, c_in: i64, c_out: i64, dilation: (i64, i64)) -> Self {
        Self {
            depthwise_conv: ConvModule::new(&p / "depthwise_conv", c_in, c_in, 3, dilation, c_in),
            pointwise_conv: ConvModule::new(&p / "pointwise_conv", c_in, c_out, 1, (1, 1), 1),
        }
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let y = self.depthwise_conv.forward_t(x, train);
        self.pointwise_conv.forward_t(&y, train)
    }
}

/// The Dense Prediction Cell.
#[derive(Debug)]
pub struct Dpc {
    convs: Vec<SeparableUnit>,
    conv: ConvModule,
}

impl Dpc {
    /// `in_ch` input channels, `branch` channels per unit, `out` after the projection.
    pub fn new(p: nn::Path, in_ch: i64, branch: i64, out: i64) -> Self {
        let convs = DILATIONS
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                SeparableUnit::new(
                    &p / "convs" / i,
                    if i == 0 { in_ch } else { branch },
                    branch,
                    d,
                )
            })
            .collect();
        Self {
            convs,
            conv: ConvModule::new(&p / "conv", 5 * branch, out, 1, (1, 1), 1),
        }
    }
}

impl Dpc {
    /// Make the cell output exact zeros (the projection's BN affine zeroed; leaky ReLU(0) = 0)
    /// while every layer stays trainable: the projection's BN weight gets a gradient at once,
    /// the layers before it from the first update on.
    pub fn zero_output(&self) {
        self.conv.bn.zero_affine();
    }

    /// Scale the cell output down: the projection's BN weight `scale`, its bias 0, so that the
    /// output is leaky ReLU(scale · x̂) (`temporal.init: copy_gate`).
    pub fn scale_output(&self, scale: f64) {
        self.conv.bn.scale_affine(scale);
    }

    /// The five unit outputs `[B, branch, H, W]`, in module order (before the projection).
    fn unit_outputs(&self, x: &Tensor, train: bool) -> Vec<Tensor> {
        let mut outs: Vec<Tensor> = Vec::with_capacity(5);
        for (unit, src) in self.convs.iter().zip(INPUTS) {
            let input = match src {
                None => x,
                Some(j) => &outs[j],
            };
            let y = unit.forward_t(input, train);
            outs.push(y);
        }
        outs
    }
}

impl ModuleT for Dpc {
    /// `[B, C_in, H, W] -> [B, C_out, H, W]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let outs = self.unit_outputs(x, train);
        self.conv.forward_t(&Tensor::cat(&outs, 1), train) // [B, 5*branch, H, W] -> [B, out, H, W]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn keeps_size_and_has_efficientps_names() {
        let vs = nn::VarStore::new(Device::Cpu);
        let dpc = Dpc::new(vs.root() / "dpc", 12, 8, 6);
        let x = Tensor::randn([2, 12, 5, 23], (Kind::Float, Device::Cpu));
        let y = dpc.forward_t(&x, true);
        assert_eq!(y.size(), vec![2, 6, 5, 23]);
        let v = vs.variables();
        assert_eq!(
            v["dpc.convs.0.depthwise_conv.conv.weight"].size(),
            vec![12, 1, 3, 3]
        );
        assert_eq!(
            v["dpc.convs.0.pointwise_conv.conv.weight"].size(),
            vec![8, 12, 1, 1]
        );
        assert_eq!(
            v["dpc.convs.4.depthwise_conv.bn.running_var"].size(),
            vec![8]
        );
        assert_eq!(v["dpc.conv.conv.weight"].size(), vec![6, 40, 1, 1]);
        assert!(!v.keys().any(|k| k.ends_with("conv.bias")));
        // 5 units x (dw conv + dw bn(4) + pw conv + pw bn(4)) + proj conv + proj bn(4)
        assert_eq!(v.len(), 5 * 10 + 5);
    }

    /// Each unit's exact 2-D reach from an impulse: with all-positive weights a unit's output is
    /// non-zero exactly on the Minkowski sum of the 3×3 dilated tap sets along its input chain,
    /// so a transposed (h, w) dilation or a unit reading the wrong input changes the set. The
    /// expected sets are written out from EfficientPS's `DPC` (not derived from `DILATIONS` /
    /// `INPUTS`).
    #[test]
    fn each_unit_reaches_exactly_its_dilated_taps() {
        let vs = nn::VarStore::new(Device::Cpu);
        let dpc = Dpc::new(vs.root(), 1, 1, 1);
        tch::no_grad(|| {
            for (name, mut v) in vs.variables() {
                if name.ends_with("conv.weight") {
                    let _ = v.fill_(1.0);
                }
            }
        });
        let (h, w, cy, cx) = (61i64, 71i64, 30i64, 35i64);
        let x = Tensor::zeros([1, 1, h, w], (Kind::Float, Device::Cpu));
        let _ = x.narrow(2, cy, 1).narrow(3, cx, 1).fill_(1.0);
        let outs = tch::no_grad(|| dpc.unit_outputs(&x, false));
        type Set = std::collections::BTreeSet<(i64, i64)>;
        let taps = |(dh, dw): (i64, i64), from: &Set| -> Set {
            let mut out = Set::new();
            for &(y, x) in from {
                for a in [-1, 0, 1] {
                    for b in [-1, 0, 1] {
                        out.insert((y + a * dh, x + b * dw));
                    }
                }
            }
            out
        };
        // EfficientPS: u0 = input (1,6); u1 = u0 (1,1); u2 = u0 (6,21); u3 = u0 (18,15); u4 = u3 (6,3)
        let u0 = taps((1, 6), &[(cy, cx)].into());
        let u3 = taps((18, 15), &u0);
        let want = [
            u0.clone(),
            taps((1, 1), &u0),
            taps((6, 21), &u0),
            u3.clone(),
            taps((6, 3), &u3),
        ];
        for (i, (o, want)) in outs.iter().zip(&want).enumerate() {
            let o = o.squeeze();
            let got: Set = (0..h)
                .flat_map(|y| (0..w).map(move |x| (y, x)))
                .filter(|&(y, x)| o.double_value(&[y, x]) > 0.0)
                .collect();
            assert_eq!(&got, want, "unit {i}");
        }
    }

    #[test]
    fn branch_graph_reads_the_right_inputs() {
        // unit 4 reads unit 3 which reads unit 0: a change at one pixel of the input spreads
        // through the dilations; check the receptive field along the width axis exceeds a single
        // unit's (6 of unit 0 + 15 of unit 3 + 3 of unit 4 = 24 columns each side)
        let vs = nn::VarStore::new(Device::Cpu);
        let dpc = Dpc::new(vs.root(), 1, 1, 1);
        let x = Tensor::zeros([1, 1, 1, 80], (Kind::Float, Device::Cpu));
        let base = dpc.forward_t(&x, false);
        let x2 = x.copy();
        let _ = x2.narrow(3, 40, 1).fill_(1.0);
        let diff = (dpc.forward_t(&x2, false) - base).abs().squeeze();
        let reach: Vec<i64> = (0..80).filter(|&i| diff.double_value(&[i]) > 0.0).collect();
        assert!(
            reach.contains(&(40 - 24)) || reach.contains(&(40 + 24)),
            "{reach:?}"
        );
    }
}
