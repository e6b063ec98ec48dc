//! Scoring at the native size of the GT (`eval --score-resolution native`), as the papers score
//! their tables: Graber et al. score Cityscapes at 1024×2048 with cityscapesScripts, Monodepth2
//! scores KITTI at the image's own size with the LiDAR projected there.
//!
//! One sample's raw forecast of one horizon is brought to the GT's size (H, W) before it is
//! post-processed, as Panoptic-DeepLab upsamples its predictions before the fusion:
//! - semantic logits and centre heatmap: bilinear (align_corners false);
//! - offsets (dy, dx): bilinear, multiplied by H/h and W/w (they are pixel distances);
//! - disparity: bilinear (Monodepth2's `cv2.resize` INTER_LINEAR of the disparity), then to depth.
//!
//! The fusion's pixel quantities follow the image, so that only the resolution changes, not what
//! the model predicts: `stuff_area` is scaled by the area ratio, the NMS kernel by the linear
//! ratio (rounded to an odd size); the centre threshold and top-k stay as configured.
use super::evaluate::Forecast;
use super::postprocess::panoptic_fusion;
use crate::config::PostProcessConfig;
use crate::data::labels::LabelSet;
use crate::model::depth_decoder::disp_to_depth;
use crate::model::task::HorizonOutputs;
use anyhow::{bail, Result};
use tch::Tensor;

/// Where `eval` scores a forecast.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ScoreResolution {
    /// the feed size, against GT resized (nearest, LiDAR min-pooled) to it
    #[default]
    Feed,
    /// the GT's own size, the forecast upsampled to it (the module doc)
    Native,
}

impl ScoreResolution {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "feed" => Ok(Self::Feed),
            "native" => Ok(Self::Native),
            _ => bail!("--score-resolution {s}: expected feed or native"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Feed => "feed",
            Self::Native => "native",
        }
    }
}

/// `post` for an image of `to` pixels when it was set for `from` (see the module doc).
pub fn scaled_post(
    post: &PostProcessConfig,
    from: (i64, i64),
    to: (i64, i64),
) -> PostProcessConfig {
    let area = (to.0 * to.1) as f64 / (from.0 * from.1).max(1) as f64;
    let linear = area.sqrt();
    let half = ((post.nms_kernel - 1) as f64 / 2.0 * linear).round() as i64;
    PostProcessConfig {
        stuff_area: (post.stuff_area as f64 * area).round() as i64,
        nms_kernel: 2 * half.max(0) + 1,
        ..*post
    }
}

/// Sample `i` of `o` bilinearly resized to `size` (H, W): (semantic logits, centre, offsets,
/// disparity), each a batch of one.
pub fn upsampled(o: &HorizonOutputs, i: i64, size: (i64, i64)) -> [Tensor; 4] {
    let (h, w) = (o.semantic.size()[2], o.semantic.size()[3]);
    let up = |t: &Tensor| {
        t.narrow(0, i, 1)
            .upsample_bilinear2d([size.0, size.1], false, None, None)
    };
    let scale = Tensor::from_slice(&[size.0 as f32 / h as f32, size.1 as f32 / w as f32])
        .to_device(o.offset.device())
        .view([1, 2, 1, 1]);
    [
        up(&o.semantic),
        up(&o.center),
        up(&o.offset) * scale,
        up(&o.disp[0]),
    ]
}

/// Sample `i`'s forecast post-processed at `size`; `depth_range` is the model's (min, max).
pub fn forecast_at(
    o: &HorizonOutputs,
    i: i64,
    size: (i64, i64),
    depth_range: (f64, f64),
    labels: LabelSet,
    post: &PostProcessConfig,
) -> Forecast {
    let _g = tch::no_grad_guard();
    let feed = (o.semantic.size()[2], o.semantic.size()[3]);
    let [sem, center, offset, disp] = upsampled(o, i, size);
    let post = scaled_post(post, feed, size);
    Forecast {
        panoptic: panoptic_fusion(&sem, &center, &offset, labels, &post),
        depth: disp_to_depth(&disp, depth_range.0, depth_range.1).1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn post_processing_follows_the_image_size() {
        let p = PostProcessConfig {
            stuff_area: 512,
            nms_kernel: 7,
            ..Default::default()
        };
        let q = scaled_post(&p, (512, 1024), (1024, 2048));
        assert_eq!((q.stuff_area, q.nms_kernel), (2048, 13));
        assert_eq!(q.top_k, p.top_k);
        assert_eq!(scaled_post(&p, (64, 64), (64, 64)), p);
    }

    #[test]
    fn offsets_scale_with_the_image_and_constant_maps_stay_constant() {
        let opts = (Kind::Float, Device::Cpu);
        let o = HorizonOutputs {
            disp: vec![Tensor::full([2, 1, 4, 6], 0.25, opts)],
            semantic: Tensor::rand([2, 3, 4, 6], opts),
            center: Tensor::rand([2, 1, 4, 6], opts),
            offset: Tensor::ones([2, 2, 4, 6], opts),
        };
        let [sem, _, off, disp] = upsampled(&o, 1, (8, 18));
        assert_eq!(sem.size(), [1, 3, 8, 18]);
        assert_eq!(
            f64::try_from(off.select(1, 0).mean(Kind::Float)).unwrap(),
            2.0
        );
        assert_eq!(
            f64::try_from(off.select(1, 1).mean(Kind::Float)).unwrap(),
            3.0
        );
        assert_eq!(f64::try_from(disp.max()).unwrap(), 0.25);
    }
}
