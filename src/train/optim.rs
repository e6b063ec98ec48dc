//! Adam and AdamW written on tch tensors, with their state exportable for exact resume.
//!
//! tch's optimisers cannot export their moments (`COptimizer` has no state getter in
//! torch-sys `libtch/torch_api.h`), so the update is
//! written here, following PyTorch's single-tensor `torch.optim.Adam`/`AdamW` path exactly
//! (`exp_avg.lerp_`, `exp_avg_sq.mul_().addcmul_()`, `denom = sqrt(v)/sqrt(bc2) + eps`,
//! `addcdiv_(-lr/bc1)`). State is created lazily on a parameter's first step with a gradient and
//! a parameter without a gradient is skipped, as in PyTorch. Gradients are reset to *none*
//! (PyTorch's `zero_grad(set_to_none=True)`) through libtorch's own optimizer `zero_grad`.
use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use tch::{nn::VarStore, COptimizer, Kind, Tensor};

pub use crate::config::{OptimConfig, OptimKind, ParamGroupConfig};

impl OptimConfig {
    pub fn validate(&self) -> Result<()> {
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            bail!("key `optim.lr`: must be a positive number");
        }
        if self.betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            bail!("key `optim.betas`: each beta must be in [0, 1)");
        }
        if self.eps <= 0.0 || self.weight_decay < 0.0 {
            bail!("key `optim.eps`/`optim.weight_decay`: eps must be > 0 and weight_decay >= 0");
        }
        for (i, g) in self.groups.iter().enumerate() {
            if g.prefix.is_empty() || g.lr_mult < 0.0 {
                bail!("key `optim.groups.{i}`: needs a non-empty prefix and lr_mult >= 0");
            }
        }
        Ok(())
    }
}

struct Param {
    name: String,
    tensor: Tensor,
    lr_mult: f64,
    weight_decay: f64,
    step: u64,
    exp_avg: Option<Tensor>,
    exp_avg_sq: Option<Tensor>,
}

/// Adam/AdamW over the trainable variables of a store, sorted by name.
pub struct Optimizer {
    cfg: OptimConfig,
    params: Vec<Param>,
    zeroer: COptimizer,
}

/// Per-parameter step counts: the non-tensor part of the optimiser state.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct OptimRecord {
    pub kind: OptimKind,
    pub steps: BTreeMap<String, u64>,
}

impl Optimizer {
    /// Optimise every variable of `vs` that requires grad (freeze first by clearing it).
    pub fn new(vs: &VarStore, cfg: &OptimConfig) -> Result<Self> {
        let mut vars: Vec<(String, Tensor)> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let mut zeroer =
            COptimizer::sgd(0.0, 0.0, 0.0, 0.0, false).context("creating grad zeroer")?;
        let mut params = Vec::with_capacity(vars.len());
        for (name, tensor) in vars {
            zeroer
                .add_parameters(&tensor, 0)
                .context("registering parameter")?;
            let g = cfg.groups.iter().find(|g| name.starts_with(&g.prefix));
            params.push(Param {
                lr_mult: g.map_or(1.0, |g| g.lr_mult),
                weight_decay: g.and_then(|g| g.weight_decay).unwrap_or(cfg.weight_decay),
                name,
                tensor,
                step: 0,
                exp_avg: None,
                exp_avg_sq: None,
            });
        }
        Ok(Self {
            cfg: cfg.clone(),
            params,
            zeroer,
        })
    }

    /// The optimiser's state in one line: how many parameters have moments, and their step
    /// counts (min..max, sum), what ranks compare before the first step.
    pub fn state_summary(&self) -> String {
        let steps: Vec<u64> = self
            .params
            .iter()
            .filter(|p| p.exp_avg.is_some())
            .map(|p| p.step)
            .collect();
        let (lo, hi) = (steps.iter().min(), steps.iter().max());
        match (lo, hi) {
            (Some(lo), Some(hi)) => format!(
                "{} tensors with moments, steps {lo}..{hi} (sum {})",
                steps.len(),
                steps.iter().sum::<u64>()
            ),
            _ => "no moments yet".into(),
        }
    }

    pub fn param_names(&self) -> Vec<&str> {
        self.params.iter().map(|p| p.name.as_str()).collect()
    }

    /// The optimised tensors (their `.grad()` is what a step uses), in name order.
    pub fn params(&self) -> impl Iterator<Item = &Tensor> {
        self.params.iter().map(|p| &p.tensor)
    }

    /// Gradients back to none (PyTorch `zero_grad(set_to_none=True)`).
    pub fn zero_grad(&mut self) -> Result<()> {
        self.zeroer.zero_grad().context("zeroing gradients")
    }

    /// Global L2 norm of all defined gradients (0 when there are none).
    pub fn grad_norm(&self) -> f64 {
        let norms: Vec<Tensor> = self
            .params
            .iter()
            .map(|p| p.tensor.grad())
            .filter(|g| g.defined())
            .map(|g| {
                g.detach()
                    .to_kind(Kind::Float)
                    .norm()
                    .to_device(tch::Device::Cpu)
            })
            .collect();
        if norms.is_empty() {
            return 0.0;
        }
        Tensor::stack(&norms, 0).norm().double_value(&[])
    }

    /// Clip gradients to a global L2 norm of `max_norm` (torch.nn.utils.clip_grad_norm_);
    /// returns the norm before clipping.
    pub fn clip_grad_norm(&self, max_norm: f64) -> f64 {
        let total = self.grad_norm();
        let coef = max_norm / (total + 1e-6);
        if coef < 1.0 && total.is_finite() {
            let _g = tch::no_grad_guard();
            for p in &self.params {
                let mut g = p.tensor.grad();
                if g.defined() {
                    let _ = g.g_mul_scalar_(coef);
                }
            }
        }
        total
    }

    /// One update at base learning rate `lr` (group multipliers applied).
    pub fn step(&mut self, lr: f64) {
        let _g = tch::no_grad_guard();
        let [b1, b2] = self.cfg.betas;
        let eps = self.cfg.eps;
        let kind = self.cfg.kind;
        for p in &mut self.params {
            let grad = p.tensor.grad();
            if !grad.defined() {
                continue;
            }
            let lr = lr * p.lr_mult;
            let mut grad = grad;
            if p.weight_decay != 0.0 {
                match kind {
                    OptimKind::Adamw => {
                        let _ = p.tensor.g_mul_scalar_(1.0 - lr * p.weight_decay);
                    }
                    OptimKind::Adam => grad = grad.g_add(&(&p.tensor * p.weight_decay)),
                }
            }
            let m = p.exp_avg.get_or_insert_with(|| p.tensor.zeros_like());
            let v = p.exp_avg_sq.get_or_insert_with(|| p.tensor.zeros_like());
            p.step += 1;
            let _ = m.lerp_(&grad, 1.0 - b1);
            let _ = v
                .g_mul_scalar_(b2)
                .addcmul_(&grad, &grad.g_mul_scalar(1.0 - b2));
            let bc1 = 1.0 - b1.powi(p.step as i32);
            let bc2 = 1.0 - b2.powi(p.step as i32);
            // one temporary: sqrt(v)/sqrt(bc2) + eps, turned in place into −lr/bc1 · m / that
            let mut update = v.sqrt();
            let _ = update.g_div_scalar_(bc2.sqrt()).g_add_scalar_(eps);
            let _ = update.reciprocal_().g_mul_(&*m).g_mul_scalar_(-lr / bc1);
            let _ = p.tensor.g_add_(&update);
        }
    }

    /// Moments as named tensors (`exp_avg.<var>`, `exp_avg_sq.<var>`) plus the step counts.
    pub fn to_record(&self) -> (Vec<(String, Tensor)>, OptimRecord) {
        let mut tensors = Vec::new();
        let mut steps = BTreeMap::new();
        for p in &self.params {
            if let (Some(m), Some(v)) = (&p.exp_avg, &p.exp_avg_sq) {
                tensors.push((format!("exp_avg.{}", p.name), m.shallow_clone()));
                tensors.push((format!("exp_avg_sq.{}", p.name), v.shallow_clone()));
                steps.insert(p.name.clone(), p.step);
            }
        }
        (
            tensors,
            OptimRecord {
                kind: self.cfg.kind,
                steps,
            },
        )
    }

    /// Restore moments and step counts saved by `to_record`.
    pub fn load_record(
        &mut self,
        tensors: &HashMap<String, Tensor>,
        rec: &OptimRecord,
    ) -> Result<()> {
        if rec.kind != self.cfg.kind {
            bail!(
                "optimizer state is {:?} but the config asks for {:?}",
                rec.kind,
                self.cfg.kind
            );
        }
        let known: std::collections::HashSet<&str> =
            self.params.iter().map(|p| p.name.as_str()).collect();
        if let Some(extra) = rec.steps.keys().find(|k| !known.contains(k.as_str())) {
            bail!("optimizer state has variable `{extra}` that the model does not train");
        }
        for p in &mut self.params {
            let Some(&step) = rec.steps.get(&p.name) else {
                (p.step, p.exp_avg, p.exp_avg_sq) = (0, None, None);
                continue;
            };
            let get = |k: String| -> Result<Tensor> {
                let t = tensors
                    .get(&k)
                    .ok_or_else(|| anyhow!("optimizer state lacks `{k}`"))?;
                if t.size() != p.tensor.size() {
                    bail!(
                        "optimizer state `{k}` has shape {:?}, variable has {:?}",
                        t.size(),
                        p.tensor.size()
                    );
                }
                Ok(t.to_device(p.tensor.device()).to_kind(p.tensor.kind()))
            };
            p.exp_avg = Some(get(format!("exp_avg.{}", p.name))?);
            p.exp_avg_sq = Some(get(format!("exp_avg_sq.{}", p.name))?);
            p.step = step;
        }
        Ok(())
    }
}

/// Freeze (requires_grad = false) every variable whose name starts with one of `prefixes`;
/// returns how many were frozen. A prefix matching nothing is an error (a likely typo).
pub fn freeze_prefixes(vs: &VarStore, prefixes: &[String]) -> Result<usize> {
    let vars = vs.variables();
    let mut n = 0;
    for pre in prefixes {
        let mut hit = false;
        for (name, t) in &vars {
            if name.starts_with(pre.as_str()) {
                let _ = t.shallow_clone().set_requires_grad(false);
                hit = true;
                n += 1;
            }
        }
        if !hit {
            bail!("key `train.freeze`: prefix `{pre}` matches no model variable");
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, Device};

    fn store() -> (VarStore, Tensor) {
        let vs = VarStore::new(Device::Cpu);
        let root = vs.root();
        let w = (&root / "enc").var("w", &[3, 2], nn::Init::Const(0.5));
        let _b = (&root / "head").var("b", &[2], nn::Init::Const(-0.25));
        (vs, w)
    }

    #[test]
    fn zero_grad_sets_none_and_unused_params_are_skipped() {
        let (vs, w) = store();
        let mut opt = Optimizer::new(&vs, &OptimConfig::default()).unwrap();
        let loss = w.sum(Kind::Float);
        loss.backward();
        assert!(w.grad().defined());
        assert!(opt.grad_norm() > 0.0);
        opt.step(0.1);
        let (t, rec) = opt.to_record();
        assert_eq!(
            rec.steps.len(),
            1,
            "head.b had no grad and must have no state"
        );
        assert_eq!(t.len(), 2);
        opt.zero_grad().unwrap();
        assert!(!w.grad().defined());
        assert_eq!(opt.grad_norm(), 0.0);
        assert_eq!(opt.clip_grad_norm(1.0), 0.0);
    }

    #[test]
    fn clip_returns_the_unclipped_norm() {
        let (vs, w) = store();
        let opt = Optimizer::new(&vs, &OptimConfig::default()).unwrap();
        (w.sum(Kind::Float) * 2.0).backward();
        let n = opt.clip_grad_norm(1.0);
        assert!((n - (6.0f64 * 4.0).sqrt()).abs() < 1e-5);
        assert!((opt.grad_norm() - 1.0).abs() < 1e-4);
    }

    #[test]
    fn freeze_and_groups() {
        let (vs, _) = store();
        assert_eq!(freeze_prefixes(&vs, &["head.".into()]).unwrap(), 1);
        assert!(freeze_prefixes(&vs, &["nope.".into()]).is_err());
        let opt = Optimizer::new(&vs, &OptimConfig::default()).unwrap();
        assert_eq!(opt.param_names(), vec!["enc.w"]);
    }
}
