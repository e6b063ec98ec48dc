//! Depth decoder of the paper (§IV "Depth Decoder": "we adopt the Monodepth2 architecture"),
//! Godard et al., "Digging Into Self-Supervised Monocular Depth Estimation", ICCV 2019:
//! nianticlabs/monodepth2 @ b676244 `networks/depth_decoder.py` (`DepthDecoder`) and `layers.py`
//! (`disp_to_depth`), and its CoDEPS twin robot-learning-freiburg/CoDEPS @ 555c306
//! `models/depth_head.py` (`DepthHead`), whose pretrained weights PDCast starts from.
//!
//! The two differ only in padding and names (see docs/decoders.md):
//!
//! | layout       | upconv (i, j)                     | dispconv s              | upconv padding |
//! |--------------|-----------------------------------|-------------------------|----------------|
//! | `monodepth2` | `decoder.{2(4−i)+j}.conv.conv.*`  | `decoder.{10+s}.conv.*` | reflection     |
//! | `codeps`     | `upconvs_{j}.{i}.0.*`             | `dispconvs.{s}.1.*`     | zeros          |
//!
//! Both reflection-pad the dispconvs. `conv_slot` is that table. The upconv trunk
//! (`UpconvDecoder`) is shared with CoDEPS's semantic head (`panoptic_decoder/semantic_head.rs`).
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::Tensor;

use super::layers::{conv3x3, upsample_nearest2x, ConvBlock, Pad};

/// Decoder channels per level, Monodepth2 `num_ch_dec` (CoDEPS uses the same).
pub const NUM_CH_DEC: [i64; 5] = [16, 32, 64, 128, 256];

/// Number of disparity scales (0..3, Monodepth2 `--scales` default).
pub const NUM_SCALES: usize = 4;

/// Which upstream checkpoint layout (names and padding) a Monodepth2-style decoder reproduces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum DecoderLayout {
    /// CoDEPS `DepthHead`/`SemanticHead`: `upconvs_{0,1}.{i}.0`, zero-padded upconvs (PDCast's
    /// decoders are initialised from CoDEPS, paper §V-A)
    #[default]
    Codeps,
    /// Monodepth2 `DepthDecoder`: `decoder.{k}` positions, reflection padding everywhere
    Monodepth2,
}

/// The role of one convolution in the decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    /// `upconv(i, j)`: level i ∈ 0..5, j = 0 before the upsampling, 1 after the skip concat
    Upconv(usize, usize),
    /// `dispconv(s)`, s ∈ 0..4
    Disp(usize),
}

/// Position → role table: the variable path of one convolution and its padding.
fn conv_slot(layout: DecoderLayout, slot: Slot) -> (Vec<String>, Pad) {
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    match (layout, slot) {
        // ModuleList order: (4,0),(4,1),(3,0),...,(0,1) = decoder.0..9, then dispconv 0..3 =
        // decoder.10..13; ConvBlock.conv (Conv3x3).conv (Conv2d)
        (DecoderLayout::Monodepth2, Slot::Upconv(i, j)) => {
            let k = 2 * (4 - i) + j;
            (
                s(&["decoder", &k.to_string(), "conv", "conv"]),
                Pad::Reflect,
            )
        }
        (DecoderLayout::Monodepth2, Slot::Disp(sc)) => (
            s(&["decoder", &(10 + sc).to_string(), "conv"]),
            Pad::Reflect,
        ),
        // Sequential(Conv2d, ELU): the conv at 0; Sequential(ReflectionPad2d, Conv2d): at 1
        (DecoderLayout::Codeps, Slot::Upconv(i, j)) => (
            s(&[&format!("upconvs_{j}"), &i.to_string(), "0"]),
            Pad::Zero,
        ),
        (DecoderLayout::Codeps, Slot::Disp(sc)) => {
            (s(&["dispconvs", &sc.to_string(), "1"]), Pad::Reflect)
        }
    }
}

/// `p / parts[0] / parts[1] / ...` (`parts` is never empty: see `conv_slot`).
fn sub_path<'a>(p: &nn::Path<'a>, parts: &[String]) -> nn::Path<'a> {
    parts[1..].iter().fold(p.sub(&parts[0]), |q, c| q.sub(c))
}

/// The Monodepth2 upconv trunk: for i = 4..0, `upconv(i,0)` → nearest ×2 → concat skip f_{i−1}
/// (i > 0, after the upsampled tensor) → `upconv(i,1)`; both ConvBlocks (3×3 conv + ELU).
#[derive(Debug)]
pub struct UpconvDecoder {
    /// `upconvs[i] = [upconv(i,0), upconv(i,1)]`
    upconvs: Vec<[ConvBlock; 2]>,
}

impl UpconvDecoder {
    /// `num_ch_enc`: channels of the five encoder features (strides 2, 4, 8, 16, 32).
    pub fn new(p: &nn::Path, num_ch_enc: &[i64; 5], layout: DecoderLayout) -> Self {
        let block = |i: usize, j: usize, c_in: i64| {
            let (parts, pad) = conv_slot(layout, Slot::Upconv(i, j));
            ConvBlock::new(sub_path(p, &parts), c_in, NUM_CH_DEC[i], pad)
        };
        let upconvs = (0..5)
            .map(|i| {
                let c_in0 = if i == 4 {
                    num_ch_enc[4]
                } else {
                    NUM_CH_DEC[i + 1]
                };
                let c_in1 = NUM_CH_DEC[i] + if i > 0 { num_ch_enc[i - 1] } else { 0 };
                [block(i, 0, c_in0), block(i, 1, c_in1)]
            })
            .collect();
        Self { upconvs }
    }

    /// # Shapes
    /// `feats`: five maps `[B, num_ch_enc[l], H/2^(l+1), W/2^(l+1)]` (H, W multiples of 32) →
    /// the `upconv(i,1)` outputs `x[i]`: `[B, NUM_CH_DEC[i], H/2^i, W/2^i]`, i = 0..5.
    pub fn forward(&self, feats: &[Tensor]) -> Vec<Tensor> {
        let mut outs: Vec<Tensor> = Vec::with_capacity(5);
        let mut x = feats[4].shallow_clone();
        for i in (0..5).rev() {
            x = upsample_nearest2x(&x.apply(&self.upconvs[i][0]));
            if i > 0 {
                // [B, dec_i, 2h, 2w] ++ [B, enc_{i-1}, 2h, 2w]
                x = Tensor::cat(&[&x, &feats[i - 1]], 1);
            }
            x = x.apply(&self.upconvs[i][1]);
            outs.push(x.shallow_clone());
        }
        outs.reverse();
        outs
    }
}

/// Settings of the depth decoder (`model.depth_decoder` in a config).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DepthDecoderConfig {
    /// checkpoint layout (names, padding); CoDEPS by default (the paper loads CoDEPS decoders)
    pub layout: DecoderLayout,
    /// nearest depth in metres that a disparity of 1 maps to; Monodepth2 `--min_depth` 0.1
    pub min_depth: f64,
    /// farthest depth in metres (disparity 0); Monodepth2 `--max_depth` 100
    pub max_depth: f64,
    /// depth in metres an untrained decoder's map is centred on (the disparity biases set to its
    /// sigmoid's logit); 0 (default) = PyTorch's biases, about 2·`min_depth` (Monodepth2's start)
    pub init_depth: f64,
}

impl DepthDecoderConfig {
    /// The sigmoid disparity whose depth is `depth` in this range (`disp_to_depth` inverted).
    pub fn sigmoid_of_depth(&self, depth: f64) -> f64 {
        let (lo, hi) = (1.0 / self.max_depth, 1.0 / self.min_depth);
        (1.0 / depth - lo) / (hi - lo)
    }

    /// `min_depth` < `max_depth`, both positive, and `init_depth` 0 or strictly between them.
    pub fn validate(&self) -> anyhow::Result<()> {
        let (lo, hi, d) = (self.min_depth, self.max_depth, self.init_depth);
        if !(lo > 0.0 && hi > lo && hi.is_finite()) {
            anyhow::bail!(
                "`min_depth` ({lo}) and `max_depth` ({hi}): need 0 < min_depth < max_depth"
            );
        }
        if d != 0.0 && !(d > lo && d < hi) {
            anyhow::bail!(
                "`init_depth` ({d}): 0 or strictly between min_depth ({lo}) and max_depth ({hi})"
            );
        }
        Ok(())
    }
}

impl Default for DepthDecoderConfig {
    fn default() -> Self {
        Self {
            layout: DecoderLayout::Codeps,
            min_depth: 0.1,
            max_depth: 100.0,
            init_depth: 0.0,
        }
    }
}

/// Multi-scale outputs of the depth decoder.
#[derive(Debug)]
pub struct DepthOutputs {
    /// sigmoid disparity at scale s: `[B, 1, H/2^s, W/2^s]`, s = 0..3
    pub disp: [Tensor; NUM_SCALES],
}

/// Monodepth2 `DepthDecoder` / CoDEPS `DepthHead` (always with skips, scales 0..3).
#[derive(Debug)]
pub struct DepthDecoder {
    trunk: UpconvDecoder,
    dispconvs: Vec<nn::Conv2D>,
    cfg: DepthDecoderConfig,
}

impl DepthDecoder {
    pub fn new(p: nn::Path, num_ch_enc: &[i64; 5], cfg: &DepthDecoderConfig) -> Self {
        let dispconvs: Vec<nn::Conv2D> = (0..NUM_SCALES)
            .map(|s| {
                let (parts, pad) = conv_slot(cfg.layout, Slot::Disp(s));
                conv3x3(sub_path(&p, &parts), NUM_CH_DEC[s], 1, pad)
            })
            .collect();
        if cfg.init_depth > 0.0 {
            let s = cfg.sigmoid_of_depth(cfg.init_depth);
            let logit = (s / (1.0 - s)).ln();
            for c in &dispconvs {
                if let Some(b) = &c.bs {
                    tch::no_grad(|| {
                        let _ = b.shallow_clone().fill_(logit);
                    });
                }
            }
        }
        Self {
            trunk: UpconvDecoder::new(&p, num_ch_enc, cfg.layout),
            dispconvs,
            cfg: cfg.clone(),
        }
    }

    /// # Shapes
    /// `feats`: five maps at strides 2..32 → `disp[s]`: `[B, 1, H/2^s, W/2^s]`. The decoder has
    /// no batch norm or dropout, so `train` changes nothing; it is kept for a uniform interface.
    pub fn forward_t(&self, feats: &[Tensor], _train: bool) -> DepthOutputs {
        // [B, C_l, H/2^(l+1), W/2^(l+1)] x5 -> [B, 1, H/2^s, W/2^s] x4
        let x = self.trunk.forward(feats);
        let disp = std::array::from_fn(|s| x[s].apply(&self.dispconvs[s]).sigmoid());
        DepthOutputs { disp }
    }

    /// Depth in metres of a sigmoid disparity, with this decoder's min/max depth.
    pub fn to_depth(&self, disp: &Tensor) -> Tensor {
        disp_to_depth(disp, self.cfg.min_depth, self.cfg.max_depth).1
    }

    pub fn config(&self) -> &DepthDecoderConfig {
        &self.cfg
    }
}

/// Monodepth2 `disp_to_depth`, with the photometric loss that needs it (`loss/photometric.rs`).
pub use crate::loss::photometric::disp_to_depth;

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn names(layout: DecoderLayout, enc: [i64; 5]) -> Vec<(String, Vec<i64>)> {
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = DepthDecoderConfig {
            layout,
            ..Default::default()
        };
        let _d = DepthDecoder::new(vs.root(), &enc, &cfg);
        let mut v: Vec<_> = vs
            .variables()
            .into_iter()
            .map(|(k, t)| (k, t.size()))
            .collect();
        v.sort();
        v
    }

    #[test]
    fn monodepth2_names_and_shapes() {
        let v = names(DecoderLayout::Monodepth2, [64, 64, 128, 256, 512]);
        assert_eq!(v.len(), 28);
        let get = |k: &str| v.iter().find(|(n, _)| n == k).map(|(_, s)| s.clone());
        assert_eq!(
            get("decoder.0.conv.conv.weight"),
            Some(vec![256, 512, 3, 3])
        );
        assert_eq!(get("decoder.7.conv.conv.weight"), Some(vec![32, 96, 3, 3]));
        assert_eq!(get("decoder.9.conv.conv.weight"), Some(vec![16, 16, 3, 3]));
        assert_eq!(get("decoder.13.conv.weight"), Some(vec![1, 128, 3, 3]));
    }

    #[test]
    fn codeps_names_and_shapes() {
        let v = names(DecoderLayout::Codeps, [64, 256, 512, 1024, 2048]);
        assert_eq!(v.len(), 28);
        let get = |k: &str| v.iter().find(|(n, _)| n == k).map(|(_, s)| s.clone());
        assert_eq!(get("upconvs_0.4.0.weight"), Some(vec![256, 2048, 3, 3]));
        assert_eq!(get("upconvs_1.4.0.weight"), Some(vec![256, 1280, 3, 3]));
        assert_eq!(get("upconvs_1.1.0.weight"), Some(vec![32, 96, 3, 3]));
        assert_eq!(get("dispconvs.3.1.weight"), Some(vec![1, 128, 3, 3]));
        let n: i64 = v.iter().map(|(_, s)| s.iter().product::<i64>()).sum();
        assert_eq!(n, 9_014_100); // CoDEPS `DepthHead` over ResNet-101 features
    }

    #[test]
    fn init_depth_centres_the_untrained_map() {
        let enc = [8, 8, 16, 32, 64];
        let feats: Vec<Tensor> = (0..5)
            .map(|l| {
                Tensor::randn(
                    [2, enc[l], 32 >> l, 64 >> l],
                    (tch::Kind::Float, Device::Cpu),
                )
            })
            .collect();
        let median = |init_depth: f64| {
            tch::manual_seed(3);
            let vs = nn::VarStore::new(Device::Cpu);
            let cfg = DepthDecoderConfig {
                init_depth,
                ..Default::default()
            };
            let d = DepthDecoder::new(vs.root(), &enc, &cfg);
            let out = d.forward_t(&feats, false);
            (0..NUM_SCALES)
                .map(|s| d.to_depth(&out.disp[s]).median().double_value(&[]))
                .collect::<Vec<_>>()
        };
        // Monodepth2's start: sigmoid ≈ 0.5, depth ≈ 2·min_depth
        for m in median(0.0) {
            assert!((0.15..0.3).contains(&m), "{m}");
        }
        // the geometric centre of 0.1..100 m: the sigmoid of its disparity is 0.0307
        let cfg = DepthDecoderConfig::default();
        assert!((cfg.sigmoid_of_depth(10f64.sqrt()) - 0.030_66).abs() < 1e-4);
        for m in median(10f64.sqrt()) {
            assert!((m / 10f64.sqrt() - 1.0).abs() < 0.1, "{m}");
        }
        let bad = DepthDecoderConfig {
            init_depth: 200.0,
            ..Default::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("init_depth"));
    }

    #[test]
    fn disp_to_depth_bounds() {
        let d = Tensor::from_slice(&[0f32, 1.]);
        let (scaled, depth) = disp_to_depth(&d, 0.1, 100.);
        assert!((scaled.double_value(&[0]) - 0.01).abs() < 1e-7);
        assert!((depth.double_value(&[0]) - 100.).abs() < 1e-3);
        assert!((depth.double_value(&[1]) - 0.1).abs() < 1e-6);
    }
}
