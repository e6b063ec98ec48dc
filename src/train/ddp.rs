//! Data parallelism as PyTorch's DistributedDataParallel does it, on a c10d [`ProcessGroup`]:
//! the state broadcast from rank 0 at start and on resume, BatchNorm buffers broadcast from rank 0
//! before every step, gradients summed over the ranks in flat buckets and divided by the world
//! size (before clipping, so the clipped norm is the global one), per-step scalars averaged.
//! Which rank writes what, and how the data is sharded, is in the trainer and the loader.
use crate::dist::ProcessGroup;
use anyhow::{bail, Result};
use std::sync::Arc;
use tch::{nn::VarStore, Kind, Tensor};

/// Names of the buffers that DDP broadcasts every step (BatchNorm's running statistics).
fn is_step_buffer(name: &str) -> bool {
    name.ends_with("running_mean") || name.ends_with("running_var")
}

pub struct Ddp {
    pub pg: Arc<ProcessGroup>,
    bucket_bytes: usize,
}

impl Ddp {
    pub fn new(pg: Arc<ProcessGroup>, bucket_mb: f64) -> Self {
        Self {
            pg,
            bucket_bytes: (bucket_mb * 1024.0 * 1024.0).max(1.0) as usize,
        }
    }

    pub fn rank(&self) -> usize {
        self.pg.rank
    }

    pub fn world(&self) -> usize {
        self.pg.world
    }

    /// Every variable of the store (parameters, frozen ones, buffers) set to rank 0's.
    pub fn broadcast_state(&self, vs: &VarStore) -> Result<()> {
        let vars = sorted(vs, |_| true);
        self.bucketed(&vars, |flat| self.pg.broadcast(flat, 0))
    }

    /// BatchNorm's running statistics set to rank 0's (DDP's `broadcast_buffers`).
    pub fn broadcast_buffers(&self, vs: &VarStore) -> Result<()> {
        let vars = sorted(vs, is_step_buffer);
        self.bucketed(&vars, |flat| self.pg.broadcast(flat, 0))
    }

    /// The gradients of `params` replaced by their mean over the ranks. Every rank must hold
    /// gradients for the same parameters ([`Ddp::mean_scalars`] checks the count first).
    pub fn average_gradients<'a>(&self, params: impl Iterator<Item = &'a Tensor>) -> Result<()> {
        let grads: Vec<Tensor> = params.map(|p| p.grad()).filter(|g| g.defined()).collect();
        let world = self.world() as f64;
        self.bucketed(&grads, |flat| {
            self.pg.all_reduce_sum(flat)?;
            let _ = flat.shallow_clone().g_div_scalar_(world);
            Ok(())
        })
    }

    /// The mean over the ranks of each value (losses, sample counts, flags).
    pub fn mean_scalars(&self, values: &[f64]) -> Result<Vec<f64>> {
        let t = Tensor::from_slice(values).to_kind(Kind::Double);
        self.pg.all_reduce_sum(&t)?;
        let sum = Vec::<f64>::try_from(&t)?;
        Ok(sum.iter().map(|v| v / self.world() as f64).collect())
    }

    /// Run `op` on flat buckets of at most `bucket_bytes` (tensors of one dtype and device per
    /// bucket, in order), writing the result back into the tensors.
    fn bucketed(&self, tensors: &[Tensor], op: impl Fn(&Tensor) -> Result<()>) -> Result<()> {
        let _guard = tch::no_grad_guard();
        let mut start = 0;
        while start < tensors.len() {
            let (kind, dev) = (tensors[start].kind(), tensors[start].device());
            let mut end = start;
            let mut bytes = 0usize;
            while end < tensors.len()
                && tensors[end].kind() == kind
                && tensors[end].device() == dev
                && (end == start || bytes + nbytes(&tensors[end]) <= self.bucket_bytes)
            {
                bytes += nbytes(&tensors[end]);
                end += 1;
            }
            let part = &tensors[start..end];
            let flat = Tensor::cat(&part.iter().map(|t| t.reshape([-1])).collect::<Vec<_>>(), 0);
            op(&flat)?;
            let mut off = 0;
            for t in part {
                let n = t.numel() as i64;
                t.shallow_clone().copy_(&flat.narrow(0, off, n).view_as(t));
                off += n;
            }
            start = end;
        }
        Ok(())
    }
}

fn nbytes(t: &Tensor) -> usize {
    t.numel() * t.kind().elt_size_in_bytes()
}

fn sorted(vs: &VarStore, keep: impl Fn(&str) -> bool) -> Vec<Tensor> {
    let mut vars: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .filter(|(n, _)| keep(n))
        .collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars.into_iter().map(|(_, t)| t).collect()
}

/// Fail unless every rank holds gradients for the same number of parameters.
pub fn check_same_gradients(local: usize, mean: f64) -> Result<()> {
    if (mean - local as f64).abs() > 1e-9 {
        bail!(
            "the ranks hold gradients for different parameters ({local} here, {mean:.2} on average): \
             a data-dependent branch left parameters unused on some ranks"
        );
    }
    Ok(())
}
