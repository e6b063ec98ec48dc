//! Panoptic quality (PQ, SQ, RQ) with panopticapi semantics on `class*1000 + instance` maps.
//!
//! Source: cocodataset/panopticapi `panopticapi/evaluation.py` (`pq_compute_single_core`,
//! `PQStat.pq_average`); cityscapesScripts `evalPanopticSemanticLabeling.py` is the same
//! algorithm (decisions: docs/metrics.md, "PQ (panopticapi variant)").
//!
//! Per image: a segment is the set of pixels sharing one id. Ids whose class is not in the label
//! set are void ([`VOID_PANOPTIC`]). A GT id `c*1000` of a thing class `c` is that class's crowd
//! region. A (GT, prediction) pair of the same class is a TP when
//! `|G∩P| / (|G| + |P| − |G∩P| − |P∩void|) > 0.5`; crowd GT is never matched and never an FN; an
//! unmatched prediction is an FP unless `(|P∩void| + |P∩crowd_c|) / |P| > 0.5`. ΣIoU, TP, FP, FN
//! accumulate per class over the dataset ([`PqStats`]); [`PqStats::compute`] averages over the
//! classes with TP+FP+FN > 0, for all classes, things and stuff.
//!
//! The pixel work is one `unique` over a packed (image, gt, pred, level) key ([`pair_counts`]);
//! the matching then runs over segment pairs, never over pixels.
use crate::data::labels::{LabelSet, LABEL_DIVISOR, VOID_PANOPTIC};
use anyhow::{ensure, Context, Result};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use tch::{Kind, Tensor};

/// Bits of one id in the packed pair key (ids are < 2^16 after [`canonical_ids`]).
const ID_BITS: i64 = 16;
/// Bits of the depth-error level in the packed key (levels 0..=3 for three thresholds).
const LEVEL_BITS: i64 = 3;

/// Map every id whose class is outside `0..num_classes` (or negative) to [`VOID_PANOPTIC`].
/// `pan` any integer tensor -> same shape, i64.
pub fn canonical_ids(pan: &Tensor, num_classes: i64) -> Tensor {
    let p = pan.to_kind(Kind::Int64);
    let ok = p
        .ge(0)
        .logical_and(&p.lt(num_classes * LABEL_DIVISOR as i64));
    p.where_scalarother(&ok, VOID_PANOPTIC as i64)
}

/// Distinct values of `x` (ids in `0..2^16`) ascending, and `x` with each value replaced by its
/// index among them.
fn compact(x: &Tensor) -> (Vec<i64>, Tensor) {
    let present = x
        .flatten(0, -1)
        .bincount(None::<Tensor>, 1 << ID_BITS)
        .gt(0);
    let vals = Vec::<i64>::try_from(&present.nonzero().squeeze_dim(1).to_device(tch::Device::Cpu))
        .unwrap_or_default();
    let lut = present.cumsum(0, Kind::Int64) - 1;
    let idx = lut.index_select(0, &x.flatten(0, -1)).view_as(x);
    (vals, idx)
}

/// Pixel counts of one image per (gt id, pred id, level), in ascending key order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PairCounts {
    pub entries: Vec<(i64, i64, u8, u64)>,
}

/// Joint histogram of (gt id, pred id, level) per image of a batch.
///
/// # Shapes
/// `gt`, `pred` `[B, H, W]` (or `[H, W]`) integer panoptic maps; `level` the same shape with
/// values in `0..8` (None = all 0). Returns B [`PairCounts`].
pub fn pair_counts(
    gt: &Tensor,
    pred: &Tensor,
    level: Option<&Tensor>,
    labels: LabelSet,
) -> Result<Vec<PairCounts>> {
    pair_counts_with(gt, pred, level, labels, 1 << 25)
}

/// [`pair_counts`] with a dense histogram of at most `max_bins` bins, else a sort-based unique.
fn pair_counts_with(
    gt: &Tensor,
    pred: &Tensor,
    level: Option<&Tensor>,
    labels: LabelSet,
    max_bins: i64,
) -> Result<Vec<PairCounts>> {
    ensure!(
        gt.size() == pred.size(),
        "panoptic maps differ in shape: gt {:?} vs prediction {:?}",
        gt.size(),
        pred.size()
    );
    let (gt, pred) = if gt.dim() == 2 {
        (gt.unsqueeze(0), pred.unsqueeze(0))
    } else {
        (gt.shallow_clone(), pred.shallow_clone())
    };
    ensure!(
        gt.dim() == 3 && gt.numel() > 0,
        "panoptic maps must be non-empty [B, H, W], got {:?}",
        gt.size()
    );
    let b = gt.size()[0];
    let n = labels.num_classes() as i64;
    let g = canonical_ids(&gt, n);
    let p = canonical_ids(&pred, n).to_device(g.device());
    let lvl = match level {
        Some(l) => {
            ensure!(
                l.numel() == g.numel(),
                "depth level map has {} pixels, panoptic map {}",
                l.numel(),
                g.numel()
            );
            l.to_kind(Kind::Int64)
                .to_device(g.device())
                .view_as(&g)
                .clamp(0, (1 << LEVEL_BITS) - 1)
        }
        None => g.zeros_like(),
    };
    let nl = lvl.max().int64_value(&[]) + 1;
    // compact ids: the distinct values present in the batch, ascending
    let (gv, gi) = compact(&g);
    let (pv, pi) = compact(&p);
    let (ng, np) = (gv.len() as i64, pv.len() as i64);
    let mut out = vec![PairCounts::default(); b as usize];
    let img = Tensor::arange(b, (Kind::Int64, g.device())).view([b, 1, 1]);
    let bins = b * ng * np * nl;
    if bins <= max_bins {
        // joint histogram by bincount (linear time): key = ((img·ng + g)·np + p)·nl + level
        let key = (((img * ng + gi) * np + pi) * nl + lvl).flatten(0, -1);
        let counts = key.bincount(None::<Tensor>, bins);
        let nz = counts.nonzero().squeeze_dim(1);
        let c = counts.index_select(0, &nz);
        let nz = Vec::<i64>::try_from(&nz.to_device(tch::Device::Cpu))
            .context("reading segment pairs")?;
        let c = Vec::<i64>::try_from(&c.to_device(tch::Device::Cpu))
            .context("reading segment pair counts")?;
        for (k, c) in nz.into_iter().zip(c) {
            let (l, r) = (k % nl, k / nl);
            let (pj, r) = (r % np, r / np);
            let (gj, bi) = (r % ng, r / ng);
            out[bi as usize]
                .entries
                .push((gv[gj as usize], pv[pj as usize], l as u8, c as u64));
        }
        return Ok(out);
    }
    // many distinct ids: sort-based unique of the packed key
    let key = ((img * (1i64 << ID_BITS) + g) * (1i64 << ID_BITS) + p) * (1i64 << LEVEL_BITS) + lvl;
    let (vals, _, counts) = key.flatten(0, -1).internal_unique2(true, false, true);
    let vals =
        Vec::<i64>::try_from(&vals.to_device(tch::Device::Cpu)).context("reading segment pairs")?;
    let counts = Vec::<i64>::try_from(&counts.to_device(tch::Device::Cpu))
        .context("reading segment pair counts")?;
    let id_mask = (1i64 << ID_BITS) - 1;
    for (k, c) in vals.into_iter().zip(counts) {
        let l = (k & ((1 << LEVEL_BITS) - 1)) as u8;
        let rest = k >> LEVEL_BITS;
        let (pj, gj, bi) = (
            rest & id_mask,
            (rest >> ID_BITS) & id_mask,
            rest >> (2 * ID_BITS),
        );
        out[bi as usize].entries.push((gj, pj, l, c as u64));
    }
    Ok(out)
}

/// Per-class sufficient statistics of PQ: ΣIoU, TP, FP, FN.
#[derive(Debug, Clone, PartialEq)]
pub struct PqStats {
    pub labels: LabelSet,
    pub iou: Vec<f64>,
    pub tp: Vec<u64>,
    pub fp: Vec<u64>,
    pub fn_: Vec<u64>,
}

/// PQ, SQ, RQ (fractions in [0, 1]) of one class.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassPq {
    pub class: usize,
    pub name: &'static str,
    pub thing: bool,
    pub pq: f64,
    pub sq: f64,
    pub rq: f64,
    pub iou_sum: f64,
    pub tp: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
}

/// Means over the counted classes of a group; `n` = number of counted classes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct PqSummary {
    pub pq: f64,
    pub sq: f64,
    pub rq: f64,
    pub n: usize,
}

/// The result of [`PqStats::compute`]: all / things / stuff and the counted classes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PqResult {
    pub all: PqSummary,
    pub things: PqSummary,
    pub stuff: PqSummary,
    pub per_class: Vec<ClassPq>,
}

impl PqStats {
    pub fn new(labels: LabelSet) -> Self {
        let n = labels.num_classes();
        Self {
            labels,
            iou: vec![0.0; n],
            tp: vec![0; n],
            fp: vec![0; n],
            fn_: vec![0; n],
        }
    }

    /// Accumulate the statistics of a batch: `gt`, `pred` `[B, H, W]` or `[H, W]`.
    pub fn update(&mut self, gt: &Tensor, pred: &Tensor) -> Result<()> {
        for img in pair_counts(gt, pred, None, self.labels)? {
            self.add_image(&img, None);
        }
        Ok(())
    }

    /// Sum another accumulator into this one (same label set).
    pub fn merge(&mut self, o: &PqStats) {
        for c in 0..self.iou.len() {
            self.iou[c] += o.iou[c];
            self.tp[c] += o.tp[c];
            self.fp[c] += o.fp[c];
            self.fn_[c] += o.fn_[c];
        }
    }

    /// Match the segments of one image. With `mask_above = Some(i)`, the predicted pixels of level
    /// > i are void (PDC-Q's bad-depth pixels); None ignores the levels.
    pub fn add_image(&mut self, img: &PairCounts, mask_above: Option<u8>) {
        let void = VOID_PANOPTIC as i64;
        let div = LABEL_DIVISOR as i64;
        let mut inter: BTreeMap<(i64, i64), u64> = BTreeMap::new();
        let mut gt_area: BTreeMap<i64, u64> = BTreeMap::new();
        let mut pred_area: BTreeMap<i64, u64> = BTreeMap::new();
        for &(g, p, l, c) in &img.entries {
            let p = if mask_above.is_some_and(|i| l > i) {
                void
            } else {
                p
            };
            *inter.entry((g, p)).or_default() += c;
            *gt_area.entry(g).or_default() += c;
            *pred_area.entry(p).or_default() += c;
        }
        let labels = self.labels;
        let is_crowd = |g: i64| g % div == 0 && labels.is_thing((g / div) as u8);
        let on_void = |p: i64| inter.get(&(void, p)).copied().unwrap_or(0);
        let (mut gt_hit, mut pred_hit) = (BTreeSet::new(), BTreeSet::new());
        for (&(g, p), &c) in &inter {
            if g == void || p == void || g / div != p / div || is_crowd(g) {
                continue;
            }
            let union = pred_area[&p] + gt_area[&g] - c - on_void(p);
            let iou = c as f64 / union as f64;
            if iou > 0.5 {
                let k = (g / div) as usize;
                self.tp[k] += 1;
                self.iou[k] += iou;
                gt_hit.insert(g);
                pred_hit.insert(p);
            }
        }
        for &g in gt_area.keys() {
            if g != void && !is_crowd(g) && !gt_hit.contains(&g) {
                self.fn_[(g / div) as usize] += 1;
            }
        }
        for (&p, &area) in &pred_area {
            if p == void || pred_hit.contains(&p) {
                continue;
            }
            let class = p / div;
            let crowd = if labels.is_thing(class as u8) {
                inter.get(&(class * div, p)).copied().unwrap_or(0)
            } else {
                0
            };
            if (on_void(p) + crowd) as f64 / area as f64 > 0.5 {
                continue;
            }
            self.fp[class as usize] += 1;
        }
    }

    /// PQ_c = ΣIoU/(TP+½FP+½FN), SQ_c = ΣIoU/TP (0 without TP), RQ_c = TP/(TP+½FP+½FN); means
    /// over classes with TP+FP+FN > 0 (panopticapi `pq_average`).
    pub fn compute(&self) -> PqResult {
        let classes = self.labels.classes();
        let per_class: Vec<ClassPq> = (0..classes.len())
            .filter(|&c| self.tp[c] + self.fp[c] + self.fn_[c] > 0)
            .map(|c| {
                let denom = self.tp[c] as f64 + 0.5 * self.fp[c] as f64 + 0.5 * self.fn_[c] as f64;
                let sq = if self.tp[c] > 0 {
                    self.iou[c] / self.tp[c] as f64
                } else {
                    0.0
                };
                let rq = self.tp[c] as f64 / denom;
                ClassPq {
                    class: c,
                    name: classes[c].name,
                    thing: classes[c].thing,
                    pq: self.iou[c] / denom,
                    sq,
                    rq,
                    iou_sum: self.iou[c],
                    tp: self.tp[c],
                    fp: self.fp[c],
                    fn_: self.fn_[c],
                }
            })
            .collect();
        let mean = |keep: &dyn Fn(&ClassPq) -> bool| {
            let sel: Vec<&ClassPq> = per_class.iter().filter(|c| keep(c)).collect();
            let n = sel.len();
            if n == 0 {
                return PqSummary::default();
            }
            let avg =
                |f: &dyn Fn(&ClassPq) -> f64| sel.iter().map(|c| f(c)).sum::<f64>() / n as f64;
            PqSummary {
                pq: avg(&|c| c.pq),
                sq: avg(&|c| c.sq),
                rq: avg(&|c| c.rq),
                n,
            }
        };
        PqResult {
            all: mean(&|_| true),
            things: mean(&|c| c.thing),
            stuff: mean(&|c| !c.thing),
            per_class,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// codeps14: road 0, building 2 (stuff), car 11, person 9 (things).
    fn map(rows: &[&[i64]]) -> Tensor {
        let h = rows.len() as i64;
        let w = rows[0].len() as i64;
        Tensor::from_slice(&rows.concat()).view([h, w])
    }

    fn stats(gt: &Tensor, pred: &Tensor) -> PqStats {
        let mut s = PqStats::new(LabelSet::Codeps14);
        s.update(gt, pred).unwrap();
        s
    }

    #[test]
    fn known_tp_fp_fn_counts_and_iou() {
        // GT: road left half, car 11001 (4 px) right top, car 11002 (2 px) right bottom
        let gt = map(&[
            &[0, 0, 11001, 11001],
            &[0, 0, 11001, 11001],
            &[0, 0, 11002, 11002],
        ]);
        // pred: road exact; car A covers 11001 minus 1 px (3/4 -> TP); car 11002 missed as
        // building (stuff 2000: an FP of building, an FN of car)
        let pred = map(&[
            &[0, 0, 11001, 11001],
            &[0, 0, 0, 11001],
            &[0, 0, 2000, 2000],
        ]);
        let s = stats(&gt, &pred);
        assert_eq!((s.tp[0], s.fp[0], s.fn_[0]), (1, 0, 0));
        assert!(
            (s.iou[0] - 6.0 / 7.0).abs() < 1e-12,
            "road iou {}",
            s.iou[0]
        );
        assert_eq!((s.tp[11], s.fp[11], s.fn_[11]), (1, 0, 1));
        assert!((s.iou[11] - 0.75).abs() < 1e-12);
        assert_eq!((s.tp[2], s.fp[2], s.fn_[2]), (0, 1, 0));
        let r = s.compute();
        assert_eq!(r.all.n, 3);
        let pq_car = 0.75 / (1.0 + 0.5);
        let pq_road = 6.0 / 7.0;
        assert!((r.all.pq - (pq_car + pq_road + 0.0) / 3.0).abs() < 1e-12);
        assert!((r.things.pq - pq_car).abs() < 1e-12 && r.things.n == 1);
        assert!((r.stuff.pq - pq_road / 2.0).abs() < 1e-12 && r.stuff.n == 2);
        assert!((r.things.rq - 1.0 / 1.5).abs() < 1e-12 && (r.things.sq - 0.75).abs() < 1e-12);
    }

    #[test]
    fn void_is_left_out_of_the_union_and_exempts_fps() {
        // GT: car 11001 on 2 px, void (32000 and an unknown class 19005) on 4 px
        let gt = map(&[&[11001, 11001, 32000, 32000], &[0, 0, 19005, 32000]]);
        // pred car covers the 2 GT px + 2 void px: IoU = 2 / (4 + 2 - 2 - 2) = 1
        let pred = map(&[&[11001, 11001, 11001, 11001], &[0, 0, 9001, 9001]]);
        let s = stats(&gt, &pred);
        assert_eq!(s.tp[11], 1);
        assert!((s.iou[11] - 1.0).abs() < 1e-12);
        // person 9001 lies fully on void: not an FP
        assert_eq!((s.fp[9], s.fn_[9]), (0, 0));
        assert_eq!(s.compute().all.n, 2);
        // a prediction id of a class outside the set is void too: nothing counted for it
        let s = stats(&gt, &map(&[&[11001, 11001, 0, 0], &[0, 0, 25001, 25001]]));
        assert_eq!(s.fp.iter().sum::<u64>(), 0, "{:?}", s.fp);
        assert_eq!(
            (s.tp[0], s.tp[11]),
            (1, 1),
            "road half on void still matches"
        );
    }

    #[test]
    fn crowd_is_never_matched_never_fn_and_exempts_same_class_fps() {
        // GT: a car crowd region 11000 on 3 px, person 9001 on 1 px
        let gt = map(&[&[11000, 11000, 11000, 9001]]);
        // pred: car 11001 on the crowd (not a TP, and > 50 % on same-class crowd: not an FP)
        let s = stats(&gt, &map(&[&[11001, 11001, 11001, 9001]]));
        assert_eq!((s.tp[11], s.fp[11], s.fn_[11]), (0, 0, 0));
        assert_eq!(s.tp[9], 1);
        // pred person on the car crowd: a different class, so an FP; the GT person is an FN
        let s = stats(&gt, &map(&[&[9002, 9002, 9002, 0]]));
        assert_eq!((s.fp[9], s.fn_[9], s.fn_[11]), (1, 1, 0));
        // stuff id c*1000 is a normal segment, not a crowd: an unmatched road is an FN
        let s = stats(&map(&[&[0, 0]]), &map(&[&[2000, 2000]]));
        assert_eq!((s.fn_[0], s.fp[2]), (1, 1));
    }

    #[test]
    fn dense_histogram_and_sort_based_unique_agree() {
        let gt = Tensor::randint(6, [3, 9, 11], (Kind::Int64, tch::Device::Cpu)) * 1000
            + Tensor::randint(3, [3, 9, 11], (Kind::Int64, tch::Device::Cpu))
            + 9000;
        let pred = gt.roll([1], [2]);
        let lvl = Tensor::randint(4, [3, 9, 11], (Kind::Int64, tch::Device::Cpu));
        let sort = |v: Vec<PairCounts>| {
            v.into_iter()
                .map(|mut p| {
                    p.entries.sort();
                    p
                })
                .collect::<Vec<_>>()
        };
        let a =
            sort(pair_counts_with(&gt, &pred, Some(&lvl), LabelSet::Codeps14, 1 << 25).unwrap());
        let b = sort(pair_counts_with(&gt, &pred, Some(&lvl), LabelSet::Codeps14, 0).unwrap());
        assert_eq!(a, b);
        assert_eq!(a[1].entries.iter().map(|e| e.3).sum::<u64>(), 99);
    }

    #[test]
    fn iou_exactly_half_is_not_a_match_and_stats_sum_over_images() {
        let gt = map(&[&[11001, 11001, 0, 0]]);
        let pred = map(&[&[11001, 0, 0, 0]]); // car IoU 1/2
        let s = stats(&gt, &pred);
        assert_eq!((s.tp[11], s.fn_[11], s.fp[11]), (0, 1, 1));
        // the same image twice as a batch doubles every count
        let mut b = PqStats::new(LabelSet::Codeps14);
        b.update(
            &Tensor::stack(&[&gt, &gt], 0),
            &Tensor::stack(&[&pred, &pred], 0),
        )
        .unwrap();
        assert_eq!((b.fn_[11], b.fp[11], b.tp[0]), (2, 2, 2));
        let mut m = s.clone();
        m.merge(&s);
        assert_eq!(m, b);
        assert!(PqStats::new(LabelSet::Codeps14)
            .update(&gt, &map(&[&[0, 0]]))
            .is_err());
    }
}
