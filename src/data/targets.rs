//! Panoptic-DeepLab targets at feed resolution (docs/datasets.md; CoDEPS
//! `datasets/dataset.py get_offset_center`, Panoptic-DeepLab `target_transforms.py`).
//!
//! Input: a semantic map (trainIds of the label set, 255 = ignore) and an instance map (0 = no
//! instance — stuff, void or crowd — else a key unique to one thing segment). Output:
//! - centre heatmap: per instance a Gaussian (σ = 8, window 6σ+3) at the round-half-even of its
//!   mean pixel position, max-merged; peak exactly 1;
//! - offsets (dy, dx) = unrounded mean centre − pixel on instance pixels, 0 elsewhere;
//! - semantic weights: 0 on ignore, `small_weight` (3) on instances smaller than `small_area`,
//!   else 1; centre weights: 1 on labelled non-crowd pixels; offset weights: 1 on instance pixels
//!   (Panoptic-DeepLab's IGNORE_STUFF_IN_OFFSET);
//! - the panoptic map `class*1000 + n` with n = 1.. per frame in key order, crowd/stuff `class*1000`,
//!   void 32000 (docs/formats.md).
use anyhow::{bail, Result};
use std::collections::BTreeMap;

use super::labels::{LabelSet, IGNORE, LABEL_DIVISOR, VOID_PANOPTIC};

/// Parameters of the targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetParams {
    /// Gaussian σ in pixels; Panoptic-DeepLab 8
    pub sigma: f64,
    /// instances with fewer pixels get `small_weight`; 4096 · (feed area / native area)
    pub small_area: f64,
    /// Panoptic-DeepLab 3
    pub small_weight: f32,
}

/// Targets of one frame, all [H, W] row-major except `offset` [2, H, W] = (dy, dx).
#[derive(Debug, Clone, PartialEq)]
pub struct PanopticTargets {
    pub semantic: Vec<u8>,
    pub semantic_weight: Vec<f32>,
    pub center: Vec<f32>,
    pub center_weight: Vec<f32>,
    pub offset: Vec<f32>,
    pub offset_weight: Vec<f32>,
    pub panoptic: Vec<i32>,
}

#[derive(Default, Clone, Copy)]
struct Acc {
    n: u64,
    sy: f64,
    sx: f64,
    class: u8,
}

/// One instance: pixel count, unrounded centre (cy, cx), class, panoptic instance number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Instance {
    pub area: u64,
    pub center: (f64, f64),
    pub class: u8,
    pub number: i32,
}

/// Per pixel: 0, or 1 + the index of its instance among the frame's sorted instance keys
/// (thing pixels with a non-zero key only). Instances are contiguous, so a one-key memo makes
/// the lookups rare.
fn dense_index(semantic: &[u8], instance: &[u32], labels: LabelSet) -> (Vec<u32>, Vec<u32>) {
    let mut thing = [false; 256];
    for t in labels.thing_ids() {
        thing[t as usize] = true;
    }
    let mut keys: Vec<u32> = Vec::new();
    let mut last = 0u32;
    for (&key, &class) in instance.iter().zip(semantic) {
        if key != 0 && key != last && thing[class as usize] {
            if !keys.contains(&key) {
                keys.push(key);
            }
            last = key;
        }
    }
    keys.sort_unstable();
    let (mut last_key, mut last_idx) = (0u32, 0u32);
    let idx = instance
        .iter()
        .zip(semantic)
        .map(|(&key, &class)| {
            if key == 0 || !thing[class as usize] {
                0
            } else if key == last_key {
                last_idx
            } else {
                // every thing key was collected above
                last_idx = keys.binary_search(&key).map_or(0, |k| k as u32 + 1);
                last_key = key;
                last_idx
            }
        })
        .collect();
    (keys, idx)
}

/// Instances from a dense index (see `dense_index`), in key order.
fn gather(semantic: &[u8], idx: &[u32], n: usize, w: usize) -> Result<Vec<Instance>> {
    let mut acc = vec![Acc::default(); n];
    for (i, (&k, &class)) in idx.iter().zip(semantic).enumerate() {
        if k != 0 {
            let a = &mut acc[k as usize - 1];
            a.class = class;
            a.n += 1;
            a.sy += (i / w) as f64;
            a.sx += (i % w) as f64;
        }
    }
    let mut per_class = [0i32; 256];
    let mut out = Vec::with_capacity(n);
    for a in acc {
        let number = &mut per_class[a.class as usize];
        *number += 1;
        if *number >= LABEL_DIVISOR {
            bail!(
                "more than {} instances of class {} in one frame",
                LABEL_DIVISOR - 1,
                a.class
            );
        }
        let center = (a.sy / a.n as f64, a.sx / a.n as f64);
        out.push(Instance {
            area: a.n,
            center,
            class: a.class,
            number: *number,
        });
    }
    Ok(out)
}

/// Instances of a frame in key order. Errors if one class has more than 999 instances.
pub fn instances(
    semantic: &[u8],
    instance: &[u32],
    w: usize,
    labels: LabelSet,
) -> Result<BTreeMap<u32, Instance>> {
    let (keys, idx) = dense_index(semantic, instance, labels);
    let inst = gather(semantic, &idx, keys.len(), w)?;
    Ok(keys.into_iter().zip(inst).collect())
}

/// Panoptic ids of a frame whose maps are `w` wide: class·1000 + instance number for thing
/// instances, class·1000 for stuff and crowd, void 32000 for ignored pixels. What the metrics
/// score; the same rule as [`panoptic_targets`]' `panoptic` (used for native-size GT).
pub fn panoptic_ids(
    semantic: &[u8],
    instance: &[u32],
    w: usize,
    labels: LabelSet,
) -> Result<Vec<i32>> {
    if semantic.len() != instance.len() {
        bail!(
            "panoptic ids: {} semantic but {} instance pixels",
            semantic.len(),
            instance.len()
        );
    }
    let (keys, idx) = dense_index(semantic, instance, labels);
    let inst = gather(semantic, &idx, keys.len(), w)?;
    Ok(ids_of(semantic, &idx, &inst, labels))
}

fn ids_of(semantic: &[u8], idx: &[u32], inst: &[Instance], labels: LabelSet) -> Vec<i32> {
    semantic
        .iter()
        .zip(idx)
        .map(|(&class, &k)| {
            if class == IGNORE || class as usize >= labels.num_classes() {
                VOID_PANOPTIC
            } else if k != 0 {
                class as i32 * LABEL_DIVISOR + inst[k as usize - 1].number
            } else {
                class as i32 * LABEL_DIVISOR
            }
        })
        .collect()
}

/// 1-D Gaussian of the (6σ+3)-wide window, centre index 3σ+1 (value 1 there).
fn gaussian_1d(sigma: f64) -> (Vec<f32>, i64) {
    let half = (3.0 * sigma + 1.0).round() as i64;
    let g = (-half..=half)
        .map(|d| (-((d * d) as f64) / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    (g, half)
}

/// All targets of one frame; `semantic`/`instance` are [h, w].
pub fn panoptic_targets(
    semantic: &[u8],
    instance: &[u32],
    h: usize,
    w: usize,
    labels: LabelSet,
    p: &TargetParams,
) -> Result<PanopticTargets> {
    if semantic.len() != h * w || instance.len() != h * w {
        bail!(
            "target maps: expected {h}x{w} pixels, got {} semantic / {} instance",
            semantic.len(),
            instance.len()
        );
    }
    let (keys, idx) = dense_index(semantic, instance, labels);
    let inst = gather(semantic, &idx, keys.len(), w)?;
    let mut t = PanopticTargets {
        semantic: semantic.to_vec(),
        semantic_weight: vec![1.0; h * w],
        center: vec![0.0; h * w],
        center_weight: vec![0.0; h * w],
        offset: vec![0.0; 2 * h * w],
        offset_weight: vec![0.0; h * w],
        panoptic: ids_of(semantic, &idx, &inst, labels),
    };
    let (offset_y, offset_x) = t.offset.split_at_mut(h * w);
    for i in 0..h * w {
        let class = semantic[i];
        if class == IGNORE || class as usize >= labels.num_classes() {
            t.semantic[i] = IGNORE;
            t.semantic_weight[i] = 0.0;
            continue;
        }
        if idx[i] != 0 {
            let o = &inst[idx[i] as usize - 1];
            let (cy, cx) = o.center;
            offset_y[i] = (cy - (i / w) as f64) as f32;
            offset_x[i] = (cx - (i % w) as f64) as f32;
            t.offset_weight[i] = 1.0;
            t.center_weight[i] = 1.0;
            if (o.area as f64) < p.small_area {
                t.semantic_weight[i] = p.small_weight;
            }
        } else {
            // stuff, or a thing pixel without an instance (crowd): no centre supervision
            t.center_weight[i] = if labels.is_thing(class) { 0.0 } else { 1.0 };
        }
    }
    let (g, half) = gaussian_1d(p.sigma);
    for o in &inst {
        let (y, x) = (
            o.center.0.round_ties_even() as i64,
            o.center.1.round_ties_even() as i64,
        );
        if y < 0 || x < 0 || y >= h as i64 || x >= w as i64 {
            continue;
        }
        let (y0, y1) = ((y - half).max(0), (y + half).min(h as i64 - 1));
        let (x0, x1) = ((x - half).max(0), (x + half).min(w as i64 - 1));
        for yy in y0..=y1 {
            let gy = g[(yy - y + half) as usize];
            let row = &mut t.center[yy as usize * w..(yy as usize + 1) * w];
            for xx in x0..=x1 {
                let v = gy * g[(xx - x + half) as usize];
                let c = &mut row[xx as usize];
                if v > *c {
                    *c = v;
                }
            }
        }
    }
    Ok(t)
}

/// Small-instance area at feed resolution: `area_native` (4096) scaled by the resize ratio.
pub fn small_area(area_native: f64, native: (usize, usize), feed: (usize, usize)) -> f64 {
    area_native * (feed.0 as f64 / native.0 as f64) * (feed.1 as f64 / native.1 as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: TargetParams = TargetParams {
        sigma: 8.0,
        small_area: 20.0,
        small_weight: 3.0,
    };

    /// 40×100 frame: road everywhere, a car (class 11 in codeps14) block, a person block, a crowd
    /// car strip and an ignore strip.
    fn scene() -> (Vec<u8>, Vec<u32>, usize, usize) {
        let (h, w) = (40, 100);
        let mut sem = vec![0u8; h * w];
        let mut ins = vec![0u32; h * w];
        for y in 10..20 {
            for x in 5..16 {
                sem[y * w + x] = 11;
                ins[y * w + x] = 26001;
            }
        }
        for y in 30..33 {
            for x in 80..83 {
                sem[y * w + x] = 9;
                ins[y * w + x] = 24005;
            }
        }
        for x in 85..95 {
            sem[5 * w + x] = 11; // crowd: thing without instance
        }
        for x in 0..100 {
            sem[39 * w + x] = IGNORE;
        }
        (sem, ins, h, w)
    }

    #[test]
    fn heatmap_peaks_at_instance_centres_and_offsets_point_there() {
        let (sem, ins, h, w) = scene();
        let t = panoptic_targets(&sem, &ins, h, w, LabelSet::Codeps14, &P).unwrap();
        // car: rows 10..20 → cy 14.5 → 14 (half to even), cols 5..16 → cx 10
        assert_eq!(t.center[14 * w + 10], 1.0);
        assert_eq!(t.center[31 * w + 81], 1.0);
        let peaks = t.center.iter().filter(|v| **v == 1.0).count();
        assert_eq!(peaks, 2);
        // Gaussian value one pixel right of the car peak: exp(-1/128)
        assert!((t.center[14 * w + 11] - (-1.0f32 / 128.0).exp()).abs() < 1e-6);
        // window is 51 wide: 25 px away still > 0, 26 px away 0 (the person is > 25 px away)
        assert!(t.center[14 * w + 35] > 0.0 && t.center[14 * w + 36] == 0.0);
        for y in 10..20 {
            for x in 5..16 {
                let (dy, dx) = (t.offset[y * w + x], t.offset[h * w + y * w + x]);
                assert!(
                    ((y as f32 + dy) - 14.5).abs() < 1e-5 && ((x as f32 + dx) - 10.0).abs() < 1e-5
                );
                assert_eq!(t.offset_weight[y * w + x], 1.0);
            }
        }
        // stuff, crowd and ignore: zero offsets
        for i in [0, 5 * w + 90, 39 * w + 3] {
            assert_eq!(
                (t.offset[i], t.offset[h * w + i], t.offset_weight[i]),
                (0.0, 0.0, 0.0)
            );
        }
    }

    #[test]
    fn weights_panoptic_and_ignore() {
        let (sem, ins, h, w) = scene();
        let t = panoptic_targets(&sem, &ins, h, w, LabelSet::Codeps14, &P).unwrap();
        assert_eq!(t.semantic_weight[39 * w], 0.0);
        assert_eq!(t.semantic[39 * w], IGNORE);
        assert_eq!(t.semantic_weight[31 * w + 81], 3.0); // person: 9 px < 20
        assert_eq!(t.semantic_weight[12 * w + 8], 1.0); // car: 110 px
        assert_eq!(t.semantic_weight[0], 1.0);
        assert_eq!(
            (
                t.center_weight[0],
                t.center_weight[5 * w + 90],
                t.center_weight[39 * w]
            ),
            (1.0, 0.0, 0.0)
        );
        assert_eq!(t.panoptic[12 * w + 8], 11_001);
        assert_eq!(t.panoptic[31 * w + 81], 9_001);
        assert_eq!(t.panoptic[5 * w + 90], 11_000);
        assert_eq!(t.panoptic[0], 0);
        assert_eq!(t.panoptic[39 * w], VOID_PANOPTIC);
    }

    #[test]
    fn instance_keys_on_stuff_are_ignored_and_sizes_checked() {
        let (h, w) = (4, 4);
        let sem = vec![2u8; h * w];
        let ins = vec![7u32; h * w];
        let t = panoptic_targets(&sem, &ins, h, w, LabelSet::Codeps14, &P).unwrap();
        assert!(t.center.iter().all(|v| *v == 0.0));
        assert!(t.panoptic.iter().all(|v| *v == 2000));
        assert!(panoptic_targets(&sem, &ins[..3], h, w, LabelSet::Codeps14, &P).is_err());
        assert!(
            (small_area(4096.0, (376, 1408), (192, 704)) - 4096.0 * 192.0 / 376.0 * 0.5).abs()
                < 1e-9
        );
    }
}
