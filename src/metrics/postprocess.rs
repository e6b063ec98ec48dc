//! Panoptic-DeepLab post-processing: semantic argmax + centre heatmap + offsets -> panoptic map.
//!
//! Sources: CoDEPS `misc/post_processing_panoptic.py` / `algos/instance_seg.py panoptic_fusion`
//! (robot-learning-freiburg/CoDEPS), Panoptic-DeepLab
//! `segmentation/model/post_processing/instance_post_processing.py` (bowenc0221/panoptic-deeplab);
//! decisions: docs/metrics.md, "Post-processing".
//!
//! 1. centres: values ≤ threshold become −1; NMS keeps values equal to their k×k max-pool
//!    (plateaus survive); candidates are values > 0; with ≥ top_k candidates only values strictly
//!    greater than the top_k-th largest stay (CoDEPS; may keep fewer than top_k on ties);
//! 2. grouping: each pixel goes to the nearest centre (Euclidean, first on ties) of its predicted
//!    centre `p + offset(p)` (dy, dx); instance id = raster index of the centre + 1; thing pixels
//!    only (thing mask from the semantic argmax);
//! 3. merge: an instance's class is the majority vote of the semantic labels under it (smallest
//!    class on ties); per class, instances are numbered 1, 2, … in instance-id order; stuff pixels
//!    get `class*1000` when their class covers ≥ stuff_area pixels of the image; everything else
//!    (thing pixels without a centre, small stuff) is void 32000 (CoDEPS writes −1; see
//!    docs/formats.md).
//!
//! Batched over B and written in tensor ops only.
pub use crate::config::PostProcessConfig;
use crate::data::labels::{LabelSet, LABEL_DIVISOR, VOID_PANOPTIC};
use tch::{Kind, Tensor};

/// Result of [`panoptic_fusion`].
#[derive(Debug)]
pub struct PanopticPrediction {
    /// `[B, H, W]` i64, class*1000 + instance, void 32000
    pub panoptic: Tensor,
    /// `[B, H, W]` i64 semantic argmax
    pub semantic: Tensor,
    /// `[B, H, W]` i64 instance index (centre raster index + 1), 0 = none
    pub instance: Tensor,
    /// `[B, K]` flat centre indices y*W + x and `[B, K]` validity (K = min(top_k, H*W))
    pub centers: Tensor,
    pub center_valid: Tensor,
}

/// Detected centres. `center` `[B, 1, H, W]` -> (flat indices `[B, K]` in raster order, valid
/// `[B, K]` bool), invalid slots after the valid ones.
pub fn find_centers(center: &Tensor, cfg: &PostProcessConfig) -> (Tensor, Tensor) {
    let (b, _, h, w) = center.size4().unwrap_or((1, 1, 1, 1));
    let c = center.to_kind(Kind::Float);
    let c = c.where_scalarother(&c.gt(cfg.center_threshold), -1.0);
    let pad = (cfg.nms_kernel - 1) / 2;
    let pooled = c.max_pool2d(
        [cfg.nms_kernel, cfg.nms_kernel],
        [1, 1],
        [pad, pad],
        [1, 1],
        false,
    );
    let c = c
        .where_scalarother(&c.eq_tensor(&pooled), -1.0)
        .view([b, h * w]); // [B, HW]
    let k = cfg.top_k.min(h * w).max(1);
    let (top, _) = c.topk(k, 1, true, true);
    let count = c.gt(0.0).sum_dim_intlist(1, true, Kind::Int64); // [B, 1]
    let kth = top.narrow(1, k - 1, 1); // [B, 1]
    let thr = kth.where_scalarother(&count.ge(cfg.top_k), 0.0);
    let keep = c.gt_tensor(&thr).logical_and(&c.gt(0.0)); // [B, HW]
                                                          // raster order: kept indices first, ascending
    let pos = Tensor::arange(h * w, (Kind::Int64, c.device())).unsqueeze(0);
    let key = pos.where_scalarother(&keep, h * w);
    let (sorted, _) = key.sort(1, false);
    let idx = sorted.narrow(1, 0, k);
    let valid = idx.lt(h * w);
    (idx.clamp_max(h * w - 1), valid)
}

/// Nearest-centre grouping. Returns `[B, H, W]` i64 instance ids (1-based slot, 0 if no centre).
fn group_pixels(offset: &Tensor, centers: &Tensor, valid: &Tensor, h: i64, w: i64) -> Tensor {
    let b = offset.size()[0];
    let dev = offset.device();
    let k = centers.size()[1];
    let cy = centers
        .divide_scalar_mode(w, "floor")
        .to_kind(Kind::Float)
        .unsqueeze(1); // [B, 1, K]
    let cx = centers.remainder(w).to_kind(Kind::Float).unsqueeze(1);
    let ys = Tensor::arange(h, (Kind::Float, dev))
        .view([1, h, 1])
        .expand([b, h, w], false);
    let xs = Tensor::arange(w, (Kind::Float, dev))
        .view([1, 1, w])
        .expand([b, h, w], false);
    let off = offset.to_kind(Kind::Float);
    let py = (ys + off.select(1, 0)).reshape([b, h * w, 1]);
    let px = (xs + off.select(1, 1)).reshape([b, h * w, 1]);
    let inf = Tensor::full([b, 1, k], f64::INFINITY, (Kind::Float, dev));
    let zero = Tensor::zeros([b, 1, k], (Kind::Float, dev));
    let penalty = zero.where_self(&valid.unsqueeze(1), &inf);
    // chunks of pixels keep the [B, n, K] distance tensor bounded
    let chunk = ((1i64 << 24) / (b * k).max(1)).max(1);
    let mut parts = Vec::new();
    let mut start = 0;
    while start < h * w {
        let n = chunk.min(h * w - start);
        let dy = py.narrow(1, start, n) - &cy;
        let dx = px.narrow(1, start, n) - &cx;
        let d = &dy * &dy + &dx * &dx + &penalty; // [B, n, K]
        parts.push(d.argmin(2, false) + 1);
        start += n;
    }
    let ins = Tensor::cat(&parts, 1).view([b, h, w]);
    let any = valid.any_dim(1, false).view([b, 1, 1]);
    ins * any.to_kind(Kind::Int64)
}

/// Panoptic fusion of a batch (see the module doc).
///
/// # Shapes
/// `semantic` `[B, C, H, W]` logits or probabilities, `center` `[B, 1, H, W]`, `offset`
/// `[B, 2, H, W]` (dy, dx) pixels -> [`PanopticPrediction`].
pub fn panoptic_fusion(
    semantic: &Tensor,
    center: &Tensor,
    offset: &Tensor,
    labels: LabelSet,
    cfg: &PostProcessConfig,
) -> PanopticPrediction {
    let (b, c, h, w) = semantic.size4().unwrap_or((1, 1, 1, 1));
    let dev = semantic.device();
    let sem = semantic.argmax(1, false); // [B, H, W]
    let thing_lut = Tensor::from_slice(
        &(0..c)
            .map(|i| labels.is_thing(i as u8))
            .collect::<Vec<bool>>(),
    )
    .to_device(dev);
    let is_thing = thing_lut
        .index_select(0, &sem.flatten(0, -1))
        .view([b, h, w]);
    let (centers, valid) = find_centers(center, cfg);
    let k = centers.size()[1];
    let ins = group_pixels(offset, &centers, &valid, h, w) * is_thing.to_kind(Kind::Int64);
    // majority vote: counts [B, K+1, C] of semantic labels per instance (thing pixels only)
    let img = Tensor::arange(b, (Kind::Int64, dev)).view([b, 1, 1]);
    let key = ((&img * (k + 1) + &ins) * c + &sem).flatten(0, -1);
    let weight = is_thing.flatten(0, -1).to_kind(Kind::Float);
    let votes = key
        .bincount(Some(&weight), b * (k + 1) * c)
        .view([b, k + 1, c]);
    let class = votes.argmax(2, false); // [B, K+1], first max = smallest class on ties
    let present = votes.sum_dim_intlist(2, false, Kind::Float).gt(0.0);
    let present =
        present.logical_and(&Tensor::arange(k + 1, (Kind::Int64, dev)).gt(0).unsqueeze(0));
    // per-class running number in instance-id order
    let onehot = class.one_hot(c) * present.unsqueeze(2).to_kind(Kind::Int64); // [B, K+1, C]
    let number = onehot
        .cumsum(1, Kind::Int64)
        .gather(2, &class.unsqueeze(2), false)
        .squeeze_dim(2);
    let div = LABEL_DIVISOR as i64;
    let void = VOID_PANOPTIC as i64;
    let inst_id = (&class * div + &number).where_scalarother(&present, void); // [B, K+1]
    let thing_pan = inst_id
        .gather(1, &ins.view([b, h * w]), false)
        .view([b, h, w]);
    let thing_pan = thing_pan.where_scalarother(&ins.gt(0), void);
    // stuff: class area per image
    let stuff = is_thing.logical_not();
    let area = (&img * c + &sem)
        .flatten(0, -1)
        .bincount(Some(&stuff.flatten(0, -1).to_kind(Kind::Float)), b * c)
        .view([b, c]);
    let area_px = area.gather(1, &sem.view([b, h * w]), false).view([b, h, w]);
    let stuff_pan = (&sem * div).where_scalarother(&area_px.ge(cfg.stuff_area as f64), void);
    let panoptic = thing_pan.where_self(&is_thing, &stuff_pan);
    PanopticPrediction {
        panoptic,
        semantic: sem,
        instance: ins,
        centers,
        center_valid: valid,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// codeps14 logits with class `cls[y][x]` winning.
    fn logits(cls: &[Vec<i64>]) -> Tensor {
        let (h, w) = (cls.len() as i64, cls[0].len() as i64);
        let t = Tensor::from_slice(&cls.concat()).view([1, h, w]);
        t.one_hot(14).permute([0, 3, 1, 2]).to_kind(Kind::Float)
    }

    #[test]
    fn two_cars_are_grouped_by_offset_and_numbered_per_class() {
        let (h, w) = (8i64, 16i64);
        // everything car (11) except the top row road (0) and column 15 person (9)
        let mut cls = vec![vec![11i64; w as usize]; h as usize];
        cls[0] = vec![0; w as usize];
        for row in cls.iter_mut().skip(1) {
            row[15] = 9;
        }
        let center = Tensor::zeros([1, 1, h, w], (Kind::Float, Device::Cpu));
        let _ = center.get(0).get(0).get(4).get(3).fill_(0.9);
        let _ = center.get(0).get(0).get(4).get(12).fill_(0.8);
        let _ = center.get(0).get(0).get(1).get(1).fill_(0.05); // below threshold
                                                                // offsets: left half points at (4, 3), right half at (4, 12)
        let ys = Tensor::arange(h, (Kind::Float, Device::Cpu))
            .view([h, 1])
            .expand([h, w], false);
        let xs = Tensor::arange(w, (Kind::Float, Device::Cpu))
            .view([1, w])
            .expand([h, w], false);
        let right = xs.ge(8.0).to_kind(Kind::Float);
        let ty = Tensor::full([h, w], 4.0, (Kind::Float, Device::Cpu));
        let tx = &right * 12.0 + (1.0 - &right) * 3.0;
        let offset = Tensor::stack(&[&ty - &ys, &tx - &xs], 0).unsqueeze(0);
        let p = panoptic_fusion(
            &logits(&cls),
            &center,
            &offset,
            LabelSet::Codeps14,
            &PostProcessConfig::default(),
        );
        let at = |y: i64, x: i64| p.panoptic.int64_value(&[0, y, x]);
        assert_eq!(
            p.center_valid
                .to_kind(Kind::Int64)
                .sum(Kind::Int64)
                .int64_value(&[]),
            2
        );
        assert_eq!(at(0, 0), 0, "road is stuff");
        assert_eq!(at(5, 2), 11001, "left car");
        assert_eq!(at(5, 10), 11002, "right car");
        // the person column groups with the right centre, whose majority class is car: the
        // instance is one car, so the person pixels are part of car 2
        assert_eq!(at(5, 15), 11002);
        assert_eq!(p.semantic.int64_value(&[0, 5, 15]), 9);
        // no centres at all: thing pixels are void
        let none = panoptic_fusion(
            &logits(&cls),
            &center.zeros_like(),
            &offset,
            LabelSet::Codeps14,
            &PostProcessConfig::default(),
        );
        assert_eq!(none.panoptic.int64_value(&[0, 5, 2]), VOID_PANOPTIC as i64);
        assert_eq!(none.panoptic.int64_value(&[0, 0, 2]), 0);
    }

    #[test]
    fn nms_top_k_strictness_and_stuff_area() {
        // 1 x 1 x 1 x 24 centre map: peaks at 0 (0.9), 8 (0.5), 16 (0.5), 23 (0.7)
        let mut v = vec![0f32; 24];
        v[0] = 0.9;
        v[1] = 0.8; // suppressed by NMS (neighbour of 0.9)
        v[8] = 0.5;
        v[16] = 0.5;
        v[23] = 0.7;
        let center = Tensor::from_slice(&v).view([1, 1, 1, 24]);
        let cfg = PostProcessConfig {
            top_k: 3,
            ..Default::default()
        };
        let (idx, valid) = find_centers(&center, &cfg);
        let got: Vec<i64> = Vec::try_from(&idx.masked_select(&valid)).unwrap();
        // 4 candidates >= top_k 3: the 3rd largest is 0.5, strictly greater keeps 0.9 and 0.7
        assert_eq!(got, vec![0, 23]);
        let (idx, valid) = find_centers(&center, &PostProcessConfig::default());
        assert_eq!(
            Vec::<i64>::try_from(&idx.masked_select(&valid)).unwrap(),
            vec![0, 8, 16, 23]
        );
        // stuff area: a 2-pixel sidewalk region is void with stuff_area 3
        let cls = vec![vec![0i64, 0, 0, 1, 1]];
        let z = Tensor::zeros([1, 1, 1, 5], (Kind::Float, Device::Cpu));
        let off = Tensor::zeros([1, 2, 1, 5], (Kind::Float, Device::Cpu));
        let p = panoptic_fusion(
            &logits(&cls),
            &z,
            &off,
            LabelSet::Codeps14,
            &PostProcessConfig {
                stuff_area: 3,
                ..Default::default()
            },
        );
        assert_eq!(
            Vec::<i64>::try_from(&p.panoptic.flatten(0, -1)).unwrap(),
            vec![0, 0, 0, 32000, 32000]
        );
    }
}
