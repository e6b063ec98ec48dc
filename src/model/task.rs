//! The training objective shared by every forecasting model (PDCast, [Depth + PS](+), CoDEPS(+),
//! Oracle): batch -> forward -> per-horizon losses (paper §IV); the engine's `Task` trait for it
//! is in `train/forecast.rs`.
//!
//! For every horizon Δ with weight w_Δ: photometric + smoothness on the disparities of t+Δ with
//! the neighbouring frames t+Δ±1 as sources and PoseNet poses, bootstrapped CE, centre MSE and
//! offset L1 on the panoptic targets of t+Δ, and the optional supervised depth term. The total is
//! `Σ_Δ w_Δ · (λ_pr·L_pr + λ_sm·L_sm + λ_sem·L_sem + 10·L_center + 0.1·L_offset)`; the logged
//! terms are the unweighted `Σ_Δ w_Δ · L` of each kind.
use crate::data::batch::Batch;
use crate::data::labels::LabelSet;
use crate::loss::{
    bootstrapped_cross_entropy, center_loss, multiscale_photometric_loss_grouped, offset_loss,
    supervised_depth_loss, InstanceReduction, LossConfig, Losses, PhotometricImages,
    PhotometricInputs, PhotometricLosses, PoseSource,
};
use crate::model::depth_decoder::disp_to_depth;
use crate::model::pose::{transformation_from_parameters, PoseInput, PoseNet};
use anyhow::{bail, Result};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use tch::{nn, Device, Kind, Tensor};

/// What a model predicts for one horizon, at the input resolution unless noted.
#[derive(Debug)]
pub struct HorizonOutputs {
    /// sigmoid disparities at scale s `[B, 1, H/2^s, W/2^s]`, s = 0..3
    pub disp: Vec<Tensor>,
    /// semantic logits `[B, C, H, W]`
    pub semantic: Tensor,
    /// centre heatmap `[B, 1, H, W]`
    pub center: Tensor,
    /// offsets (dy, dx) in pixels `[B, 2, H, W]`
    pub offset: Tensor,
}

/// What a forecaster's `forward_t` receives as `frames` (see [`model_frames`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FrameInput {
    /// the past frames I_{t-T+1..t}, `[B, T, 3, H, W]` oldest first (`Batch::images`); a model
    /// reading k < T frames uses the last k
    #[default]
    Past,
    /// the frames of the targets themselves, `[B, K, 3, H, W]`: entry j is I_{t+horizons[j]}
    /// (the Oracle, the tables' single-frame reference row)
    Targets,
}

/// A panoptic-depth forecaster: past frames -> outputs per horizon.
///
/// Callers (training, `eval`, `export`) build the `frames` argument with [`model_frames`] (or
/// call [`ForecastTask::forward`]), which honours [`Forecaster::input`].
pub trait Forecaster {
    /// k, the number of past frames it reads (1 for a model whose `input` is `Targets`)
    fn past_frames(&self) -> i64;
    /// (min, max) depth of its disparity -> depth conversion
    fn depth_range(&self) -> (f64, f64);
    /// The per-frame half of the streaming split (docs/architecture.md, "Streaming"): every frame
    /// of `frames` `[N, 3, H, W]` in [0, 1] on its own -> its encoder features, per map
    /// `[N, C_i, H_i, W_i]`. At inference a frame's features do not depend on the other frames of
    /// the batch, so `pdcast stream` and `eval` compute them once per frame and cache them.
    fn encode_frames(&self, frames: &Tensor, train: bool) -> Vec<Tensor>;
    /// The other half: the features of the frames `forward_t` reads, per map
    /// `[B, T, C_i, H_i, W_i]` (frame order as in `frames`) -> outputs for each Δ in `horizons`.
    fn forward_encoded(
        &self,
        feats: &[Tensor],
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, HorizonOutputs>;
    /// `frames` `[B, T, 3, H, W]` in [0, 1] (oldest first) -> outputs for each Δ in `horizons`:
    /// `forward_encoded(encode_frames(frames))`, all frames encoded in one batch. A model reading
    /// k < T past frames encodes the newest k.
    fn forward_t(
        &self,
        frames: &Tensor,
        horizons: &[i64],
        train: bool,
    ) -> BTreeMap<i64, HorizonOutputs> {
        let t = frames.size()[1];
        let k = self.past_frames();
        let frames = if self.input() == FrameInput::Past && t > k {
            frames.narrow(1, t - k, k)
        } else {
            frames.shallow_clone()
        };
        let n = frames.size()[1];
        // -1 keeps the batch size out of a TorchScript trace (export serves any batch)
        let feats: Vec<Tensor> = self
            .encode_frames(&frames.flatten(0, 1), train)
            .iter()
            .map(|f| f.unflatten(0, [-1, n]))
            .collect();
        self.forward_encoded(&feats, horizons, train)
    }
    /// which frames `forward_t` reads; the past frames unless a model says otherwise
    fn input(&self) -> FrameInput {
        FrameInput::Past
    }
    /// `model.forecast.reading_grad` of a model with PDCast's forecaster: the share of the
    /// forecast terms' gradient that the parts reading frame t keep (1: all of it, the default)
    fn forecast_reading_grad(&self) -> f64 {
        1.0
    }
}

/// The weights that decode frame t as well as the forecasts — the adapter and the decoders,
/// `adapter` / `depth_head` / `semantic_head` / `instance_head` anywhere in the name, under any
/// branch prefix — whose share of the forecast terms' gradient `model.forecast.reading_grad`
/// sets. (The encoder's and the spatio-temporal module's share is set at the forecaster's input.)
pub fn reading_weights(vs: &nn::VarStore) -> Vec<Tensor> {
    const READERS: [&str; 4] = ["adapter", "depth_head", "semantic_head", "instance_head"];
    let mut named: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .filter(|(k, _)| k.split('.').any(|seg| READERS.contains(&seg)))
        .collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    named.into_iter().map(|(_, t)| t).collect()
}

/// The `frames` argument of `model.forward_t(frames, horizons, ..)` for `batch`: the past frames,
/// or for a `FrameInput::Targets` model the frames t+Δ of `horizons` (any Δ whose frame the batch
/// holds, Δ = 0 included), stacked in `horizons` order.
///
/// # Shapes
/// -> `[B, T, 3, H, W]` (past) or `[B, K, 3, H, W]` (targets, K = `horizons.len()`)
pub fn model_frames(model: &dyn Forecaster, batch: &Batch, horizons: &[i64]) -> Result<Tensor> {
    match model.input() {
        FrameInput::Past => {
            // a model reading k of the T loaded past frames gets the newest k
            let (t, k) = (batch.images.size()[1], model.past_frames());
            if t < k {
                bail!("the model reads {k} past frames, the batch holds {t} (data.past_frames)");
            }
            Ok(batch.images.narrow(1, t - k, k))
        }
        FrameInput::Targets => {
            let mut idx = Vec::with_capacity(horizons.len());
            for &d in horizons {
                let Some(j) = batch.frame_offsets.iter().position(|&o| o == d) else {
                    bail!(
                        "horizon {d}: the batch holds no frame t+{d} (frame offsets {:?})",
                        batch.frame_offsets
                    );
                };
                idx.push(j as i64);
            }
            Ok(batch.frames.index_select(
                1,
                &Tensor::from_slice(&idx).to_device(batch.frames.device()),
            ))
        }
    }
}

/// ImageNet normalisation (timm / torchvision Swin and ResNet pretraining) of `[N, 3, H, W]` in [0, 1].
pub fn normalize_imagenet(x: &Tensor) -> Tensor {
    // scalar fills, not a host slice: a slice-made tensor is recorded as `zeros` by a TorchScript trace
    let opts = (Kind::Float, x.device());
    let per_channel =
        |v: [f64; 3]| Tensor::cat(&v.map(|c| Tensor::full([1], c, opts)), 0).view([1, 3, 1, 1]);
    let mean = per_channel([0.485, 0.456, 0.406]);
    let std = per_channel([0.229, 0.224, 0.225]);
    (x - mean) / std
}

/// (index into the distinct pairs, source before the target)
pub type PairUse = (usize, bool);

/// The distinct `[earlier, later]` frame-index pairs PoseNet runs on for `batch`'s photometric
/// sources, in first-use order, and for each target and source the pair it uses and whether the
/// source comes first (its transform is then inverted, Monodepth2's `predict_poses`).
pub fn pose_pairs(batch: &Batch) -> (Vec<(i64, i64)>, Vec<Vec<PairUse>>) {
    let off = |f: i64| batch.frame_offsets[f as usize];
    let mut pairs: Vec<(i64, i64)> = Vec::new();
    let uses = batch
        .targets
        .iter()
        .map(|t| {
            t.sources
                .iter()
                .map(|&s| {
                    let past = off(s) < off(t.frame);
                    let pair = if past { (s, t.frame) } else { (t.frame, s) };
                    let i = pairs.iter().position(|&p| p == pair).unwrap_or_else(|| {
                        pairs.push(pair);
                        pairs.len() - 1
                    });
                    (i, past)
                })
                .collect()
        })
        .collect();
    (pairs, uses)
}

/// A forecaster with its PoseNet and losses: the engine's view of a model.
pub struct ForecastTask {
    pub vs: nn::VarStore,
    pub model: Box<dyn Forecaster>,
    pub pose: PoseNet,
    pub loss: LossConfig,
    pub horizons: Vec<i64>,
    pub labels: LabelSet,
    pub pose_input: PoseInput,
    /// [`reading_weights`] when `model.forecast.reading_grad` < 1, else empty
    pub reading_weights: Vec<Tensor>,
    /// the optimiser step being taken (0-based; [`ForecastTask::set_step`]), which picks the
    /// loss weights ([`crate::loss::LossConfig::weights_at`])
    step: AtomicU64,
}

/// What a [`ForecastTask`] is trained on, from the run config's `loss`, `data` and `model`
/// sections (the composition root, `run.rs`, fills it).
pub struct Objective {
    pub loss: LossConfig,
    /// `data.horizons`
    pub horizons: Vec<i64>,
    /// `data.label_set`
    pub labels: LabelSet,
    /// `model.pose_input`
    pub pose_input: PoseInput,
}

/// A term accumulated over horizons.
#[derive(Default)]
struct Acc(Option<Tensor>);

impl Acc {
    fn add(&mut self, t: Tensor) {
        self.0 = Some(match self.0.take() {
            Some(a) => a + t,
            None => t,
        });
    }
    fn get(self, device: Device) -> Tensor {
        self.0
            .unwrap_or_else(|| Tensor::zeros([], (Kind::Float, device)))
    }
}

impl ForecastTask {
    /// The task of `model` and `pose` in `vs`, trained on `objective`.
    pub fn new(
        objective: Objective,
        vs: nn::VarStore,
        model: Box<dyn Forecaster>,
        pose: PoseNet,
    ) -> Result<Self> {
        let n = objective.horizons.len();
        for (key, weights) in [
            ("horizon_weights", &objective.loss.horizon_weights),
            (
                "panoptic_horizon_weights",
                &objective.loss.panoptic_horizon_weights,
            ),
        ] {
            if !weights.is_empty() && weights.len() != n {
                bail!(
                    "key `loss.{key}`: {} weights for {n} horizons",
                    weights.len()
                );
            }
        }
        let k = model.past_frames();
        if model.input() == FrameInput::Past {
            if let Some(h) = objective.horizons.iter().find(|&&h| h <= -k) {
                bail!(
                    "key `data.horizons`: the reading term Δ = {h} needs frame t{h}, and the \
                     model reads k = {k} past frames (t{:+}..t)",
                    1 - k
                );
            }
        }
        let reading_weights = match model.forecast_reading_grad() < 1.0 {
            true => reading_weights(&vs),
            false => vec![],
        };
        Ok(Self {
            reading_weights,
            vs,
            model,
            pose,
            loss: objective.loss,
            horizons: objective.horizons,
            labels: objective.labels,
            pose_input: objective.pose_input,
            step: AtomicU64::new(0),
        })
    }

    /// Set the optimiser step the next losses belong to (the trainer, before each step).
    pub fn set_step(&self, step: u64) {
        self.step.store(step, Ordering::Relaxed);
    }

    /// `loss.horizon_weights` entry of horizon Δ (listed in `data.horizons` order; a batch
    /// group may carry a subset of the horizons).
    fn horizon_weight(&self, horizon: i64) -> f64 {
        self.weight_of(&self.loss.horizon_weights, horizon)
    }

    /// `loss.panoptic_horizon_weights` entry of horizon Δ (`horizon_weights` when empty).
    fn panoptic_horizon_weight(&self, horizon: i64) -> f64 {
        match self.loss.panoptic_horizon_weights.is_empty() {
            true => self.horizon_weight(horizon),
            false => self.weight_of(&self.loss.panoptic_horizon_weights, horizon),
        }
    }

    fn weight_of(&self, weights: &[f64], horizon: i64) -> f64 {
        self.horizons
            .iter()
            .position(|&h| h == horizon)
            .and_then(|k| weights.get(k))
            .copied()
            .unwrap_or(1.0)
    }

    /// The exact poses T_{target→source} = inv(C_s)·C_t `[B, 4, 4]` from the batch's
    /// `cam_to_world` (already mirrored on flipped samples by the pipeline), indexed like
    /// [`ForecastTask::poses`]: the `loss.photometric.poses: exact` diagnostic.
    pub fn exact_poses(batch: &Batch) -> Result<Vec<Vec<Tensor>>> {
        let Some(c) = batch.cam_to_world.as_ref() else {
            bail!(
                "loss.photometric.poses: exact needs camera poses, and this dataset's samples \
                 have none (KITTI-360 data_poses/ or a synthetic tree)"
            );
        };
        Ok(batch
            .targets
            .iter()
            .map(|t| {
                let ct = c.select(1, t.frame);
                t.sources
                    .iter()
                    .map(|&s| c.select(1, s).inverse().matmul(&ct))
                    .collect()
            })
            .collect())
    }

    /// Poses T_{target->source} `[B, 4, 4]` for every photometric (target, source) frame pair of
    /// the batch, indexed `[k][j]` = horizon index k, source j. PoseNet sees the colour-jittered
    /// frames (Monodepth2's `color_aug`); the loss compares clean ones. Every distinct
    /// `[earlier, later]` input pair runs once, all in one PoseNet call: a pair serving two
    /// targets (t+0 with source t+1, t+1 with source t) gives both transforms, inverted for the
    /// target that comes later, as Monodepth2's `predict_poses` orients them.
    pub fn poses(&self, batch: &Batch, train: bool) -> Vec<Vec<Tensor>> {
        let norm = |x: &Tensor| match self.pose_input {
            PoseInput::Monodepth2 => (x - 0.45) / 0.225,
            PoseInput::Imagenet => normalize_imagenet(x),
        };
        let (pairs, uses) = pose_pairs(batch);
        if pairs.is_empty() {
            return uses.iter().map(|_| Vec::new()).collect();
        }
        let frames = norm(&batch.frames); // [B, F, 3, H, W]
        let input: Vec<Tensor> = pairs
            .iter()
            .map(|&(a, b)| Tensor::cat(&[frames.select(1, a), frames.select(1, b)], 1))
            .collect();
        let (aa, tr) = self.pose.pair_parameters(&Tensor::cat(&input, 0), train); // [P·B, 1, 3]
        let bsz = batch.frames.size()[0];
        uses.iter()
            .map(|u| {
                u.iter()
                    .map(|&(i, past)| {
                        let at = |x: &Tensor| x.narrow(0, i as i64 * bsz, bsz);
                        transformation_from_parameters(&at(&aa), &at(&tr), past)
                    })
                    .collect()
            })
            .collect()
    }

    /// Photometric and smoothness terms `[K']` of the horizon indices `ks` (targets with the
    /// same number of photometric sources), computed in one batched loss
    /// ([`multiscale_photometric_loss_grouped`]): the disparities, target frames, sources and
    /// poses of those horizons are stacked horizon-major on the batch dimension.
    pub fn photometric_terms(
        &self,
        batch: &Batch,
        ks: &[usize],
        disps: &[&[Tensor]],
        poses: &[Vec<Tensor>],
        noise: Option<&[Tensor]>,
    ) -> Result<(Tensor, Tensor)> {
        let pl = self.photometric_losses(batch, ks, disps, poses, noise)?;
        Ok((pl.photo, pl.smooth))
    }

    /// [`Self::photometric_terms`] with the auto-mask's selection per scale.
    pub fn photometric_losses(
        &self,
        batch: &Batch,
        ks: &[usize],
        disps: &[&[Tensor]],
        poses: &[Vec<Tensor>],
        noise: Option<&[Tensor]>,
    ) -> Result<PhotometricLosses> {
        let (min_d, max_d) = self.model.depth_range();
        let clean = self.loss.photometric_images == PhotometricImages::Clean;
        let frames = if clean { batch.clean() } else { &batch.frames };
        let cat = |ts: Vec<Tensor>| {
            if ts.len() == 1 {
                ts.into_iter().next().unwrap_or_else(|| unreachable!())
            } else {
                Tensor::cat(&ts, 0)
            }
        };
        let target = cat(ks
            .iter()
            .map(|&k| frames.select(1, batch.targets[k].frame))
            .collect());
        let stacked: Vec<Tensor> = (0..disps[0].len())
            .map(|s| cat(disps.iter().map(|d| d[s].shallow_clone()).collect()))
            .collect();
        // the smoothness images per scale: antialiased resizes, as Monodepth2's PIL resizes are
        // (a plain bilinear ×1/8 would alias)
        let scaled: Vec<Tensor> = stacked
            .iter()
            .map(|d| {
                let sz = d.size();
                target.internal_upsample_bilinear2d_aa([sz[2], sz[3]], false, None, None)
            })
            .collect();
        let n_src = batch.targets[ks[0]].sources.len();
        let sources: Vec<Tensor> = (0..n_src)
            .map(|j| {
                cat(ks
                    .iter()
                    .map(|&k| frames.select(1, batch.targets[k].sources[j]))
                    .collect())
            })
            .collect();
        let pose: Vec<Tensor> = (0..n_src)
            .map(|j| cat(ks.iter().map(|&k| poses[k][j].shallow_clone()).collect()))
            .collect();
        let g = ks.len() as i64;
        let (k_rep, inv_k_rep) = (batch.k.repeat([g, 1, 1]), batch.inv_k.repeat([g, 1, 1]));
        let inp = PhotometricInputs {
            disps: &stacked,
            target: &target,
            target_scaled: &scaled,
            sources: &sources,
            poses: &pose,
            k: &k_rep,
            inv_k: &inv_k_rep,
            min_depth: min_d,
            max_depth: max_d,
        };
        multiscale_photometric_loss_grouped(&inp, &self.loss.photometric, noise, g)
    }

    /// The model's outputs for every horizon of `batch` (its frames chosen by [`model_frames`]).
    pub fn forward(&self, batch: &Batch, train: bool) -> Result<BTreeMap<i64, HorizonOutputs>> {
        let horizons = batch.horizons();
        let frames = model_frames(self.model.as_ref(), batch, &horizons)?;
        Ok(self.model.forward_t(&frames, &horizons, train))
    }

    /// Forward and losses of one collated batch.
    pub fn losses(
        &self,
        batch: &Batch,
        train: bool,
    ) -> Result<(Losses, BTreeMap<i64, HorizonOutputs>)> {
        let out = self.forward(batch, train)?;
        let losses = self.losses_of(batch, &out, train)?;
        Ok((losses, out))
    }

    /// The losses of the model outputs `out` (of [`Self::forward`]) on `batch`: PoseNet and every
    /// term (the photometric one batched over horizons).
    pub fn losses_of(
        &self,
        batch: &Batch,
        out: &BTreeMap<i64, HorizonOutputs>,
        train: bool,
    ) -> Result<Losses> {
        let dev = batch.frames.device();
        let w = &self.loss.weights_at(self.step.load(Ordering::Relaxed));
        let (min_d, max_d) = self.model.depth_range();
        let nk = batch.targets.len();
        let zero = || Tensor::zeros([], (Kind::Float, dev));
        // per horizon index: photometric and smoothness terms (None: no sources / not used)
        let mut photo_k: Vec<Option<(Tensor, Tensor)>> = (0..nk).map(|_| None).collect();
        let (mut shares, mut share_n) = (Vec::new(), 0usize);
        if w.photo + w.smooth > 0.0 {
            let poses = match self.loss.photometric.poses {
                PoseSource::Posenet => self.poses(batch, train),
                PoseSource::Exact => Self::exact_poses(batch)?,
            };
            // horizons with the same number of sources share one batched loss
            let mut counts: Vec<usize> = batch.targets.iter().map(|t| t.sources.len()).collect();
            counts.sort_unstable();
            counts.dedup();
            for n in counts.into_iter().filter(|&n| n > 0) {
                let ks: Vec<usize> = (0..nk)
                    .filter(|&k| batch.targets[k].sources.len() == n)
                    .collect();
                let disps: Vec<&[Tensor]> = ks
                    .iter()
                    .map(|&k| out[&batch.targets[k].horizon].disp.as_slice())
                    .collect();
                let pl = self.photometric_losses(batch, &ks, &disps, &poses, None)?;
                // the share of full-resolution pixels where a warped source beat the identity
                let warped = pl.identity_selection[0]
                    .to_kind(Kind::Float)
                    .mean(Kind::Float);
                shares.push(warped * ks.len() as f64);
                share_n += ks.len();
                let (p, sm) = (pl.photo, pl.smooth);
                for (j, &k) in ks.iter().enumerate() {
                    photo_k[k] = Some((p.get(j as i64), sm.get(j as i64)));
                }
            }
        }
        let (mut photo, mut smooth, mut sem, mut cen, mut off, mut dep) = (
            Acc::default(),
            Acc::default(),
            Acc::default(),
            Acc::default(),
            Acc::default(),
            Acc::default(),
        );
        let (mut total, mut forecast) = (Acc::default(), Acc::default());
        for (k, t) in batch.targets.iter().enumerate() {
            let o = &out[&t.horizon];
            let hw = self.horizon_weight(t.horizon);
            let pw = self.panoptic_horizon_weight(t.horizon);
            // this horizon's depth terms (weight hw) and panoptic terms (weight pw)
            let (mut tot, mut pan) = (zero(), zero());
            if let Some((pl, sm)) = &photo_k[k] {
                tot = tot + pl * w.photo + sm * w.smooth;
                photo.add(pl * hw);
                smooth.add(sm * hw);
            }
            if let Some(p) = &t.panoptic {
                let ls = bootstrapped_cross_entropy(
                    &o.semantic,
                    &p.semantic,
                    Some(&p.semantic_weights),
                    &self.loss.hard_pixel_mining.for_horizon(t.horizon),
                )?;
                let weighted = self.loss.instance_reduction == InstanceReduction::Weighted;
                let lc = center_loss(&o.center, &p.center, weighted.then_some(&p.center_weights))?;
                let lo = offset_loss(&o.offset, &p.offset, weighted.then_some(&p.offset_weights))?;
                pan = pan + &ls * w.sem + &lc * w.center + &lo * w.offset;
                sem.add(&ls * pw);
                cen.add(&lc * pw);
                off.add(&lo * pw);
            }
            if w.supervised_depth_on() {
                let depth = disp_to_depth(&o.disp[0], min_d, max_d).1;
                let ld = supervised_depth_loss(&depth, &t.depth, w.supervised_depth_kind)?;
                tot = &tot + &ld * w.supervised_depth;
                dep.add(&ld * hw);
            }
            let this = tot * hw + pan * pw;
            if t.horizon > 0 {
                forecast.add(this.shallow_clone());
            }
            total.add(this);
        }
        let mut terms = vec![
            ("loss_photo".to_string(), photo.get(dev)),
            ("loss_smooth".to_string(), smooth.get(dev)),
            ("loss_sem".to_string(), sem.get(dev)),
            ("loss_center".to_string(), cen.get(dev)),
            ("loss_offset".to_string(), off.get(dev)),
        ];
        if w.supervised_depth_on() {
            terms.push(("loss_depth".to_string(), dep.get(dev)));
        }
        if share_n > 0 {
            let sum = shares.into_iter().fold(zero(), |a, b| a + b);
            terms.push(("automask_warped".to_string(), sum / share_n as f64));
        }
        if w.photo + w.smooth > 0.0 || w.supervised_depth_on() {
            terms.push(("depth_spread".to_string(), depth_spread(out, min_d, max_d)));
        }
        Ok(Losses {
            forecast: forecast.0,
            total: total.get(dev),
            terms,
        })
    }
}

/// The spatial spread of the predicted log-depth: its standard deviation over each image's
/// pixels (full-resolution disparity), averaged over the batch and the horizons; a diagnostic,
/// not a loss (detached). A depth map gone flat (the constant predictor) has a spread near 0.
pub fn depth_spread(out: &BTreeMap<i64, HorizonOutputs>, min_d: f64, max_d: f64) -> Tensor {
    let per: Vec<Tensor> = out
        .values()
        .map(|o| {
            let log_depth = disp_to_depth(&o.disp[0].detach(), min_d, max_d).1.log();
            log_depth
                .flatten(1, -1)
                .std_dim(Some([1i64].as_slice()), true, false)
                .mean(Kind::Float)
        })
        .collect();
    Tensor::stack(&per, 0).mean(Kind::Float)
}
