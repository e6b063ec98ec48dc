//! Pictures: colour maps for depth, semantics and panoptic maps (class colours, instance tints,
//! segment boundaries) in tensor ops; the labelled forecast picture ([`labelled_grid`]: past
//! frames, per-horizon rows, headings, a depth colour bar and a class legend, text in the bundled
//! DejaVu Sans); animated GIFs ([`write_gif`]). Used by TensorBoard logging, `predict` and
//! `stream`; the layout is described in docs/formats.md "Pictures".
mod anim;
mod labelled;
pub mod text;

pub use crate::metrics::column::Column;

/// An RGB picture (for TensorBoard, PNG and GIF), row-major interleaved (HWC).
pub struct Picture {
    pub tag: String,
    pub height: usize,
    pub width: usize,
    pub rgb: Vec<u8>,
}
pub use anim::write_gif;
pub use labelled::{
    depth_bar, display_range, labelled_grid, labelled_grid_every, labelled_grid_layout, DepthBar,
    Layout,
};

use crate::config::PostProcessConfig;
use crate::data::batch::Batch;
use crate::data::labels::LabelSet;
use crate::metrics::depth::DepthConfig;
use crate::metrics::postprocess::panoptic_fusion;
use crate::model::depth_decoder::disp_to_depth;
use crate::model::task::HorizonOutputs;
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use tch::{Device, Kind, Tensor};

/// Inverse-depth colour map (dark = far, bright = near), a 3-segment ramp black -> purple ->
/// orange -> yellow in the style of magma. `depth` `[B, 1, H, W]` metres (0 = none, drawn black)
/// -> `[B, 3, H, W]` u8.
pub fn depth_colormap(depth: &Tensor, min_depth: f64) -> Tensor {
    let valid = depth.gt(0.0);
    let inv = (depth.clamp_min(min_depth).reciprocal() * min_depth).clamp(0.0, 1.0); // 1 at min_depth
    let rgb = ramp(&inv.sqrt()) * valid.to_kind(Kind::Float); // sqrt spreads the far range
    (rgb * 255.0).round().to_kind(Kind::Uint8)
}

/// Fixed-range log inverse-depth colour map of the labelled pictures and their colour bar
/// (bright = near, dark = far, the ramp of [`depth_colormap`]): the colour parameter is
/// `ln(far / d) / ln(far / near)`, 1 at `near`, 0 at `far` (depths outside clamp), so every decade
/// of depth gets the same share of the ramp and pictures with one range compare.
/// `depth` `[B, 1, H, W]` metres (0 = none, drawn black) -> `[B, 3, H, W]` u8.
pub fn depth_colormap_range(depth: &Tensor, near: f64, far: f64) -> Tensor {
    let d = depth.to_kind(Kind::Float);
    let valid = d.gt(0.0);
    let span = (far / near).ln().max(1e-9);
    let v = ((d.clamp(near, far).log() * -1.0 + far.ln()) / span).clamp(0.0, 1.0);
    let rgb = ramp(&v) * valid.to_kind(Kind::Float);
    (rgb * 255.0).round().to_kind(Kind::Uint8)
}

/// Palette lookup: `classes` `[B, H, W]` (ids of `labels`; other values black) -> `[B, 3, H, W]` u8.
pub fn semantic_colormap(classes: &Tensor, labels: LabelSet) -> Tensor {
    let mut pal: Vec<u8> = labels.classes().iter().flat_map(|c| c.color).collect();
    pal.extend([0, 0, 0]); // out-of-set -> black
    let n = labels.num_classes() as i64;
    let lut = Tensor::from_slice(&pal)
        .view([n + 1, 3])
        .to_device(classes.device());
    let c = classes.to_kind(Kind::Int64);
    let c = c.where_self(
        &c.ge(0).logical_and(&c.lt(n)),
        &Tensor::from(n).to_device(classes.device()),
    );
    let s = c.size();
    lut.index_select(0, &c.flatten(0, -1))
        .view([s[0], s[1], s[2], 3])
        .permute([0, 3, 1, 2])
}

/// `[3, H, W]` u8 tensor -> an RGB picture.
pub fn to_picture(tag: &str, img: &Tensor) -> Result<Picture> {
    let img = img.to_device(Device::Cpu).to_kind(Kind::Uint8);
    let (c, h, w) = img.size3().context("picture must be [3, H, W]")?;
    anyhow::ensure!(c == 3, "picture must have 3 channels");
    let hwc = img.permute([1, 2, 0]).contiguous();
    let mut rgb = vec![0u8; (h * w * 3) as usize];
    hwc.f_copy_data_u8(&mut rgb, (h * w * 3) as usize)?;
    Ok(Picture {
        tag: tag.into(),
        height: h as usize,
        width: w as usize,
        rgb,
    })
}

/// Colour ramp of `v` in [0, 1] (black -> purple -> orange -> yellow, magma-like); `v`
/// `[B, 1, H, W]` -> `[B, 3, H, W]` f32 in [0, 1].
fn ramp(v: &Tensor) -> Tensor {
    let knots = [
        [0.0, 0.0, 0.02],
        [0.45, 0.07, 0.5],
        [0.95, 0.45, 0.2],
        [0.99, 0.99, 0.6],
    ];
    let seg = (v * 3.0).clamp(0.0, 2.9999);
    let idx = seg.floor();
    let frac = &seg - &idx;
    let lut = Tensor::from_slice(&knots.concat().iter().map(|&x| x as f32).collect::<Vec<_>>())
        .view([4, 3])
        .to_device(v.device());
    let i = idx.to_kind(Kind::Int64).squeeze_dim(1); // [B, H, W]
    let s = i.size();
    let lo = lut
        .index_select(0, &i.flatten(0, -1))
        .view([s[0], s[1], s[2], 3]);
    let hi = lut
        .index_select(0, &(&i + 1).flatten(0, -1))
        .view([s[0], s[1], s[2], 3]);
    let f = frac.squeeze_dim(1).unsqueeze(-1);
    (&lo + (hi - &lo) * f).permute([0, 3, 1, 2])
}

/// Panoptic colour map: the class colour, shifted per instance for thing instances (a stable
/// tint from the instance number), darker segment boundaries, void black.
/// `panoptic` `[B, H, W]` class·1000+instance -> `[B, 3, H, W]` u8.
pub fn panoptic_colormap(panoptic: &Tensor, labels: LabelSet) -> Tensor {
    let p = panoptic.to_kind(Kind::Int64);
    let dev = p.device();
    let class = p.divide_scalar_mode(1000, "floor");
    let inst = p.remainder(1000);
    let base = semantic_colormap(&class, labels).to_kind(Kind::Float); // [B, 3, H, W]
    let thing_lut = Tensor::from_slice(
        &(0..=labels.num_classes() as u8)
            .map(|c| labels.is_thing(c))
            .collect::<Vec<bool>>(),
    )
    .to_device(dev);
    let n = labels.num_classes() as i64;
    let c = class.clamp(0, n); // out-of-set -> n (not a thing)
    let s = p.size();
    let thing = thing_lut
        .index_select(0, &c.flatten(0, -1))
        .view(s.as_slice())
        .logical_and(&inst.gt(0));
    // tint in [-48, 48] per channel, different primes per channel
    let primes = Tensor::from_slice(&[47i64, 89, 131])
        .view([1, 3, 1, 1])
        .to_device(dev);
    let tint = ((inst.unsqueeze(1) * primes).remainder(97) - 48).to_kind(Kind::Float)
        * thing.unsqueeze(1).to_kind(Kind::Float);
    let rgb = (base + tint).clamp(0.0, 255.0);
    // boundaries: a pixel whose right or lower neighbour has another id
    let (h, w) = (s[1], s[2]);
    let edge = Tensor::zeros(s.as_slice(), (Kind::Bool, dev));
    if w > 1 {
        let dx = p.narrow(2, 0, w - 1).ne_tensor(&p.narrow(2, 1, w - 1));
        let _ = edge.narrow(2, 0, w - 1).logical_or_(&dx);
    }
    if h > 1 {
        let dy = p.narrow(1, 0, h - 1).ne_tensor(&p.narrow(1, 1, h - 1));
        let _ = edge.narrow(1, 0, h - 1).logical_or_(&dy);
    }
    let shade = Tensor::ones(s.as_slice(), (Kind::Float, dev)) - edge.to_kind(Kind::Float) * 0.45;
    (rgb * shade.unsqueeze(1)).round().to_kind(Kind::Uint8)
}

/// TensorBoard pictures of a training batch: the [`labelled_grid`] of its first sample, the
/// un-jittered past frames on top, per horizon the target frame, the GT panoptic map (when the
/// dataset has panoptic labels), the post-processed panoptic forecast (Panoptic-DeepLab fusion
/// with `post`), the GT depth and the forecast depth (median-scaled to the GT when `depth` says
/// so, as the metrics score it); the colour bar spans `depth_range`.
pub fn training_pictures(
    batch: &Batch,
    out: &BTreeMap<i64, HorizonOutputs>,
    labels: LabelSet,
    depth_range: (f64, f64),
    post: &PostProcessConfig,
    depth: &DepthConfig,
) -> Result<Vec<Picture>> {
    let _g = tch::no_grad_guard();
    let clean = batch.clean().get(0); // [F, 3, H, W]
    let inputs: Vec<Tensor> = batch.input_frames.iter().map(|&i| clean.get(i)).collect();
    let cols: Vec<Column> = out
        .iter()
        .map(|(&d, o)| {
            let one = |t: &Tensor| t.get(0).unsqueeze(0);
            let panoptic = panoptic_fusion(
                &one(&o.semantic),
                &one(&o.center),
                &one(&o.offset),
                labels,
                post,
            )
            .panoptic
            .get(0);
            let pred = disp_to_depth(&one(&o.disp[0]), depth_range.0, depth_range.1)
                .1
                .get(0);
            // the GT panoptic of a target is class·1000 + instance already (data/targets.rs)
            let col = Column::new(d, panoptic, pred);
            match batch.targets.iter().position(|t| t.horizon == d) {
                Some(k) => col.with_gt(batch, k).median_scaled(depth),
                None => col,
            }
        })
        .collect();
    let grid = labelled_grid(&inputs, &cols, labels, depth_range);
    Ok(vec![to_picture("forecast/grid", &grid)?])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colormaps_have_the_right_shapes_and_extremes() {
        let d = Tensor::from_slice(&[0.0f32, 0.1, 1.0, 80.0]).view([1, 1, 2, 2]);
        let c = depth_colormap(&d, 0.1);
        assert_eq!(c.size(), vec![1, 3, 2, 2]);
        assert_eq!(c.kind(), Kind::Uint8);
        let px = |y: i64, x: i64| -> Vec<i64> {
            (0..3).map(|ch| c.int64_value(&[0, ch, y, x])).collect()
        };
        assert_eq!(px(0, 0), vec![0, 0, 0], "no depth is black");
        assert!(
            px(0, 1).iter().sum::<i64>() > px(1, 1).iter().sum::<i64>(),
            "near brighter than far"
        );
        let r = depth_colormap_range(&d, 1.0, 80.0);
        let sum = |x: i64| -> i64 { (0..3).map(|ch| r.int64_value(&[0, ch, x / 2, x % 2])).sum() };
        assert_eq!(sum(0), 0, "no depth is black");
        assert!(
            sum(1) == sum(2) && sum(2) > 600,
            "near the near end (clamped): the brightest"
        );
        assert!(sum(3) < 10, "the far end: almost black");
        let s = semantic_colormap(
            &Tensor::from_slice(&[0i64, 1, 99]).view([1, 1, 3]),
            LabelSet::Cityscapes19,
        );
        let road = LabelSet::Cityscapes19.classes()[0].color;
        assert_eq!(s.int64_value(&[0, 0, 0, 0]), road[0] as i64);
        assert_eq!(s.int64_value(&[0, 1, 0, 2]), 0);
        let p = to_picture("x", &s.get(0)).unwrap();
        assert_eq!((p.height, p.width, p.rgb.len()), (1, 3, 9));
        assert_eq!(p.rgb[0], road[0]);
    }

    #[test]
    fn panoptic_colours_tint_instances_and_mark_boundaries() {
        // 1 x 2 x 4: car 11001, car 11002 | road, road; second row void
        let p = Tensor::from_slice(&[11001i64, 11002, 0, 0, 32000, 32000, 32000, 32000])
            .view([1, 2, 4]);
        let c = panoptic_colormap(&p, LabelSet::Codeps14);
        assert_eq!(c.size(), vec![1, 3, 2, 4]);
        let px = |y: i64, x: i64| -> Vec<i64> {
            (0..3).map(|ch| c.int64_value(&[0, ch, y, x])).collect()
        };
        assert_ne!(
            px(0, 0),
            px(0, 1),
            "two instances of one class get different tints"
        );
        assert_eq!(px(1, 3), vec![0, 0, 0], "void is black");
        let road = LabelSet::Codeps14.classes()[0]
            .color
            .map(|v| v as i64)
            .to_vec();
        let shaded: Vec<i64> = road
            .iter()
            .map(|&v| (v as f64 * 0.55).round() as i64)
            .collect();
        assert_eq!(px(0, 3), shaded, "road above void lies on a boundary");
    }
}
