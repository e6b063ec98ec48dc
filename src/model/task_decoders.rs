//! The task-specific decoders of the paper (§III-C) side by side on one set of five features:
//! the CoDEPS / Monodepth2 depth decoder (`depth_head`) and the panoptic decoder
//! (`semantic_head`, `instance_head`), with CoDEPS's module names (robot-learning-freiburg/CoDEPS
//! @ 555c306 `codeps/online_adap.py`), so that `tools/convert_weights.py codeps --only decoders`
//! fills them unchanged. Used by PDCast, CoDEPS(+) and the Oracle; [Depth + PS](+) puts the two
//! decoders on separate trunks instead.
use crate::model::config::ModelConfig;
use crate::model::depth_decoder::DepthDecoder;
use crate::model::panoptic_decoder::PanopticDecoder;
use crate::model::task::HorizonOutputs;
use std::collections::BTreeMap;
use tch::nn;
use tch::Tensor;

/// Features of several horizons stacked on the batch dimension, horizon-major: rows
/// `j·B..(j+1)·B` of every map belong to `horizons[j]`. Decoding them in one call is faster than
/// one call per horizon and makes training-mode BatchNorm normalise over all horizons together,
/// as its running statistics (used at evaluation) are blended over them.
#[derive(Debug)]
pub struct Stacked {
    pub horizons: Vec<i64>,
    /// five decoder inputs `[K·B, C_i, H_i, W_i]`
    pub maps: Vec<Tensor>,
}

impl Stacked {
    /// Stacks per-horizon maps (all horizons with the same number of maps and shapes).
    pub fn from_map(per_horizon: BTreeMap<i64, Vec<Tensor>>) -> Self {
        let horizons: Vec<i64> = per_horizon.keys().copied().collect();
        let lists: Vec<Vec<Tensor>> = per_horizon.into_values().collect();
        let n = lists.first().map_or(0, Vec::len);
        let maps = (0..n)
            .map(|i| {
                let parts: Vec<&Tensor> = lists.iter().map(|l| &l[i]).collect();
                if parts.len() == 1 {
                    parts[0].shallow_clone()
                } else {
                    Tensor::cat(&parts, 0)
                }
            })
            .collect();
        Self { horizons, maps }
    }
}

/// Features read from the frames themselves: for every Δ of `horizons` (each <= 0) the
/// features of frame t+Δ, to be decoded like a forecast. The callers pick which Δ: the reading
/// terms Δ < 0 (docs/config.md, "Reading terms") and, under `forecast.current_frame: encoder`,
/// Δ = 0.
///
/// # Shapes
/// `per_frame`: per map `[B, T, C, H, W]`, frame T−1 = t -> Δ -> per map `[B, C, H, W]`
/// (−Δ < T; `ForecastTask::new` checks it against the model's k)
pub fn frame_readings(per_frame: &[Tensor], horizons: &[i64]) -> BTreeMap<i64, Vec<Tensor>> {
    horizons
        .iter()
        .map(|&h| {
            debug_assert!(h <= 0, "a reading of frame t{h:+}");
            let maps = per_frame
                .iter()
                .map(|f| f.select(1, f.size()[1] - 1 + h))
                .collect();
            (h, maps)
        })
        .collect()
}

/// The reading terms of `horizons`: its Δ < 0.
pub fn reading_terms(horizons: &[i64]) -> Vec<i64> {
    horizons.iter().copied().filter(|&h| h < 0).collect()
}

/// Splits stacked outputs back into one entry per horizon (views, no copies).
pub fn split_outputs(o: HorizonOutputs, horizons: &[i64]) -> BTreeMap<i64, HorizonOutputs> {
    let k = horizons.len() as i64;
    let split = |t: &Tensor| t.chunk(k, 0);
    let disp: Vec<Vec<Tensor>> = o.disp.iter().map(split).collect();
    let (sem, cen, off) = (split(&o.semantic), split(&o.center), split(&o.offset));
    horizons
        .iter()
        .enumerate()
        .map(|(j, &d)| {
            let out = HorizonOutputs {
                disp: disp.iter().map(|s| s[j].shallow_clone()).collect(),
                semantic: sem[j].shallow_clone(),
                center: cen[j].shallow_clone(),
                offset: off[j].shallow_clone(),
            };
            (d, out)
        })
        .collect()
}

/// `depth_head` + `semantic_head` + `instance_head`.
#[derive(Debug)]
pub struct TaskDecoders {
    depth_head: DepthDecoder,
    panoptic: PanopticDecoder,
}

impl TaskDecoders {
    /// `enc`: widths of the five input maps (strides 2..32); `num_classes` from the label set.
    pub fn new(p: &nn::Path, enc: &[i64; 5], cfg: &ModelConfig, num_classes: i64) -> Self {
        let mut pcfg = cfg.panoptic_decoder.clone();
        pcfg.num_classes = num_classes;
        Self {
            depth_head: DepthDecoder::new(p / "depth_head", enc, &cfg.depth_decoder),
            panoptic: PanopticDecoder::new(p.clone(), enc, &pcfg),
        }
    }

    /// (min, max) depth of the depth decoder's disparity conversion.
    pub fn depth_range(&self) -> (f64, f64) {
        let c = self.depth_head.config();
        (c.min_depth, c.max_depth)
    }

    /// # Shapes
    /// five maps at strides 2..32 of an `[B, 3, H, W]` image -> disparities `[B, 1, H/2^s, W/2^s]`,
    /// semantic `[B, C, H, W]`, center `[B, 1, H, W]`, offset `[B, 2, H, W]`
    pub fn forward_t(&self, feats: &[Tensor], train: bool) -> HorizonOutputs {
        self.decode(feats, train)
    }

    /// Every horizon in one decoder call ([`Stacked`]), split back per horizon.
    pub fn forward_stacked(&self, x: &Stacked, train: bool) -> BTreeMap<i64, HorizonOutputs> {
        split_outputs(self.decode(&x.maps, train), &x.horizons)
    }

    fn decode(&self, feats: &[Tensor], train: bool) -> HorizonOutputs {
        let depth = self.depth_head.forward_t(feats, train);
        let pan = self.panoptic.forward_t(feats, train);
        HorizonOutputs {
            disp: depth.disp.into(),
            semantic: pan.semantic,
            center: pan.center,
            offset: pan.offset,
        }
    }
}
