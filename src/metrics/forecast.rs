//! The evaluator of a forecasting run: PDC-Q, PQ and depth metrics per horizon, one
//! implementation behind `pdcast eval`, `pdcast score` and validation.
//!
//! [`ForecastMetrics::update`] takes one batch of one horizon (GT and predicted panoptic maps and
//! depths) and only accumulates sufficient statistics; [`ForecastMetrics::compute`] gives the
//! numbers ([`ForecastReport`]), which serialise to the `metrics.json` keys of docs/formats.md.
use super::depth::{image_errors, median_scaled, DepthAccumulator, DepthConfig, DepthErrors};
use super::pdcq::{depth_levels, PdcqAccumulator, PdcqResult, PDCQ_THRESHOLDS};
use super::pq::{pair_counts, PairCounts, PqResult, PqSummary};
use crate::data::labels::LabelSet;
use anyhow::{ensure, Context, Result};
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use tch::Tensor;

/// What is measured and how.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsConfig {
    pub labels: LabelSet,
    pub depth: DepthConfig,
    /// PDC-Q depth thresholds u; the paper's {0.1, 0.25, 0.5}
    pub thresholds: Vec<f64>,
}

impl MetricsConfig {
    pub fn new(labels: LabelSet, depth: DepthConfig) -> Self {
        Self {
            labels,
            depth,
            thresholds: PDCQ_THRESHOLDS.to_vec(),
        }
    }
}

#[derive(Debug, Clone)]
struct HorizonAcc {
    pdcq: Option<PdcqAccumulator>,
    depth: DepthAccumulator,
    frames: u64,
}

/// Accumulators per horizon Δ.
#[derive(Debug, Clone)]
pub struct ForecastMetrics {
    pub cfg: MetricsConfig,
    acc: BTreeMap<i64, HorizonAcc>,
    /// per horizon, the statistics of every image added ([`Self::update`]), for
    /// the scores on the frames every horizon holds ([`Self::common`])
    named: BTreeMap<i64, Vec<(String, BatchStats)>>,
}

/// The scores restricted to the target frames that every horizon scored.
#[derive(Debug, Clone, PartialEq)]
pub struct CommonReport {
    /// how many frames every horizon scored
    pub frames: usize,
    pub report: ForecastReport,
}

/// Numbers of one horizon (fractions in [0, 1]; `to_json` writes percent).
#[derive(Debug, Clone, PartialEq)]
pub struct HorizonReport {
    pub horizon: i64,
    pub frames: u64,
    /// None when no frame of this horizon had panoptic GT
    pub panoptic: Option<PdcqResult>,
    pub depth: Option<DepthErrors>,
    /// frames with at least one valid GT depth pixel
    pub depth_frames: u64,
}

/// The result of an evaluation: per horizon, in ascending Δ.
#[derive(Debug, Clone, PartialEq)]
pub struct ForecastReport {
    pub cfg: MetricsConfig,
    pub horizons: Vec<HorizonReport>,
}

/// `"t+Δ"`.
pub fn horizon_key(h: i64) -> String {
    format!("t+{h}")
}

/// Per-image statistics of one batch, before accumulation: what [`ForecastMetrics::add`] sums.
/// Computing them is the expensive part and needs no shared state, so it can run on any thread;
/// adding them in a fixed order keeps the sums reproducible.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchStats {
    pub frames: u64,
    /// segment pair counts with PDC-Q depth levels; None without panoptic GT
    pub pairs: Option<Vec<PairCounts>>,
    /// per image; None where an image has no valid GT depth
    pub depth: Vec<Option<DepthErrors>>,
}

/// Statistics of one batch (shapes as [`ForecastMetrics::update`]).
pub fn batch_stats(
    cfg: &MetricsConfig,
    gt_pan: Option<&Tensor>,
    pred_pan: &Tensor,
    gt_depth: &Tensor,
    pred_depth: &Tensor,
) -> Result<BatchStats> {
    ensure!(
        gt_depth.size() == pred_depth.size(),
        "GT depth {:?} and predicted depth {:?} differ in shape",
        gt_depth.size(),
        pred_depth.size()
    );
    ensure!(
        gt_depth.dim() >= 3,
        "depth maps must be [B, (1,) H, W], got {:?}",
        gt_depth.size()
    );
    let pred = if cfg.depth.median_scaling {
        median_scaled(gt_depth, pred_depth, &cfg.depth)
    } else {
        pred_depth.to_device(gt_depth.device())
    };
    let b = gt_depth.size()[0];
    let depth = (0..b)
        .map(|i| image_errors(&gt_depth.get(i), &pred.get(i), &cfg.depth))
        .collect();
    let pairs = match gt_pan {
        None => None,
        Some(gt) => {
            ensure!(
                gt.numel() == gt_depth.numel(),
                "GT panoptic {:?} and depth {:?} differ in size",
                gt.size(),
                gt_depth.size()
            );
            ensure!(cfg.thresholds.len() < 8, "at most 7 PDC-Q thresholds");
            let level = depth_levels(gt_depth, &pred, &cfg.thresholds);
            Some(pair_counts(gt, pred_pan, Some(&level), cfg.labels)?)
        }
    };
    Ok(BatchStats {
        frames: b as u64,
        pairs,
        depth,
    })
}

impl ForecastMetrics {
    pub fn new(cfg: MetricsConfig) -> Self {
        Self {
            cfg,
            acc: BTreeMap::new(),
            named: BTreeMap::new(),
        }
    }

    /// Add one batch of horizon `horizon` whose images are the target frames `names` (one per
    /// image, the same name for the same frame at every horizon); their statistics are kept for
    /// [`Self::common`].
    ///
    /// # Shapes
    /// `gt_pan`, `pred_pan` `[B, H, W]` (class·1000+instance); `gt_depth`, `pred_depth`
    /// `[B, 1, H, W]` metres (GT 0 = none). `gt_pan` None: depth only.
    pub fn update(
        &mut self,
        horizon: i64,
        names: &[String],
        gt_pan: Option<&Tensor>,
        pred_pan: &Tensor,
        gt_depth: &Tensor,
        pred_depth: &Tensor,
    ) -> Result<()> {
        let s = batch_stats(&self.cfg, gt_pan, pred_pan, gt_depth, pred_depth)
            .with_context(|| format!("t+{horizon}"))?;
        ensure!(
            names.len() == s.depth.len(),
            "{} names for a batch of {}",
            names.len(),
            s.depth.len()
        );
        self.add(horizon, &s);
        let kept = self.named.entry(horizon).or_default();
        for (i, name) in names.iter().enumerate() {
            let one = BatchStats {
                frames: 1,
                pairs: s.pairs.as_ref().map(|p| vec![p[i].clone()]),
                depth: vec![s.depth[i]],
            };
            kept.push((name.clone(), one));
        }
        Ok(())
    }

    /// The report on the frames that every horizon scored by name, when there are several
    /// horizons and at least one of them scored a frame another lacks (entry-defined splits: the
    /// Eigen entries whose past frames a long horizon does not have); None otherwise.
    pub fn common(&self) -> Option<CommonReport> {
        if self.named.len() < 2 {
            return None;
        }
        let sets: Vec<std::collections::BTreeSet<&str>> = self
            .named
            .values()
            .map(|v| v.iter().map(|(n, _)| n.as_str()).collect())
            .collect();
        let mut common = sets[0].clone();
        for s in &sets[1..] {
            common.retain(|n| s.contains(n));
        }
        if sets.iter().all(|s| s.len() == common.len()) {
            return None;
        }
        let mut m = ForecastMetrics::new(self.cfg.clone());
        for (&h, v) in &self.named {
            for (n, s) in v {
                if common.contains(n.as_str()) {
                    m.add(h, s);
                }
            }
        }
        Some(CommonReport {
            frames: common.len(),
            report: m.compute(),
        })
    }

    /// Accumulate statistics made by [`batch_stats`] (with this evaluator's config).
    pub fn add(&mut self, horizon: i64, s: &BatchStats) {
        let cfg = &self.cfg;
        let a = self.acc.entry(horizon).or_insert_with(|| HorizonAcc {
            pdcq: None,
            depth: DepthAccumulator::new(cfg.depth),
            frames: 0,
        });
        for e in &s.depth {
            a.depth.add_image(*e);
        }
        if let Some(pairs) = &s.pairs {
            let labels = cfg.labels;
            a.pdcq
                .get_or_insert_with(|| PdcqAccumulator::new(labels, &cfg.thresholds))
                .add_images(pairs);
        }
        a.frames += s.frames;
    }

    /// Merge another evaluator (same config) into this one.
    pub fn merge(&mut self, o: &ForecastMetrics) {
        for (h, v) in &o.named {
            self.named.entry(*h).or_default().extend(v.iter().cloned());
        }
        for (h, b) in &o.acc {
            match self.acc.get_mut(h) {
                None => {
                    self.acc.insert(*h, b.clone());
                }
                Some(a) => {
                    a.frames += b.frames;
                    a.depth.merge(&b.depth);
                    match (&mut a.pdcq, &b.pdcq) {
                        (Some(x), Some(y)) => x.merge(y),
                        (None, Some(y)) => a.pdcq = Some(y.clone()),
                        _ => {}
                    }
                }
            }
        }
    }

    pub fn compute(&self) -> ForecastReport {
        let horizons = self
            .acc
            .iter()
            .map(|(&h, a)| HorizonReport {
                horizon: h,
                frames: a.frames,
                panoptic: a.pdcq.as_ref().map(|p| p.compute()),
                depth: a.depth.compute(),
                depth_frames: a.depth.images,
            })
            .collect();
        ForecastReport {
            cfg: self.cfg.clone(),
            horizons,
        }
    }
}

fn pct(x: f64) -> f64 {
    100.0 * x
}

/// A group's value in percent, or null when the group counted no class (panopticapi has no
/// value there; 0 would read like a measured result).
fn group_pct(g: &PqSummary, x: f64) -> Value {
    if g.n == 0 {
        Value::Null
    } else {
        json!(pct(x))
    }
}

fn pq_group(r: &PqResult) -> Value {
    let (a, t, s) = (&r.all, &r.things, &r.stuff);
    json!({
        "pq": group_pct(a, a.pq), "sq": group_pct(a, a.sq), "rq": group_pct(a, a.rq),
        "pq_things": group_pct(t, t.pq), "sq_things": group_pct(t, t.sq), "rq_things": group_pct(t, t.rq),
        "pq_stuff": group_pct(s, s.pq), "sq_stuff": group_pct(s, s.sq), "rq_stuff": group_pct(s, s.rq),
        "n_classes": a.n, "n_things": t.n, "n_stuff": s.n,
    })
}

impl ForecastReport {
    /// Mean PDC-Q over the horizons with panoptic GT (fraction).
    pub fn pdcq_mean(&self) -> Option<f64> {
        let v: Vec<f64> = self
            .horizons
            .iter()
            .filter_map(|h| h.panoptic.as_ref().map(|p| p.pdcq))
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }

    pub fn horizon(&self, h: i64) -> Option<&HorizonReport> {
        self.horizons.iter().find(|r| r.horizon == h)
    }

    /// Named scalars with their parameters in the name (`pdcq_t+3@0.25`, `pq_t+1`,
    /// `rmse_t+5`), in percent for the PQ family; for logging during training.
    pub fn scalars(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        for h in &self.horizons {
            let k = horizon_key(h.horizon);
            if let Some(p) = &h.panoptic {
                m.insert(format!("pdcq_{k}"), pct(p.pdcq));
                for (u, r) in &p.per_threshold {
                    m.insert(format!("pdcq_{k}@{u}"), pct(r.all.pq));
                }
                m.insert(format!("pq_{k}"), pct(p.pq.all.pq));
            }
            if let Some(d) = &h.depth {
                m.insert(format!("abs_rel_{k}"), d.abs_rel);
                m.insert(format!("rmse_{k}"), d.rmse);
            }
        }
        if let Some(p) = self.pdcq_mean() {
            m.insert("pdcq".into(), pct(p));
        }
        m
    }

    /// `metrics.json` (docs/formats.md keys): `pdcq` (mean over horizons), `pdcq_sum`, `horizons` →
    /// `"t+Δ"` → {pdcq, pdcq_u, pq, sq, rq, *_things, *_stuff, depth, …}, `per_class`, `frames`,
    /// `label_set`, `protocol`. PQ-family numbers are in percent, as in the paper's tables.
    pub fn to_json(&self) -> Value {
        let mut horizons = Map::new();
        let mut per_class = Map::new();
        let mut frames = 0;
        for h in &self.horizons {
            frames += h.frames;
            let mut o = Map::new();
            o.insert("frames".into(), json!(h.frames));
            if let Some(p) = &h.panoptic {
                o.insert("pdcq".into(), json!(pct(p.pdcq)));
                o.insert("pdcq_things".into(), group_pct(&p.pq.things, p.pdcq_things));
                o.insert("pdcq_stuff".into(), group_pct(&p.pq.stuff, p.pdcq_stuff));
                let u: Map<String, Value> = p
                    .per_threshold
                    .iter()
                    .map(|(u, r)| (format!("{u}"), json!(pct(r.all.pq))))
                    .collect();
                o.insert("pdcq_u".into(), Value::Object(u));
                let detail: Map<String, Value> = p
                    .per_threshold
                    .iter()
                    .map(|(u, r)| (format!("{u}"), pq_group(r)))
                    .collect();
                o.insert("pdcq_u_detail".into(), Value::Object(detail));
                if let Value::Object(g) = pq_group(&p.pq) {
                    o.extend(g);
                }
                let classes: Vec<Value> = p
                    .pq
                    .per_class
                    .iter()
                    .map(|c| {
                        json!({"class": c.class, "name": c.name, "thing": c.thing, "pq": pct(c.pq), "sq": pct(c.sq), "rq": pct(c.rq),
                               "tp": c.tp, "fp": c.fp, "fn": c.fn_, "iou_sum": c.iou_sum})
                    })
                    .collect();
                per_class.insert(horizon_key(h.horizon), Value::Array(classes));
            } else {
                o.insert("pdcq".into(), Value::Null);
            }
            o.insert("depth".into(), h.depth.map_or(Value::Null, |d| json!(d)));
            o.insert("depth_frames".into(), json!(h.depth_frames));
            horizons.insert(horizon_key(h.horizon), Value::Object(o));
        }
        let sum: Option<f64> = self.pdcq_mean().map(|m| {
            m * self
                .horizons
                .iter()
                .filter(|h| h.panoptic.is_some())
                .count() as f64
        });
        json!({
            "pdcq": self.pdcq_mean().map(pct),
            "pdcq_sum": sum.map(pct),
            "horizons": horizons,
            "per_class": per_class,
            "frames": frames,
            "label_set": self.cfg.labels.name(),
            "protocol": {
                "units": "pdcq, pq, sq, rq in percent; depth errors in metres, a1-a3 as fractions",
                "pdcq_thresholds": self.cfg.thresholds,
                "pq": "panopticapi: IoU > 0.5, void left out of the union, crowd = thing class with instance 0, FP exempt when > 50% on void or same-class crowd, classes with TP+FP+FN = 0 skipped",
                "depth": self.cfg.depth,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn json_has_the_spec_keys_and_means_over_horizons() {
        let mut m = ForecastMetrics::new(MetricsConfig::new(
            LabelSet::Codeps14,
            DepthConfig::default(),
        ));
        let pan = Tensor::from_slice(&[11001i64, 11001, 0, 0]).view([1, 2, 2]);
        let d = Tensor::from_slice(&[5.0f32, 5.0, 10.0, 10.0]).view([1, 1, 2, 2]);
        let a = ["a".to_string()];
        m.update(0, &a, Some(&pan), &pan, &d, &d).unwrap();
        let miss = Tensor::from_slice(&[0i64, 0, 0, 0]).view([1, 2, 2]);
        m.update(3, &a, Some(&pan), &miss, &d, &(&d * 2.0)).unwrap();
        // both horizons scored the same frame: no separate common-frame report
        assert!(m.common().is_none());
        let r = m.compute();
        let j = r.to_json();
        assert_eq!(j["label_set"], "codeps14");
        assert_eq!(j["frames"], 2);
        assert_eq!(j["horizons"]["t+0"]["pdcq"], 100.0);
        assert_eq!(j["horizons"]["t+0"]["pdcq_u"]["0.25"], 100.0);
        assert!(j["horizons"]["t+3"]["depth"]["rmse"].as_f64().unwrap() > 0.0);
        // t+3: every predicted pixel is void at each u (error 1) -> 0; mean (100 + 0) / 2
        assert_eq!(j["pdcq"], 50.0);
        assert_eq!(j["per_class"]["t+0"][0]["name"], "road");
        // car (11) and road (0): both groups counted; a stuff-only set has no things value
        assert_eq!(j["horizons"]["t+0"]["pq_things"], 100.0);
        let mut stuff_only = ForecastMetrics::new(MetricsConfig::new(
            LabelSet::Codeps14,
            DepthConfig::default(),
        ));
        let road = Tensor::from_slice(&[0i64, 0, 1000, 1000]).view([1, 2, 2]);
        stuff_only
            .update(0, &a, Some(&road), &road, &d, &d)
            .unwrap();
        let js = stuff_only.compute().to_json();
        let h = &js["horizons"]["t+0"];
        assert_eq!(
            (h["pq"].as_f64(), h["pq_stuff"].as_f64()),
            (Some(100.0), Some(100.0))
        );
        assert!(
            h["pq_things"].is_null() && h["pdcq_things"].is_null(),
            "{h}"
        );
        assert_eq!(h["n_things"], 0);
        assert!(r.scalars().contains_key("pdcq_t+3@0.25"));
        assert!(m
            .update(
                1,
                &a,
                Some(&pan),
                &pan,
                &d,
                &Tensor::zeros([1, 1, 2, 3], (Kind::Float, Device::Cpu))
            )
            .is_err());
        // a frame only t+3 scored: the common report keeps frame `a` alone
        m.update(3, &["b".to_string()], Some(&pan), &pan, &d, &d)
            .unwrap();
        let c = m.common().unwrap();
        assert_eq!(c.frames, 1);
        assert_eq!(c.report.horizon(3).unwrap().frames, 1);
        assert_eq!(m.compute().horizon(3).unwrap().frames, 2);
        assert!(m.update(0, &[], Some(&pan), &pan, &d, &d).is_err());
    }
}
