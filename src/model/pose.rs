//! PoseNet of the paper (§IV "Depth Decoder": "a ResNet-18 backbone followed by a four-layer
//! convolutional network", training only): nianticlabs/monodepth2 @ b676244
//! `networks/pose_decoder.py` (`PoseDecoder`), `networks/resnet_encoder.py`
//! (`ResNetMultiImageInput`, 6-channel conv1), `layers.py` (`transformation_from_parameters`,
//! `rot_from_axisangle`, `get_translation_matrix`) and `trainer.py` (`predict_poses`: frame order,
//! inversion); CoDEPS @ 555c306 `models/pose_head.py` (`PoseHead`) is the same decoder.
//!
//! Names: the encoder is torchvision ResNet-18 at `encoder.*` (Monodepth2 `pose_encoder.pth`,
//! CoDEPS `backbone_pose_sflow.*`), the decoder Monodepth2's `net.{0..3}` at `decoder.net.*`
//! (Monodepth2 `pose.pth`, CoDEPS `pose_head.*`). net.0 = squeeze 1×1, net.1/net.2 = 3×3
//! (zero padding), net.3 = 1×1 to 6·frames.
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::Tensor;

use super::layers::conv;
use super::resnet::{ResNet, ResNetDepth};

/// Input normalisation of PoseNet's ResNet-18, which must match the weights it starts from.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum PoseInput {
    /// Monodepth2: `(x − 0.45) / 0.225`
    #[default]
    Monodepth2,
    /// ImageNet mean/std, as CoDEPS feeds its pose network (`convert_weights.py codeps --only pose`)
    Imagenet,
}

/// Monodepth2 `PoseDecoder(num_ch_enc, num_input_features, num_frames_to_predict_for)`.
#[derive(Debug)]
pub struct PoseDecoder {
    /// `net.0..3`: squeeze, pose0, pose1, pose2
    net: Vec<nn::Conv2D>,
    num_frames: i64,
}

/// Output of the pose decoder: `0.01·mean_{H,W}(net(x))` split into rotation and translation.
#[derive(Debug)]
pub struct PoseOutputs {
    /// axis-angle, `[B, F, 1, 3]` (F = frames to predict for; Monodepth2 uses only index 0)
    pub axisangle: Tensor,
    /// translation, `[B, F, 1, 3]`
    pub translation: Tensor,
}

impl PoseDecoder {
    /// `c_enc`: channels of the encoder's last feature (512 for ResNet-18);
    /// `num_input_features`: feature maps concatenated after the squeeze (1 in Monodepth2's
    /// `separate_resnet` mode); `num_frames`: 6-vectors predicted (2 in Monodepth2 and CoDEPS).
    pub fn new(p: nn::Path, c_enc: i64, num_input_features: i64, num_frames: i64) -> Self {
        let net = &p / "net";
        let net = vec![
            conv(&net / 0, c_enc, 256, 1),
            conv(&net / 1, num_input_features * 256, 256, 3),
            conv(&net / 2, 256, 256, 3),
            conv(&net / 3, 256, 6 * num_frames, 1),
        ];
        Self { net, num_frames }
    }

    /// # Shapes
    /// `last_features`: `num_input_features` maps `[B, C_enc, h, w]` → axisangle and translation
    /// `[B, F, 1, 3]`. No batch norm: `train` is unused.
    pub fn forward_t(&self, last_features: &[Tensor], _train: bool) -> PoseOutputs {
        let squeezed: Vec<Tensor> = last_features
            .iter()
            .map(|f| f.apply(&self.net[0]).relu())
            .collect();
        // [B, 256·n, h, w]
        let x = Tensor::cat(&squeezed, 1);
        let x = x
            .apply(&self.net[1])
            .relu()
            .apply(&self.net[2])
            .relu()
            .apply(&self.net[3]);
        // mean over W, then H: [B, 6F, h, w] -> [B, 6F]
        let x = x.mean_dim(3, false, None).mean_dim(2, false, None);
        // [B, 6F] -> [B, F, 1, 6]
        let x = x.view([-1, self.num_frames, 1, 6]) * 0.01;
        PoseOutputs {
            axisangle: x.narrow(3, 0, 3),
            translation: x.narrow(3, 3, 3),
        }
    }
}

/// PoseNet: ResNet-18 on two frames concatenated on channels + `PoseDecoder` (Monodepth2's
/// `separate_resnet` pose network; CoDEPS `backbone_pose_sflow` + `pose_head`).
#[derive(Debug)]
pub struct PoseNet {
    encoder: ResNet,
    decoder: PoseDecoder,
}

impl PoseNet {
    /// Full-size PoseNet: ResNet-18 with a 6-channel conv1, decoder predicting 2 frames.
    pub fn new(p: nn::Path) -> Self {
        let encoder = ResNet::new(&p / "encoder", ResNetDepth::R18, 2);
        let c_enc = encoder.out_channels()[4];
        Self {
            encoder,
            decoder: PoseDecoder::new(&p / "decoder", c_enc, 1, 2),
        }
    }

    /// # Shapes
    /// `pair`: `[B, 6, H, W]` (earlier frame first) → axisangle, translation `[B, 2, 1, 3]`.
    pub fn forward_t(&self, pair: &Tensor, train: bool) -> PoseOutputs {
        let feats = self.encoder.forward_t(pair, train);
        // only the last (stride-32) feature map feeds the decoder
        self.decoder.forward_t(&feats[4..], train)
    }

    /// Monodepth2 `predict_poses` for one source frame: the transform T_{0→s} `[B, 4, 4]` that
    /// maps target-camera points into the source camera. A source before the target
    /// (`source_is_past`) is fed as `[source, target]` and the transform inverted; a later one as
    /// `[target, source]`. Only the first predicted 6-vector is used (`axisangle[:, 0]`).
    ///
    /// # Shapes
    /// `target`, `source`: `[B, 3, H, W]` → `[B, 4, 4]`
    pub fn predict_pose(
        &self,
        target: &Tensor,
        source: &Tensor,
        source_is_past: bool,
        train: bool,
    ) -> Tensor {
        let pair = if source_is_past {
            Tensor::cat(&[source, target], 1)
        } else {
            Tensor::cat(&[target, source], 1)
        };
        let out = self.forward_t(&pair, train);
        // [B, 2, 1, 3] -> [B, 1, 3] (index 0)
        let aa = out.axisangle.select(1, 0);
        let t = out.translation.select(1, 0);
        transformation_from_parameters(&aa, &t, source_is_past)
    }

    /// The first predicted 6-vector of each pair: axisangle and translation `[N, 1, 3]`, for
    /// `pairs` `[N, 6, H, W]`, each `[earlier, later]` (one call for many pairs; see
    /// [`Self::predict_pose`] for how a pair's transform is oriented).
    pub fn pair_parameters(&self, pairs: &Tensor, train: bool) -> (Tensor, Tensor) {
        let out = self.forward_t(pairs, train);
        (out.axisangle.select(1, 0), out.translation.select(1, 0))
    }

    pub fn encoder(&self) -> &ResNet {
        &self.encoder
    }
}

/// Monodepth2 `rot_from_axisangle`: Rodrigues' formula, θ = ‖v‖, axis = v / (θ + 1e-7).
///
/// # Shapes
/// `vec`: `[B, 1, 3]` (or `[B, 3]`) → `[B, 4, 4]` with R in the top-left 3×3 and 1 at [3, 3].
pub fn rot_from_axisangle(vec: &Tensor) -> Tensor {
    // [B, 1, 3] -> [B, 3]
    let v = vec.reshape([-1, 3]);
    let angle = v.norm_scalaropt_dim(2, [1], true); // [B, 1]
    let axis = &v / (&angle + 1e-7);
    let (ca, sa) = (angle.cos(), angle.sin());
    let c1 = 1.0 - &ca;
    let (x, y, z) = (
        axis.narrow(1, 0, 1),
        axis.narrow(1, 1, 1),
        axis.narrow(1, 2, 1),
    );
    let (xs, ys, zs) = (&x * &sa, &y * &sa, &z * &sa);
    let (xc, yc, zc) = (&x * &c1, &y * &c1, &z * &c1);
    let (xyc, yzc, zxc) = (&x * &yc, &y * &zc, &z * &xc);
    let zero = x.zeros_like();
    let one = x.ones_like();
    let rows = [
        [&x * &xc + &ca, &xyc - &zs, &zxc + &ys, zero.shallow_clone()],
        [&xyc + &zs, &y * &yc + &ca, &yzc - &xs, zero.shallow_clone()],
        [&zxc - &ys, &yzc + &xs, &z * &zc + &ca, zero.shallow_clone()],
        [zero.shallow_clone(), zero.shallow_clone(), zero, one],
    ];
    let flat: Vec<Tensor> = rows.into_iter().flatten().collect();
    // 16 x [B, 1] -> [B, 16] -> [B, 4, 4]
    Tensor::cat(&flat, 1).view([-1, 4, 4])
}

/// Monodepth2 `get_translation_matrix`: the 4×4 identity with `t` in column 3.
///
/// # Shapes
/// `t`: `[B, 1, 3]` (or `[B, 3]`) → `[B, 4, 4]`
pub fn get_translation_matrix(t: &Tensor) -> Tensor {
    // [B, 1, 3] -> [B, 3]
    let t = t.reshape([-1, 3]);
    let (x, y, z) = (t.narrow(1, 0, 1), t.narrow(1, 1, 1), t.narrow(1, 2, 1));
    let (o, l) = (x.zeros_like(), x.ones_like());
    let flat = [
        &l, &o, &o, &x, &o, &l, &o, &y, &o, &o, &l, &z, &o, &o, &o, &l,
    ];
    // 16 x [B, 1] -> [B, 16] -> [B, 4, 4]
    Tensor::cat(&flat, 1).view([-1, 4, 4])
}

/// Monodepth2 `transformation_from_parameters`: M = T(t)·R, or with `invert` M = Rᵀ·T(−t).
///
/// # Shapes
/// `axisangle`, `translation`: `[B, 1, 3]` → `[B, 4, 4]`
pub fn transformation_from_parameters(
    axisangle: &Tensor,
    translation: &Tensor,
    invert: bool,
) -> Tensor {
    let r = rot_from_axisangle(axisangle);
    if invert {
        let r = r.transpose(1, 2);
        let t = get_translation_matrix(&(-translation));
        r.matmul(&t)
    } else {
        get_translation_matrix(translation).matmul(&r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn rotation_is_orthonormal_and_inverse_composes_to_identity() {
        let aa = Tensor::randn([3, 1, 3], (Kind::Float, Device::Cpu));
        let t = Tensor::randn([3, 1, 3], (Kind::Float, Device::Cpu));
        let r = rot_from_axisangle(&aa);
        let eye = Tensor::eye(4, (Kind::Float, Device::Cpu)).expand([3, 4, 4], true);
        assert!(r
            .matmul(&r.transpose(1, 2))
            .allclose(&eye, 1e-5, 1e-5, false));
        let m = transformation_from_parameters(&aa, &t, false);
        let mi = transformation_from_parameters(&aa, &t, true);
        assert!(m.matmul(&mi).allclose(&eye, 1e-5, 1e-5, false));
        // translation sits in column 3
        let tm = get_translation_matrix(&t);
        assert!(tm
            .narrow(1, 0, 3)
            .select(2, 3)
            .allclose(&t.view([3, 3]), 0., 0., false));
    }

    #[test]
    fn posenet_shapes_and_names() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = PoseNet::new(vs.root() / "pose");
        let vars = vs.variables();
        assert_eq!(vars["pose.encoder.conv1.weight"].size(), [64, 6, 7, 7]);
        assert_eq!(vars["pose.decoder.net.3.weight"].size(), [12, 256, 1, 1]);
        let x = Tensor::randn([2, 3, 64, 64], (Kind::Float, Device::Cpu));
        let m = tch::no_grad(|| net.predict_pose(&x, &x.flip([3]), true, false));
        assert_eq!(m.size(), [2, 4, 4]);
    }
}
