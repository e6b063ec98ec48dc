//! Learning-rate schedules: a pure function of the optimiser step, so resuming needs no state
//! beyond the step (saved in the checkpoint together with the schedule it was computed by).
use anyhow::{bail, Result};

pub use crate::config::{ScheduleConfig, ScheduleKind};

impl ScheduleConfig {
    pub fn validate(&self, total_steps: u64) -> Result<()> {
        if self.warmup_steps >= total_steps && self.warmup_steps > 0 {
            bail!(
                "key `schedule.warmup_steps`: {} must be below train.steps {total_steps}",
                self.warmup_steps
            );
        }
        if !(0.0..=1.0).contains(&self.warmup_factor) || self.power <= 0.0 || self.min_lr < 0.0 {
            bail!("key `schedule`: warmup_factor in [0,1], power > 0, min_lr >= 0");
        }
        Ok(())
    }

    /// Learning rate of optimiser step `step` (0-based) out of `total` for base rate `base`.
    pub fn lr_at(&self, base: f64, step: u64, total: u64) -> f64 {
        let w = self.warmup_steps;
        if step < w {
            let a = step as f64 / w as f64;
            return base * (self.warmup_factor + (1.0 - self.warmup_factor) * a);
        }
        let span = total.saturating_sub(w).max(1) as f64;
        let progress = ((step - w) as f64 / span).clamp(0.0, 1.0);
        match self.kind {
            ScheduleKind::Constant => base,
            ScheduleKind::Poly => {
                self.min_lr + (base - self.min_lr) * (1.0 - progress).powf(self.power)
            }
            ScheduleKind::Cosine => {
                self.min_lr
                    + (base - self.min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_decay() {
        let s = ScheduleConfig {
            kind: ScheduleKind::Poly,
            warmup_steps: 10,
            warmup_factor: 0.0,
            power: 1.0,
            min_lr: 0.0,
        };
        assert_eq!(s.lr_at(1.0, 0, 110), 0.0);
        assert!((s.lr_at(1.0, 5, 110) - 0.5).abs() < 1e-12);
        assert_eq!(s.lr_at(1.0, 10, 110), 1.0);
        assert!((s.lr_at(1.0, 60, 110) - 0.5).abs() < 1e-12);
        let c = ScheduleConfig {
            kind: ScheduleKind::Cosine,
            ..s
        };
        assert!((c.lr_at(1.0, 60, 110) - 0.5).abs() < 1e-12);
        assert!(c.lr_at(1.0, 110, 110).abs() < 1e-12);
        assert_eq!(ScheduleConfig::default().lr_at(1e-4, 77, 100), 1e-4);
    }
}
