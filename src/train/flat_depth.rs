//! The flat-depth watch: one warning when the predicted depth map has gone flat.
//!
//! Self-supervised depth can collapse to a constant map (up to the median scaling that the
//! metrics apply, the constant predictor): the smoothness term then reaches ~0 while the
//! photometric term stalls, and nothing else in a log shows it. The watch reads the step's
//! `depth_spread` term (`model/task.rs`: the standard deviation of the log-depth over each
//! image, averaged over the batch) at every logged step.
use crate::config::FlatDepthConfig;

#[derive(Debug)]
pub struct FlatDepthWatch {
    cfg: FlatDepthConfig,
    /// first logged step of the current run of flat steps, and its length
    flat_since: Option<(u64, u64)>,
    warned: bool,
}

impl FlatDepthWatch {
    pub fn new(cfg: &FlatDepthConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            flat_since: None,
            warned: false,
        }
    }

    /// One logged step's spread: the warning line, once, when the spread has stayed below
    /// `train.flat_depth.spread` for `logged_steps` logged steps in a row.
    pub fn observe(&mut self, step: u64, spread: f64) -> Option<String> {
        if self.warned || self.cfg.spread <= 0.0 {
            return None;
        }
        if spread.is_nan() || spread >= self.cfg.spread {
            self.flat_since = None;
            return None;
        }
        let (since, n) = self.flat_since.map_or((step, 1), |(s, n)| (s, n + 1));
        self.flat_since = Some((since, n));
        if n < self.cfg.logged_steps {
            return None;
        }
        self.warned = true;
        Some(format!(
            "warning: depth map flat since step {since} (log-depth spread {spread:.2e} < \
             train.flat_depth.spread {} for {n} logged steps): self-supervised depth has \
             collapsed to a constant (docs/results.md, \"Depth findings\")",
            self.cfg.spread
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warns_once_after_the_flat_run_and_resets_on_a_spread_map() {
        let cfg = FlatDepthConfig {
            spread: 0.02,
            logged_steps: 3,
        };
        let mut w = FlatDepthWatch::new(&cfg);
        assert!(w.observe(10, 0.5).is_none());
        assert!(w.observe(20, 0.001).is_none());
        assert!(w.observe(30, 0.001).is_none());
        assert!(w.observe(40, 0.3).is_none()); // the run of flat steps restarts
        for s in [50, 60] {
            assert!(w.observe(s, 0.001).is_none());
        }
        let line = w
            .observe(70, 0.001)
            .expect("warning after 3 flat logged steps");
        assert!(
            line.starts_with("warning: depth map flat since step 50"),
            "{line}"
        );
        assert!(w.observe(80, 0.001).is_none(), "warned once");
        // NaN is not flat; spread 0 turns the watch off
        let mut w = FlatDepthWatch::new(&cfg);
        assert!((0..5).all(|s| w.observe(s, f64::NAN).is_none()));
        let mut off = FlatDepthWatch::new(&FlatDepthConfig {
            spread: 0.0,
            logged_steps: 1,
        });
        assert!(off.observe(1, 0.0).is_none());
    }
}
