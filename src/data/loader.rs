//! Deterministic, resumable, threaded data loader with a bounded prefetch queue.
//!
//! The order of an epoch is a pure function of `(seed, epoch)`: samples are shuffled within their
//! group (a group = samples that can share a batch, e.g. one dataset at one resolution), cut into
//! batches, and the batches are shuffled. Each draw gets its own augmentation seeds derived from
//! `(seed, epoch, batch, slot)`, so the same position always yields the same sample, whatever the
//! number of workers. The loader's resumable state is just [`LoaderState`] (epoch, next batch).
//!
//! Workers decode into plain Rust memory (`Dataset::Sample`); tensors are built by the consumer
//! (tch tensors are not `Sync`, and torch ops on worker threads would oversubscribe the CPU).

use anyhow::{anyhow, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// Seeds handed to `Dataset::get` for one draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Draw {
    /// per-sample seed (flip, colour jitter, ...)
    pub sample_seed: u64,
    /// shared by every sample of the batch (e.g. the multi-scale crop size, so a batch stacks)
    pub batch_seed: u64,
}

/// A source of samples: index -> one decoded, augmented sample in plain memory.
pub trait Dataset: Send + Sync + 'static {
    type Sample: Send + 'static;
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Samples with the same group id may share a batch (same dataset / resolution).
    fn group(&self, _index: usize) -> usize {
        0
    }
    /// Decode and augment sample `index`; errors name the offending file.
    fn get(&self, index: usize, draw: Draw) -> Result<Self::Sample>;
}

/// Where the loader stands: the resumable data-order state saved in checkpoints.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LoaderState {
    pub epoch: u64,
    /// index of the next batch within the epoch's plan
    pub batch: u64,
}

/// splitmix64: a cheap, well-mixed hash to derive independent seeds from counters.
pub fn mix_seed(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed derived from a base seed and a list of counters.
pub fn derive_seed(base: u64, parts: &[u64]) -> u64 {
    parts
        .iter()
        .fold(mix_seed(base), |acc, &p| mix_seed(acc ^ p))
}

/// The batches of one epoch, as dataset indices.
pub fn epoch_plan<D: Dataset + ?Sized>(
    ds: &D,
    batch_size: usize,
    shuffle: bool,
    drop_last: bool,
    seed: u64,
    epoch: u64,
) -> Vec<Vec<usize>> {
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for i in 0..ds.len() {
        groups.entry(ds.group(i)).or_default().push(i);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, &[epoch, 0x0DE5]));
    let mut batches = Vec::new();
    for (_, mut idx) in groups {
        if shuffle {
            idx.shuffle(&mut rng);
        }
        for chunk in idx.chunks(batch_size.max(1)) {
            if chunk.len() == batch_size || !drop_last {
                batches.push(chunk.to_vec());
            }
        }
    }
    if shuffle {
        batches.shuffle(&mut rng);
    }
    batches
}

/// Loader settings.
#[derive(Debug, Clone)]
pub struct LoaderOptions {
    pub batch_size: usize,
    pub shuffle: bool,
    pub drop_last: bool,
    pub seed: u64,
    pub workers: usize,
    /// batches decoded ahead of the consumer
    pub prefetch: usize,
    /// this process's part of every batch when several ranks train together
    pub shard: Shard,
}

/// One rank's part of each batch (DistributedSampler's role): the epoch is planned in global
/// batches of `batch_size × world` samples, the same on every rank (same seed), and rank r takes
/// slots `[r·batch_size, (r+1)·batch_size)` of each. The shards are disjoint, every global batch
/// is full (drop-last), and each sample's augmentation seed is that of its global slot, so N
/// ranks of batch b see exactly the samples, and the augmentations, of one rank of batch N·b.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub rank: usize,
    pub world: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Self { rank: 0, world: 1 }
    }
}

type Job = (u64, usize, usize, Draw);
type Done<S> = (u64, usize, Result<S>);

/// An epoch being decoded by the worker pool; yields batches in plan order.
pub struct EpochIter<S: Send + 'static> {
    results: Receiver<Done<S>>,
    tokens: SyncSender<()>,
    pending: BTreeMap<u64, Vec<Option<S>>>,
    sizes: Vec<usize>,
    next: u64,
    end: u64,
    handles: Vec<JoinHandle<()>>,
}

/// The loader: start an epoch at any batch position and iterate its batches.
pub struct Loader<D: Dataset> {
    ds: Arc<D>,
    opts: LoaderOptions,
}

impl<D: Dataset> Loader<D> {
    pub fn new(ds: Arc<D>, opts: LoaderOptions) -> Self {
        assert!(
            opts.shard.world <= 1 || opts.drop_last,
            "a sharded loader needs drop_last (every rank must get a full batch)"
        );
        Self { ds, opts }
    }

    pub fn dataset(&self) -> &Arc<D> {
        &self.ds
    }

    /// Batches decoded ahead of the consumer.
    pub fn prefetch(&self) -> usize {
        self.opts.prefetch.max(1)
    }

    /// Samples of one global batch (all ranks together).
    fn global_batch(&self) -> usize {
        self.opts.batch_size * self.opts.shard.world.max(1)
    }

    /// Number of batches in one epoch.
    pub fn batches_per_epoch(&self) -> usize {
        epoch_plan(
            &*self.ds,
            self.global_batch(),
            false,
            self.opts.drop_last,
            0,
            0,
        )
        .len()
    }

    /// Decode epoch `state.epoch` from batch `state.batch` on.
    pub fn epoch(&self, state: LoaderState) -> EpochIter<D::Sample> {
        let o = &self.opts;
        let global = epoch_plan(
            &*self.ds,
            self.global_batch(),
            o.shuffle,
            o.drop_last,
            o.seed,
            state.epoch,
        );
        // this rank's slots of each global batch, with their global slot numbers
        let first = o.shard.rank * o.batch_size;
        let plan: Vec<Vec<(usize, usize)>> = global
            .iter()
            .map(|b| {
                b.iter()
                    .copied()
                    .enumerate()
                    .skip(first)
                    .take(o.batch_size)
                    .collect()
            })
            .collect();
        let sizes: Vec<usize> = plan.iter().map(|b| b.len()).collect();
        let end = plan.len() as u64;
        let workers = o.workers.max(1);
        let (job_tx, job_rx) = mpsc::sync_channel::<Job>(o.batch_size.max(1) * 2);
        let job_rx = Arc::new(Mutex::new(job_rx));
        let (res_tx, res_rx) = mpsc::channel::<Done<D::Sample>>();
        // one token per batch in flight: the producer blocks when `prefetch` batches are queued
        let (tok_tx, tok_rx) = mpsc::sync_channel::<()>(o.prefetch.max(1));
        let mut handles = Vec::new();
        for _ in 0..workers {
            let (rx, tx, ds) = (job_rx.clone(), res_tx.clone(), self.ds.clone());
            handles.push(std::thread::spawn(move || loop {
                // the lock is held only to take the next job
                let job = { rx.lock().map(|r| r.recv()) };
                let Ok(Ok((b, slot, index, draw))) = job else {
                    break;
                };
                // A panic while decoding one sample must not leave the consumer waiting for a
                // result that never comes: it becomes that sample's error.
                let got =
                    crate::util::catch_panic(&format!("sample {index}: loader worker"), || {
                        ds.get(index, draw)
                    });
                if tx.send((b, slot, got)).is_err() {
                    break;
                }
            }));
        }
        let (seed, epoch) = (o.seed, state.epoch);
        let start = state.batch.min(end);
        handles.push(std::thread::spawn(move || {
            for b in start..end {
                if tok_rx.recv().is_err() {
                    return;
                }
                let batch_seed = derive_seed(seed, &[epoch, b, 0xBA7C]);
                for (slot, &(global_slot, index)) in plan[b as usize].iter().enumerate() {
                    let sample_seed = derive_seed(seed, &[epoch, b, global_slot as u64, 0x5A]);
                    let draw = Draw {
                        sample_seed,
                        batch_seed,
                    };
                    if job_tx.send((b, slot, index, draw)).is_err() {
                        return;
                    }
                }
            }
        }));
        for _ in 0..o.prefetch.max(1) {
            let _ = tok_tx.try_send(());
        }
        EpochIter {
            results: res_rx,
            tokens: tok_tx,
            pending: BTreeMap::new(),
            sizes,
            next: start,
            end,
            handles,
        }
    }
}

impl<S: Send + 'static> EpochIter<S> {
    /// The position of the batch that `next()` will return.
    pub fn position(&self) -> u64 {
        self.next
    }
}

impl<S: Send + 'static> Iterator for EpochIter<S> {
    type Item = Result<Vec<S>>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.end {
            return None;
        }
        let b = self.next;
        let want = self.sizes[b as usize];
        loop {
            if let Some(v) = self.pending.get(&b) {
                if v.iter().all(|s| s.is_some()) {
                    let v = self.pending.remove(&b).unwrap_or_default();
                    self.next += 1;
                    let _ = self.tokens.try_send(());
                    return Some(Ok(v.into_iter().flatten().collect()));
                }
            }
            let (rb, slot, res) = match self.results.recv() {
                Ok(r) => r,
                Err(_) => return Some(Err(anyhow!("data loader workers stopped unexpectedly"))),
            };
            match res {
                Ok(s) => {
                    let size = self.sizes[rb as usize];
                    let entry = self
                        .pending
                        .entry(rb)
                        .or_insert_with(|| (0..size).map(|_| None).collect());
                    entry[slot] = Some(s);
                }
                Err(e) => {
                    self.next = self.end;
                    return Some(Err(e));
                }
            }
            debug_assert!(want > 0);
        }
    }
}

impl<S: Send + 'static> Drop for EpochIter<S> {
    fn drop(&mut self) {
        // Closing our channel ends the producer; workers then see a closed job queue.
        let (dead_tx, _) = mpsc::sync_channel(1);
        drop(std::mem::replace(&mut self.tokens, dead_tx));
        while self.results.try_recv().is_ok() {}
        let (_, dead_rx) = mpsc::channel();
        drop(std::mem::replace(&mut self.results, dead_rx));
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Counting(usize);
    impl Dataset for Counting {
        type Sample = (usize, u64);
        fn len(&self) -> usize {
            self.0
        }
        fn group(&self, index: usize) -> usize {
            index % 2
        }
        fn get(&self, index: usize, draw: Draw) -> Result<Self::Sample> {
            Ok((index, draw.sample_seed))
        }
    }

    fn opts(workers: usize) -> LoaderOptions {
        LoaderOptions {
            batch_size: 3,
            shuffle: true,
            drop_last: true,
            seed: 7,
            workers,
            prefetch: 2,
            shard: Shard::default(),
        }
    }

    #[test]
    fn order_is_deterministic_and_independent_of_workers() {
        let ds = Arc::new(Counting(20));
        let a: Vec<_> = Loader::new(ds.clone(), opts(1))
            .epoch(LoaderState::default())
            .map(|b| b.unwrap())
            .collect();
        let b: Vec<_> = Loader::new(ds, opts(4))
            .epoch(LoaderState::default())
            .map(|b| b.unwrap())
            .collect();
        assert_eq!(a, b);
        // groups never mix inside a batch; 10 per group -> 3 full batches each
        assert_eq!(a.len(), 6);
        for batch in &a {
            assert!(batch.iter().all(|(i, _)| i % 2 == batch[0].0 % 2));
        }
    }

    #[test]
    fn resume_mid_epoch_gives_the_same_tail() {
        let ds = Arc::new(Counting(20));
        let l = Loader::new(ds, opts(2));
        let full: Vec<_> = l
            .epoch(LoaderState { epoch: 3, batch: 0 })
            .map(|b| b.unwrap())
            .collect();
        let tail: Vec<_> = l
            .epoch(LoaderState { epoch: 3, batch: 4 })
            .map(|b| b.unwrap())
            .collect();
        assert_eq!(&full[4..], &tail[..]);
        let other: Vec<_> = l
            .epoch(LoaderState { epoch: 4, batch: 0 })
            .map(|b| b.unwrap())
            .collect();
        assert_ne!(full, other);
    }

    #[test]
    fn errors_surface_and_dropping_early_does_not_hang() {
        struct Failing;
        impl Dataset for Failing {
            type Sample = ();
            fn len(&self) -> usize {
                8
            }
            fn get(&self, index: usize, _: Draw) -> Result<()> {
                if index == 5 {
                    Err(anyhow!("broken.png: truncated"))
                } else {
                    Ok(())
                }
            }
        }
        let l = Loader::new(
            Arc::new(Failing),
            LoaderOptions {
                batch_size: 1,
                shuffle: false,
                drop_last: false,
                seed: 0,
                workers: 2,
                prefetch: 2,
                shard: Shard::default(),
            },
        );
        let got: Vec<_> = l.epoch(LoaderState::default()).collect();
        assert!(got.iter().any(|r| r
            .as_ref()
            .is_err_and(|e| e.to_string().contains("broken.png"))));
        let mut it = l.epoch(LoaderState::default());
        assert!(it.next().is_some());
        drop(it);
    }

    #[test]
    fn shards_split_each_global_batch_with_its_seeds() {
        struct Seeds;
        impl Dataset for Seeds {
            type Sample = (usize, u64, u64);
            fn len(&self) -> usize {
                13
            }
            fn get(&self, index: usize, d: Draw) -> Result<(usize, u64, u64)> {
                Ok((index, d.sample_seed, d.batch_seed))
            }
        }
        let whole = Loader::new(
            Arc::new(Seeds),
            LoaderOptions {
                batch_size: 4,
                ..opts(2)
            },
        );
        let want: Vec<Vec<_>> = whole
            .epoch(LoaderState { epoch: 1, batch: 0 })
            .map(|b| b.unwrap())
            .collect();
        let parts: Vec<Vec<Vec<_>>> = (0..2)
            .map(|rank| {
                let o = LoaderOptions {
                    batch_size: 2,
                    shard: Shard { rank, world: 2 },
                    ..opts(1)
                };
                let l = Loader::new(Arc::new(Seeds), o);
                assert_eq!(l.batches_per_epoch(), 3);
                l.epoch(LoaderState { epoch: 1, batch: 0 })
                    .map(|b| b.unwrap())
                    .collect()
            })
            .collect();
        assert_eq!(want.len(), 3);
        for (b, w) in want.iter().enumerate() {
            let joined: Vec<_> = parts[0][b].iter().chain(&parts[1][b]).copied().collect();
            assert_eq!(&joined, w, "global batch {b}");
        }
    }

    #[test]
    fn a_panicking_worker_gives_an_error_not_a_hang() {
        struct Panicking;
        impl Dataset for Panicking {
            type Sample = ();
            fn len(&self) -> usize {
                6
            }
            fn get(&self, index: usize, _: Draw) -> Result<()> {
                if index == 2 {
                    panic!("index out of bounds in frame_000002.png");
                }
                Ok(())
            }
        }
        let o = LoaderOptions {
            batch_size: 1,
            shuffle: false,
            drop_last: false,
            ..opts(2)
        };
        let l = Loader::new(Arc::new(Panicking), o);
        let got: Vec<_> = l.epoch(LoaderState::default()).collect();
        // the epoch ends at the first error (as for a returned error), and it names the sample
        let (last, before) = got.split_last().expect("the epoch yields something");
        let err = last.as_ref().unwrap_err().to_string();
        assert!(
            err.contains("sample 2") && err.contains("frame_000002.png"),
            "{err}"
        );
        assert!(before.len() <= 2 && before.iter().all(|r| r.is_ok()));
    }
}
