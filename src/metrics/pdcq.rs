//! PDC-Q, the paper's panoptic-depth forecasting quality (paper §III, Eq. 1–2; definition:
//! docs/metrics.md, "PDC-Q").
//!
//! For a horizon Δ and a threshold u: every predicted pixel with GT depth > 0 and
//! `|d̂ − d| / d > u` (strict) becomes void, then PQ is computed as in [`super::pq`] over the frames
//! of that horizon: PDC-Q_Δ^u. PDC-Q_Δ is the mean over the thresholds. The plain PQ of the same
//! frames (no masking) is accumulated alongside.
//!
//! All thresholds share one joint histogram: each pixel gets a level = the number of thresholds
//! its depth error exceeds; for the i-th smallest threshold the pixels with level > i are void.
use super::pq::{pair_counts, PairCounts, PqResult, PqStats};
use crate::data::labels::LabelSet;
use anyhow::{ensure, Result};
use tch::{Kind, Tensor};

/// The paper's depth thresholds u.
pub const PDCQ_THRESHOLDS: [f64; 3] = [0.1, 0.25, 0.5];

/// PDC-Q and PQ statistics of one horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct PdcqAccumulator {
    /// thresholds, ascending
    pub thresholds: Vec<f64>,
    pub plain: PqStats,
    /// one per threshold, same order
    pub masked: Vec<PqStats>,
    pub frames: u64,
}

/// PDC-Q per threshold and its mean, with the plain PQ.
#[derive(Debug, Clone, PartialEq)]
pub struct PdcqResult {
    pub per_threshold: Vec<(f64, PqResult)>,
    /// mean over thresholds of PDC-Q (all classes), fraction
    pub pdcq: f64,
    pub pdcq_things: f64,
    pub pdcq_stuff: f64,
    pub pq: PqResult,
}

/// Level map: number of thresholds that `|pred − gt| / gt` exceeds where gt > 0, else 0.
///
/// # Shapes
/// `gt`, `pred` any equal shape (metres) -> same shape, i64.
pub fn depth_levels(gt: &Tensor, pred: &Tensor, thresholds: &[f64]) -> Tensor {
    let g = gt.to_kind(Kind::Double);
    let p = pred.to_kind(Kind::Double).to_device(g.device());
    let valid = g.gt(0.0);
    let err = (&p - &g).abs() / g.where_scalarother(&valid, 1.0);
    let mut t = thresholds.to_vec();
    t.sort_by(f64::total_cmp);
    // bucketize (right = false) = the number of boundaries strictly below the error
    let bounds = Tensor::from_slice(&t).to_device(g.device());
    err.bucketize(&bounds, false, false) * valid.to_kind(Kind::Int64)
}

impl PdcqAccumulator {
    pub fn new(labels: LabelSet, thresholds: &[f64]) -> Self {
        let mut t = thresholds.to_vec();
        t.sort_by(f64::total_cmp);
        Self {
            masked: t.iter().map(|_| PqStats::new(labels)).collect(),
            thresholds: t,
            plain: PqStats::new(labels),
            frames: 0,
        }
    }

    /// Add a batch. `gt_pan`, `pred_pan` `[B, H, W]`; `gt_depth`, `pred_depth` `[B, 1, H, W]` or
    /// `[B, H, W]` metres (GT 0 = no depth, never penalised).
    pub fn update(
        &mut self,
        gt_pan: &Tensor,
        pred_pan: &Tensor,
        gt_depth: &Tensor,
        pred_depth: &Tensor,
    ) -> Result<()> {
        ensure!(
            gt_depth.numel() == gt_pan.numel(),
            "GT depth {:?} and panoptic {:?} differ in size",
            gt_depth.size(),
            gt_pan.size()
        );
        ensure!(
            pred_depth.numel() == gt_depth.numel(),
            "predicted depth {:?} and GT depth {:?} differ in size",
            pred_depth.size(),
            gt_depth.size()
        );
        ensure!(self.thresholds.len() < 8, "at most 7 PDC-Q thresholds");
        let level = depth_levels(gt_depth, pred_depth, &self.thresholds);
        self.add_images(&pair_counts(
            gt_pan,
            pred_pan,
            Some(&level),
            self.plain.labels,
        )?);
        Ok(())
    }

    /// Add images whose pair counts carry the depth levels of [`depth_levels`] (same thresholds).
    pub fn add_images(&mut self, images: &[PairCounts]) {
        for img in images {
            self.plain.add_image(img, None);
            for (i, s) in self.masked.iter_mut().enumerate() {
                s.add_image(img, Some(i as u8));
            }
            self.frames += 1;
        }
    }

    /// Sum another accumulator (same labels and thresholds) into this one.
    pub fn merge(&mut self, o: &PdcqAccumulator) {
        self.plain.merge(&o.plain);
        for (a, b) in self.masked.iter_mut().zip(&o.masked) {
            a.merge(b);
        }
        self.frames += o.frames;
    }

    pub fn compute(&self) -> PdcqResult {
        let per: Vec<(f64, PqResult)> = self
            .thresholds
            .iter()
            .zip(&self.masked)
            .map(|(&u, s)| (u, s.compute()))
            .collect();
        let n = per.len().max(1) as f64;
        let mean = |f: &dyn Fn(&PqResult) -> f64| per.iter().map(|(_, r)| f(r)).sum::<f64>() / n;
        PdcqResult {
            pdcq: mean(&|r| r.all.pq),
            pdcq_things: mean(&|r| r.things.pq),
            pdcq_stuff: mean(&|r| r.stuff.pq),
            per_threshold: per,
            pq: self.plain.compute(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_depth_pixels_turn_a_tp_into_fp_and_fn() {
        // car 11001 on 4 px, predicted exactly; depth errors 0, 0.2, 0.3, 0.6 on its pixels
        let pan = Tensor::from_slice(&[11001i64, 11001, 11001, 11001, 0, 0]).view([1, 2, 3]);
        let gt_d = Tensor::from_slice(&[10.0f64, 10.0, 10.0, 10.0, 0.0, 5.0]).view([1, 1, 2, 3]);
        let pr_d = Tensor::from_slice(&[10.0f64, 12.0, 13.0, 16.0, 99.0, 5.0]).view([1, 1, 2, 3]);
        // layout [[c c c] [c road road]]: the road pixel without GT depth is never penalised
        let mut acc = PdcqAccumulator::new(LabelSet::Codeps14, &PDCQ_THRESHOLDS);
        acc.update(&pan, &pan, &gt_d, &pr_d).unwrap();
        let r = acc.compute();
        // u = 0.1: 3 of 4 car px void -> IoU 1/4 -> FN + FP; road exact (TP)
        let (u0, r0) = &r.per_threshold[0];
        assert_eq!(*u0, 0.1);
        assert_eq!(acc.masked[0].tp[11], 0);
        assert_eq!((acc.masked[0].fn_[11], acc.masked[0].fp[11]), (1, 1));
        assert!((r0.all.pq - 0.5).abs() < 1e-12);
        // u = 0.25: 2 px void -> IoU 2/4, not > 0.5; u = 0.5: 1 px void -> IoU 3/4 TP
        assert_eq!(acc.masked[1].tp[11], 0);
        assert_eq!(acc.masked[2].tp[11], 1);
        assert!((acc.masked[2].iou[11] - 0.75).abs() < 1e-12);
        assert_eq!(acc.plain.tp[11], 1);
        assert!((r.pq.all.pq - 1.0).abs() < 1e-12);
        let want = (0.5 + 0.5 + (1.0 + 0.75) / 2.0) / 3.0;
        assert!((r.pdcq - want).abs() < 1e-12, "{} vs {want}", r.pdcq);
    }

    #[test]
    fn huge_thresholds_equal_plain_pq() {
        let pan = Tensor::from_slice(&[11001i64, 11001, 0, 2000]).view([1, 2, 2]);
        let pred = Tensor::from_slice(&[11001i64, 0, 0, 2000]).view([1, 2, 2]);
        let d = Tensor::from_slice(&[1.0f64, 2.0, 3.0, 4.0]).view([1, 1, 2, 2]);
        let mut acc = PdcqAccumulator::new(LabelSet::Codeps14, &[1e9]);
        acc.update(&pan, &pred, &d, &(&d * 3.0)).unwrap();
        let r = acc.compute();
        assert_eq!(r.per_threshold[0].1, r.pq);
    }
}
