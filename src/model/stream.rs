//! The streaming split at run time (docs/architecture.md, "Streaming"): every frame is encoded
//! once ([`Forecaster::encode_frames`]) and its features reused by every window that contains
//! it; only the temporal module, the forecaster and the decoders ([`Forecaster::forward_encoded`])
//! run per window.
//!
//! - [`FrameRing`]: the features of the last k frames of a video (`pdcast stream`).
//! - [`FeatureCache`]: features keyed by the frame's content, for batches of windows that share
//!   frames (`pdcast eval`, where consecutive validation anchors overlap in k − 1 frames).
//!
//! Both are inference tools: a frame's features are batch-independent only in eval mode.
use crate::model::task::{Forecaster, HorizonOutputs};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::hash::{Hash, Hasher};
use tch::{Device, Kind, Tensor};

/// Per-frame features of the last `k` frames, oldest first.
#[derive(Debug)]
pub struct FrameRing {
    k: usize,
    frames: VecDeque<Vec<Tensor>>,
}

impl FrameRing {
    pub fn new(k: usize) -> Self {
        Self {
            k,
            frames: VecDeque::with_capacity(k + 1),
        }
    }

    /// Adds the features of the newest frame (per map `[C_i, H_i, W_i]` or `[1, C_i, H_i, W_i]`),
    /// dropping the oldest once k are held.
    pub fn push(&mut self, feats: Vec<Tensor>) {
        let feats = feats
            .into_iter()
            .map(|f| if f.dim() == 4 { f.squeeze_dim(0) } else { f })
            .collect();
        self.frames.push_back(feats);
        while self.frames.len() > self.k {
            self.frames.pop_front();
        }
    }

    /// Whether a whole window (k frames) is held.
    pub fn is_full(&self) -> bool {
        self.frames.len() == self.k
    }

    /// The window as `forward_encoded` reads it: per map `[1, k, C_i, H_i, W_i]`, oldest first.
    pub fn window(&self) -> Vec<Tensor> {
        let maps = self.frames.front().map_or(0, Vec::len);
        (0..maps)
            .map(|i| {
                let per: Vec<&Tensor> = self.frames.iter().map(|f| &f[i]).collect();
                Tensor::stack(&per, 0).unsqueeze(0)
            })
            .collect()
    }

    /// Forecast from the held window (eval mode, no graph).
    pub fn forecast(
        &self,
        model: &dyn Forecaster,
        horizons: &[i64],
    ) -> BTreeMap<i64, HorizonOutputs> {
        tch::no_grad(|| model.forward_encoded(&self.window(), horizons, false))
    }
}

/// Content key of one frame `[3, H, W]`: a hash of its shape and f32 pixels.
fn frame_key(frame: &Tensor) -> u64 {
    let px: Vec<f32> = frame
        .to_device(Device::Cpu)
        .to_kind(Kind::Float)
        .flatten(0, -1)
        .try_into()
        .unwrap_or_default();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    frame.size().hash(&mut h);
    for v in px {
        v.to_bits().hash(&mut h);
    }
    h.finish()
}

/// Encoder features of recently seen frames, keyed by content (a frame that reappears, in
/// another window of the same batch or of the next batch, is encoded once). After each call
/// only the frames of that call are kept, which is what consecutive windows of one sequence
/// need.
#[derive(Debug, Default)]
pub struct FeatureCache {
    map: HashMap<u64, Vec<Tensor>>,
    /// frames served from the cache / encoded, over all calls
    pub hits: usize,
    pub misses: usize,
}

impl FeatureCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// Per-frame features of a batch of windows, each distinct frame encoded once.
    ///
    /// # Shapes
    /// `frames` `[B, T, 3, H, W]` -> per map `[B, T, C_i, H_i, W_i]` (what `forward_encoded` reads)
    pub fn encode(&mut self, model: &dyn Forecaster, frames: &Tensor) -> Vec<Tensor> {
        let _g = tch::no_grad_guard();
        let (b, t) = (frames.size()[0], frames.size()[1]);
        let keys: Vec<u64> = (0..b * t)
            .map(|i| frame_key(&frames.get(i / t).get(i % t)))
            .collect();
        let mut missing: Vec<(u64, i64)> = vec![];
        for (i, &k) in keys.iter().enumerate() {
            if self.map.contains_key(&k) || missing.iter().any(|m| m.0 == k) {
                self.hits += 1;
            } else {
                missing.push((k, i as i64));
            }
        }
        if !missing.is_empty() {
            self.misses += missing.len();
            let idx: Vec<i64> = missing.iter().map(|m| m.1).collect();
            let idx = Tensor::from_slice(&idx).to_device(frames.device());
            let new = frames.flatten(0, 1).index_select(0, &idx); // [M, 3, H, W]
            let feats = model.encode_frames(&new, false);
            for (j, (k, _)) in missing.iter().enumerate() {
                let one = feats.iter().map(|f| f.get(j as i64)).collect();
                self.map.insert(*k, one);
            }
        }
        let maps = self.map.get(&keys[0]).map_or(0, Vec::len);
        let out = (0..maps)
            .map(|m| {
                let per: Vec<&Tensor> = keys.iter().map(|k| &self.map[k][m]).collect();
                Tensor::stack(&per, 0).unflatten(0, [b, t])
            })
            .collect();
        self.map.retain(|k, _| keys.contains(k));
        out
    }

    /// Forecast a batch of windows through the cache (eval mode, no graph).
    pub fn forecast(
        &mut self,
        model: &dyn Forecaster,
        frames: &Tensor,
        horizons: &[i64],
    ) -> BTreeMap<i64, HorizonOutputs> {
        let feats = self.encode(model, frames);
        tch::no_grad(|| model.forward_encoded(&feats, horizons, false))
    }
}
