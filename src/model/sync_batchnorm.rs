//! `BatchNorm2d` / `BatchNorm3d` with PyTorch's names and defaults, and their synchronised form
//! (`torch.nn.SyncBatchNorm`): with `train.sync_batchnorm`, training-mode batch statistics are
//! taken over the whole global batch. Each rank sums x and x² per channel, the sums are added over
//! the ranks by a differentiable all-reduce (its backward adds the gradients over the ranks, as
//! SyncBatchNorm's backward does), and the mean and biased variance of the global batch normalise
//! x; the running statistics take the unbiased variance, momentum 0.1, as PyTorch's.
//!
//! A single process with the option on uses the same sums (no all-reduce), so a run on N ranks
//! and one on 1 rank with the same global batch compute the same function.
//!
//! Whatever the input dtype (bf16 under `precision: bf16`), the sums, the count, the mean and the
//! variance are fp32, and the variance is clamped at 0 (E[x²] − E[x]² can round below it), as
//! PyTorch's SyncBatchNorm keeps its statistics in fp32; the output has the input's dtype. Raw
//! second moments lose precision where |mean| ≫ std (relative error ≈ ε·mean²/var); PyTorch
//! merges per-rank (mean, M2) pairs instead, which needs an all-gather.
use crate::dist::ProcessGroup;
use std::cell::RefCell;
use std::sync::Arc;
use tch::{nn, nn::ModuleT, Kind, Tensor};

const EPS: f64 = 1e-5;
const MOMENTUM: f64 = 0.1;

thread_local! {
    /// What training-mode BatchNorm does on this thread (the trainer's): per-process statistics
    /// (None), or synchronised over the group (Some(None) = one process, the same arithmetic).
    static SYNC: RefCell<Option<Option<Arc<ProcessGroup>>>> = const { RefCell::new(None) };
}

/// Synchronise training-mode BatchNorm on this thread over `group` (None: one process) until
/// the guard drops.
pub fn enable(group: Option<Arc<ProcessGroup>>) -> SyncGuard {
    SYNC.with(|s| *s.borrow_mut() = Some(group));
    SyncGuard
}

pub struct SyncGuard;

impl Drop for SyncGuard {
    fn drop(&mut self) {
        SYNC.with(|s| *s.borrow_mut() = None);
    }
}

fn active() -> Option<Option<Arc<ProcessGroup>>> {
    SYNC.with(|s| s.borrow().clone())
}

/// PyTorch's `BatchNorm2d(c)` / `BatchNorm3d(c)`: eps 1e-5, momentum 0.1, weight 1, bias 0;
/// variables `weight`, `bias`, `running_mean`, `running_var`.
#[derive(Debug)]
pub struct BatchNorm {
    bn: nn::BatchNorm,
}

fn config() -> nn::BatchNormConfig {
    nn::BatchNormConfig {
        ws_init: nn::Init::Const(1.),
        eps: EPS,
        momentum: MOMENTUM,
        ..Default::default()
    }
}

impl BatchNorm {
    /// over `[B, C, H, W]`
    pub fn new_2d(p: nn::Path, c: i64) -> Self {
        Self {
            bn: nn::batch_norm2d(p, c, config()),
        }
    }

    /// over `[B, C, T, H, W]`
    pub fn new_3d(p: nn::Path, c: i64) -> Self {
        Self {
            bn: nn::batch_norm3d(p, c, config()),
        }
    }

    /// Zero the affine weight and bias, so the layer outputs exact zeros in training and in
    /// evaluation alike (the zero-init last BN of Goyal et al.); the weight still gets a gradient.
    pub fn zero_affine(&self) {
        tch::no_grad(|| {
            for t in [&self.bn.ws, &self.bn.bs].into_iter().flatten() {
                let _ = t.shallow_clone().zero_();
            }
        });
    }

    /// Weight `scale` in every channel, bias 0 (`scale` 0 is [`Self::zero_affine`]).
    pub fn scale_affine(&self, scale: f64) {
        self.zero_affine();
        if let Some(w) = &self.bn.ws {
            tch::no_grad(|| {
                let _ = w.shallow_clone().fill_(scale);
            });
        }
    }

    /// Training-mode forward over the global batch; see the module doc.
    fn forward_sync(&self, x_in: &Tensor, group: Option<&ProcessGroup>) -> Tensor {
        let x = &x_in.to_kind(Kind::Float);
        let c = x.size()[1];
        let dims: Vec<i64> = (0..x.dim() as i64).filter(|&d| d != 1).collect();
        let count = (x.numel() as i64 / c) as f64;
        let local = Tensor::cat(
            &[
                x.sum_dim_intlist(&dims[..], false, Kind::Float),
                (x * x).sum_dim_intlist(&dims[..], false, Kind::Float),
                Tensor::full([1], count, (Kind::Float, x.device())),
            ],
            0,
        );
        let total = match group {
            Some(g) => g.all_reduce_autograd(&local).unwrap_or_else(|e| {
                // a collective inside a forward cannot return an error through ModuleT;
                // the trainer turns this panic into the rank's error message
                panic!("synchronised BatchNorm: {e:#}")
            }),
            None => local,
        };
        let n = total.get(2 * c).detach();
        let mean = total.narrow(0, 0, c) / &n;
        let var = (total.narrow(0, c, c) / &n - &mean * &mean).clamp_min(0.0);
        tch::no_grad(|| {
            let unbiased = &var * (&n / (&n - 1.0).clamp_min(1.0));
            let bn = &self.bn;
            let _ = bn
                .running_mean
                .shallow_clone()
                .g_mul_scalar_(1.0 - MOMENTUM);
            let _ = bn
                .running_mean
                .shallow_clone()
                .g_add_(&(mean.detach() * MOMENTUM));
            let _ = bn.running_var.shallow_clone().g_mul_scalar_(1.0 - MOMENTUM);
            let _ = bn
                .running_var
                .shallow_clone()
                .g_add_(&(unbiased.detach() * MOMENTUM));
        });
        let mut shape = vec![1i64; x.dim()];
        shape[1] = c;
        let shape = &shape[..];
        let y = (x - mean.view(shape)) * (var + EPS).rsqrt().view(shape);
        let y = match &self.bn.ws {
            Some(w) => y * w.view(shape),
            None => y,
        };
        let y = match &self.bn.bs {
            Some(b) => y + b.view(shape),
            None => y,
        };
        y.to_kind(x_in.kind())
    }
}

impl ModuleT for BatchNorm {
    /// `[B, C, ...] -> [B, C, ...]`
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        if train {
            if let Some(group) = active() {
                return self.forward_sync(x, group.as_deref());
            }
        }
        self.bn.forward_t(x, train)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// bf16 input far from 0 (E[x²] ≫ Var x, where bf16 sums would cancel): the statistics are
    /// the fp32 ones of the same values, the variance is never negative, the output is bf16 and
    /// equals the fp32 normalisation up to bf16 rounding.
    #[test]
    fn bf16_input_gets_fp32_statistics() {
        let vs = nn::VarStore::new(Device::Cpu);
        let bn = BatchNorm::new_2d(vs.root() / "bn", 3);
        tch::manual_seed(5);
        let x = (Tensor::randn([4, 3, 6, 7], (Kind::Float, Device::Cpu)) * 4.0 + 300.0)
            .to_kind(Kind::BFloat16);
        // a constant channel whose fp32 sums of x² (168 · 4128² ≈ 2.9e9) round: E[x²] − E[x]²
        // comes out off 0, possibly below it, where rsqrt(var + eps) would be NaN unclamped
        let _ = x.narrow(1, 2, 1).fill_(4128.0);
        let xf = x.to_kind(Kind::Float);
        let _g = enable(None);
        let y = bn.forward_t(&x, true);
        assert_eq!(y.kind(), Kind::BFloat16);
        let mean = xf.mean_dim(&[0i64, 2, 3][..], false, Kind::Float);
        let var = xf.var_dim(&[0i64, 2, 3][..], false, false); // biased, fp32
        let n = (4 * 6 * 7) as f64;
        let rm = bn.bn.running_mean.copy();
        let rv = bn.bn.running_var.copy();
        let want_rm = &mean * MOMENTUM;
        let want_rv = (&var * (n / (n - 1.0))) * MOMENTUM + (1.0 - MOMENTUM);
        // channels 0 and 1 (the constant channel 2 is checked below)
        let two = |t: &Tensor| t.narrow(0, 0, 2);
        let gap_m = (two(&rm) - two(&want_rm)).abs().max().double_value(&[]);
        let gap_v = (two(&rv) - two(&want_rv)).abs().max().double_value(&[]);
        eprintln!("measured: sync_bn bf16 running mean {gap_m:.2e} var {gap_v:.2e}");
        // fp32 E[x²] ≈ 9e4 carries ~1e-2 of rounding (ε·9e4), ×0.1 momentum; bf16 sums would be
        // off by ~ε_bf16·9e4 ≈ 350, far beyond Var x ≈ 16
        assert!(
            gap_m < 1e-3 && gap_v < 1e-2,
            "running mean {gap_m}, var {gap_v}"
        );
        assert!(
            rv.double_value(&[2]) >= 1.0 - MOMENTUM - 1e-6,
            "a constant channel's variance is >= 0: running var {}",
            rv.double_value(&[2])
        );
        let shape = [1i64, 3, 1, 1];
        let want = (&xf - mean.view(shape)) * (var.view(shape) + EPS).rsqrt();
        let gap = (y.to_kind(Kind::Float).narrow(1, 0, 2) - want.narrow(1, 0, 2))
            .abs()
            .max()
            .double_value(&[]);
        // bf16 keeps 8 bits: |y| ≲ 4 is rounded to within 2^-6
        assert!(gap < 3e-2, "output vs fp32 normalisation: {gap}");
        assert!(y.isfinite().all().int64_value(&[]) == 1);
    }

    /// One process with the option on: the sum-based statistics give the output, the gradients
    /// and the running statistics of libtorch's own training-mode BatchNorm (2-D and 3-D).
    #[test]
    fn synchronised_arithmetic_equals_batch_norm_on_one_process() {
        for shape in [vec![3i64, 4, 5, 6], vec![2, 4, 3, 5, 6]] {
            let vs = nn::VarStore::new(Device::Cpu);
            let bn = match shape.len() {
                4 => BatchNorm::new_2d(vs.root() / "bn", 4),
                _ => BatchNorm::new_3d(vs.root() / "bn", 4),
            };
            tch::manual_seed(3);
            let x0 = Tensor::randn(&shape[..], (Kind::Float, Device::Cpu)) * 2.0 + 0.5;
            let w = Tensor::randn(&shape[..], (Kind::Float, Device::Cpu));
            let run = |sync: bool| {
                let _ = bn.bn.running_mean.shallow_clone().fill_(0.0);
                let _ = bn.bn.running_var.shallow_clone().fill_(1.0);
                let x = x0.copy().set_requires_grad(true);
                let _g = sync.then(|| enable(None));
                let y = bn.forward_t(&x, true);
                (&y * &w).sum(Kind::Float).backward();
                (
                    y.detach(),
                    x.grad().copy(),
                    bn.bn.running_mean.copy(),
                    bn.bn.running_var.copy(),
                )
            };
            let (a, b) = (run(false), run(true));
            for (p, q) in [(&a.0, &b.0), (&a.1, &b.1), (&a.2, &b.2), (&a.3, &b.3)] {
                let gap = (p - q).abs().max().double_value(&[]);
                assert!(gap < 1e-5, "{shape:?}: {gap}");
            }
        }
    }
}
