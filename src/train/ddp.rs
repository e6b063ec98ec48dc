//! Data parallelism as PyTorch's DistributedDataParallel does it, on a c10d [`ProcessGroup`]:
//! the state broadcast from rank 0 at start and on resume, BatchNorm buffers broadcast from rank 0
//! before every step, gradients summed over the ranks in flat buckets and divided by the world
//! size (before clipping, so the clipped norm is the global one), per-step scalars averaged.
//! Which rank writes what, and how the data is sharded, is in the trainer and the loader.
use crate::dist::ProcessGroup;
use anyhow::{bail, Result};
use std::sync::Arc;
use std::time::{Duration, Instant};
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
    /// gradients for the same parameters ([`check_same_gradients`] checks that first).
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
        let sum = self.sum_scalars(values)?;
        Ok(sum.iter().map(|v| v / self.world() as f64).collect())
    }

    /// The sum over the ranks of each value (f64: exact for integers below 2^53).
    pub fn sum_scalars(&self, values: &[f64]) -> Result<Vec<f64>> {
        let t = Tensor::from_slice(values).to_kind(Kind::Double);
        self.pg.all_reduce_sum(&t)?;
        Ok(Vec::<f64>::try_from(&t)?)
    }

    /// Fail, on every rank, unless all ranks hold the same value of each of `facts` (name,
    /// value; a value may be a long list, one item per line). Each rank posts its values to
    /// the rendezvous store and reads every other rank's; the error names the ranks and what
    /// differs (for lists, the items some ranks lack), instead of a misaligned bucket or a hang
    /// in a later collective. Rank 0 returns last, once every rank has read the values.
    pub fn check_agreement(&self, what: &str, facts: &[(&str, String)]) -> Result<()> {
        let (me, world) = (self.rank(), self.world());
        for (k, (_, v)) in facts.iter().enumerate() {
            post_text(&self.pg, &format!("agree/{what}/{k}/{me}"), v)?;
        }
        let mut problems = vec![];
        for (k, (name, mine)) in facts.iter().enumerate() {
            let all: Vec<String> = (0..world)
                .map(|r| match r == me {
                    true => Ok(mine.clone()),
                    false => fetch_text(&self.pg, &format!("agree/{what}/{k}/{r}")),
                })
                .collect::<Result<_>>()?;
            if all.iter().any(|v| v != &all[0]) {
                problems.push(format!("{name}: {}", describe_difference(&all)));
            }
        }
        // rank 0 hosts the store: it returns (and may exit on the error below) only after
        // every rank has read all it needs, or a rank that reads more slowly would see the
        // store close instead of the disagreement
        let read = |r: usize| format!("agree/{what}/read/{r}");
        match me {
            0 => {
                for r in 1..world {
                    fetch_text(&self.pg, &read(r))?;
                }
            }
            _ => post_text(&self.pg, &read(me), "1")?,
        }
        if !problems.is_empty() {
            bail!(
                "rank {me}: the {world} ranks disagree {what}: {}",
                problems.join("; ")
            );
        }
        Ok(())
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

/// Longest piece of a text one store value holds (the shim reads values into 256 bytes).
const CHUNK: usize = 200;

/// Post `text` under `key` as `key/n` (the number of pieces) and `key/<i>` pieces.
fn post_text(pg: &ProcessGroup, key: &str, text: &str) -> Result<()> {
    let bytes = text.as_bytes();
    let mut pieces = vec![];
    let mut start = 0;
    while start < bytes.len() {
        let mut end = (start + CHUNK).min(bytes.len());
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        pieces.push(&text[start..end]);
        start = end;
    }
    for (i, p) in pieces.iter().enumerate() {
        pg.store_set(&format!("{key}/{i}"), p)?;
    }
    pg.store_set(&format!("{key}/n"), &pieces.len().to_string())
}

/// Wait (up to the group's timeout) for another rank's [`post_text`] of `key`.
fn fetch_text(pg: &ProcessGroup, key: &str) -> Result<String> {
    let t0 = Instant::now();
    let n: usize = loop {
        if let Some(v) = pg.store_try_get(&format!("{key}/n"))? {
            break v.parse()?;
        }
        if t0.elapsed() > pg.timeout {
            bail!(
                "no answer for `{key}` within the {:.0} s timeout (a rank died or hangs)",
                pg.timeout.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut text = String::new();
    for i in 0..n {
        text += &pg
            .store_try_get(&format!("{key}/{i}"))?
            .ok_or_else(|| anyhow::anyhow!("`{key}` piece {i} missing"))?;
    }
    Ok(text)
}

/// What differs between the ranks' values (index = rank): one-line values by rank, lists by
/// count and the items that some ranks lack.
fn describe_difference(all: &[String]) -> String {
    let lists: Vec<Vec<&str>> = all.iter().map(|v| v.lines().collect()).collect();
    if lists.iter().all(|l| l.len() <= 1) {
        let by_rank: Vec<String> = all
            .iter()
            .enumerate()
            .map(|(r, v)| format!("rank {r} {v}"))
            .collect();
        return by_rank.join(", ");
    }
    let counts: Vec<String> = lists
        .iter()
        .enumerate()
        .map(|(r, l)| format!("rank {r} {}", l.len()))
        .collect();
    let mut union: Vec<&str> = lists.iter().flatten().copied().collect();
    union.sort_unstable();
    union.dedup();
    let mut lacks = vec![];
    for item in union {
        let without: Vec<String> = (0..lists.len())
            .filter(|&r| !lists[r].contains(&item))
            .map(|r| r.to_string())
            .collect();
        if !without.is_empty() {
            lacks.push(format!("`{item}` not on rank {}", without.join(", ")));
        }
    }
    let shown = lacks.len().min(6);
    let more = match lacks.len() - shown {
        0 => String::new(),
        n => format!(" and {n} more"),
    };
    format!(
        "{} ({}{more})",
        counts.join(", "),
        lacks[..shown].join(", ")
    )
}

/// A 64-bit FNV-1a hash of `text`, as three 21-bit integers (each exact in f64, and so are
/// their squares and the sums of those over any world size that c10d allows).
pub fn hash_parts(text: &str) -> [f64; 3] {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    [0, 21, 42].map(|s| ((h >> s) & 0x1f_ffff) as f64)
}

/// Whether a value was the same on every rank, from its sum and the sum of its squares over
/// the ranks: all equal iff world · Σx² = (Σx)² (Cauchy–Schwarz), exact for the integers of
/// [`hash_parts`] and parameter counts.
pub fn same_everywhere(sum: f64, sum_sq: f64, world: usize) -> bool {
    world as f64 * sum_sq == sum * sum
}

/// Fail unless every rank holds gradients for the same parameters: `local` of them here, and
/// per value of (count, name-hash parts) its sum and sum of squares over the ranks.
pub fn check_same_gradients(local: usize, sums: &[(f64, f64)], world: usize) -> Result<()> {
    if sums.iter().any(|&(s, q)| !same_everywhere(s, q, world)) {
        bail!(
            "the ranks hold gradients for different parameters ({local} here, {:.2} on average, \
             or the same number with other names): a data-dependent branch left parameters \
             unused on some ranks",
            sums[0].0 / world as f64
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_of_squares_tell_unequal_ranks_apart() {
        let check = |xs: &[f64]| {
            let s: f64 = xs.iter().sum();
            let q: f64 = xs.iter().map(|x| x * x).sum();
            same_everywhere(s, q, xs.len())
        };
        assert!(check(&[10.0, 10.0, 10.0]));
        // the mean of 10, 11 and 12 is 11: a mean-only check passed this
        assert!(!check(&[10.0, 11.0, 12.0]));
        assert!(!check(&[11.0, 10.0, 12.0]));
        let h = hash_parts("a.weight\nb.bias");
        assert!(h
            .iter()
            .all(|&p| p < (1u64 << 21) as f64 && p.fract() == 0.0));
        let g = hash_parts("a.weight\nc.bias");
        assert_ne!(h, g);
        // the largest parts over 8 ranks stay exact: 8 · (2^21)^2 < 2^53
        let big = ((1u64 << 21) - 1) as f64;
        assert!(check(&[big; 8]));
        assert!(!check(&[big, big - 1.0, big, big, big, big, big, big]));
        // 3 ranks holding 10 parameters each, with the same names: fine
        let pairs = [(30.0, 300.0), (3.0 * h[0], 3.0 * h[0] * h[0])];
        assert!(check_same_gradients(10, &pairs, 3).is_ok());
        // 10, 11 and 12: Σ 33, Σx² 365
        assert!(check_same_gradients(11, &[(33.0, 365.0)], 3).is_err());
        // the same count, other names: the hash part differs on one rank
        let names = [
            (30.0, 300.0),
            (2.0 * h[0] + g[0], 2.0 * h[0] * h[0] + g[0] * g[0]),
        ];
        assert_eq!(check_same_gradients(10, &names, 3).is_err(), h[0] != g[0]);
    }

    #[test]
    fn differences_name_ranks_and_missing_items() {
        let one = describe_difference(&["50".into(), "50".into(), "40".into()]);
        assert_eq!(one, "rank 0 50, rank 1 50, rank 2 40");
        let lists = ["a\nb".to_string(), "a\nb\nc".into(), "a".into()];
        let d = describe_difference(&lists);
        assert!(d.starts_with("rank 0 2, rank 1 3, rank 2 1"), "{d}");
        assert!(
            d.contains("`b` not on rank 2") && d.contains("`c` not on rank 0, 2"),
            "{d}"
        );
    }
}
