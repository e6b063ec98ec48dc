//! One horizon of one sample as a picture shows it ([`Column`]): the post-processed forecast
//! and, when known, the real frame t+Δ with its GT. `eval` keeps its first sample as columns
//! ([`EvalSample`]); `predict`, `stream` and the training pictures build them the same way;
//! `viz::labelled_grid` draws them.
use super::depth::{median_scaled, DepthConfig};
use crate::data::batch::Batch;
use tch::{Device, Tensor};

/// One horizon's column of the labelled forecast picture (maps of one sample, no batch dim).
#[derive(Debug)]
pub struct Column {
    /// Δ, the column heading is "t+Δ"
    pub horizon: i64,
    /// `[H, W]` i64 or float, class·1000 + instance (void 32000)
    pub panoptic: Tensor,
    /// `[1, H, W]` f32 metres (0 = none), as drawn: see `median_scaled`
    pub depth: Tensor,
    /// `[3, H, W]` f32 in `[0, 1]`: the real frame t+Δ when known
    pub gt_image: Option<Tensor>,
    /// `[H, W]` same encoding as `panoptic`
    pub gt_panoptic: Option<Tensor>,
    /// `[1, H, W]` metres, 0 = none (sparse LiDAR is fine)
    pub gt_depth: Option<Tensor>,
    /// `depth` was multiplied by median(GT) / median(prediction) over the GT pixels, as the
    /// metrics score self-supervised depth ([`Column::median_scaled`]); false: as predicted
    pub median_scaled: bool,
}

impl Column {
    /// The forecast of horizon `horizon` without GT, depth as predicted.
    pub fn new(horizon: i64, panoptic: Tensor, depth: Tensor) -> Self {
        Self {
            horizon,
            panoptic,
            depth,
            gt_image: None,
            gt_panoptic: None,
            gt_depth: None,
            median_scaled: false,
        }
    }

    /// Adds the GT of sample 0 of the batch's target `k` (the real frame, its panoptic map when
    /// labelled, its depth).
    pub fn with_gt(mut self, b: &Batch, k: usize) -> Self {
        let t = &b.targets[k];
        self.gt_image = Some(b.target_image(k).get(0));
        self.gt_panoptic = t.panoptic.as_ref().map(|p| p.panoptic.get(0));
        self.gt_depth = Some(t.depth.get(0));
        self
    }

    /// With `cfg.median_scaling` and GT depth at hand, draws the depth as the metrics score it:
    /// scaled by median(GT) / median(prediction) over the pixels `cfg` keeps. Otherwise unchanged.
    pub fn median_scaled(mut self, cfg: &DepthConfig) -> Self {
        if let (true, Some(gt)) = (cfg.median_scaling, &self.gt_depth) {
            let kind = self.depth.kind();
            let scaled = median_scaled(&gt.unsqueeze(0), &self.depth.unsqueeze(0), cfg);
            self.depth = scaled.get(0).to_kind(kind);
            self.median_scaled = true;
        }
        self
    }

    /// Every map on the CPU.
    pub fn to_cpu(self) -> Self {
        let cpu = |t: Tensor| t.to_device(Device::Cpu);
        Self {
            horizon: self.horizon,
            panoptic: cpu(self.panoptic),
            depth: cpu(self.depth),
            gt_image: self.gt_image.map(cpu),
            gt_panoptic: self.gt_panoptic.map(cpu),
            gt_depth: self.gt_depth.map(cpu),
            median_scaled: self.median_scaled,
        }
    }
}

/// One evaluated sample as the labelled picture shows it, on the CPU: its past frames
/// (`[3, H, W]` in [0, 1], oldest first) and one [`Column`] per scored horizon.
#[derive(Debug)]
pub struct EvalSample {
    pub inputs: Vec<Tensor>,
    pub columns: Vec<Column>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    #[test]
    fn median_scaled_column_matches_the_metric_and_says_so() {
        let pred = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0]).view([1, 2, 2]);
        let gt = Tensor::from_slice(&[10.0f32, 0.0, 30.0, 40.0]).view([1, 2, 2]);
        let mut c = Column::new(1, Tensor::zeros([2, 2], (Kind::Int64, Device::Cpu)), pred);
        c.gt_depth = Some(gt);
        let off = DepthConfig::default();
        let c = c.median_scaled(&off);
        assert!(!c.median_scaled, "median scaling off: drawn as predicted");
        let on = DepthConfig {
            median_scaling: true,
            ..off
        };
        let c = c.median_scaled(&on);
        assert!(c.median_scaled);
        // GT pixels 10, 30, 40 (median 30) against predictions 1, 3, 4 (median 3): factor 10
        let want = Tensor::from_slice(&[10.0f32, 20.0, 30.0, 40.0]).view([1, 2, 2]);
        assert!(c.depth.allclose(&want, 1e-6, 1e-6, false), "{}", c.depth);
        assert_eq!(c.depth.kind(), Kind::Float);
        // without GT nothing is scaled
        let p = Tensor::ones([1, 2, 2], (Kind::Float, Device::Cpu));
        let c = Column::new(0, Tensor::zeros([2, 2], (Kind::Int64, Device::Cpu)), p);
        assert!(!c.median_scaled(&on).median_scaled);
    }
}
