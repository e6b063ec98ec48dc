//! The one training loop (monodepth2's trainer order): process_batch -> compute_losses ->
//! backward/step -> log -> checkpoint. What differs between models sits behind [`Task`].
//!
//! Exactness of resume rests on four things, all in the checkpoint or derived from it: the
//! weights and Adam moments; the optimiser step (the schedule is a pure function of it); the
//! data position (epoch order is a function of seed and epoch); and torch's generators, which
//! are re-seeded from (seed, step) before every step, so dropout / drop-path noise of step k is
//! the same whether or not the run was interrupted before it.
use crate::config::{Config, NonFinitePolicy};
use crate::data::loader::{derive_seed, Dataset, EpochIter, Loader, LoaderState};
use crate::data::pipeline::{loader_options, Role};
use crate::device;
use crate::dist::ProcessGroup;
use crate::progress::Progress;
use crate::train::checkpoint::{self, TrainState};
use crate::train::ddp::{check_same_gradients, hash_parts, Ddp};
use crate::train::interrupt;
use crate::train::log::{MetricsFile, Picture, TensorBoard};
use crate::train::optim::{freeze_prefixes, Optimizer};
use anyhow::{bail, Context, Result};
use serde_json::{json, Map, Value};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;
use tch::{nn::VarStore, Tensor};

pub use crate::loss::Losses;

/// What a task returns for one batch.
pub struct StepOutput {
    pub losses: Losses,
    /// pictures for TensorBoard; only filled when asked for
    pub pictures: Vec<Picture>,
}

/// A trainable model with its losses: the trainer's only view of PDCast and the baselines.
pub trait Task {
    type Sample: Send + 'static;
    /// The store whose variables are trained and checkpointed.
    fn var_store(&self) -> &VarStore;
    /// Collate the loader's samples, run the forward pass and the losses; the run's `cfg` says
    /// how pictures are drawn.
    fn step(
        &self,
        cfg: &Config,
        samples: Vec<Self::Sample>,
        train: bool,
        want_pictures: bool,
    ) -> Result<StepOutput>;
    /// Called before each optimiser step with its 0-based index (a loss schedule such as
    /// `loss.depth_first_steps` reads it); nothing by default.
    fn begin_step(&self, _step: u64) {}
    /// The weights that keep only a share of the forecast terms' gradient
    /// ([`crate::loss::Losses::forecast`]), with that share; none by default
    /// (`model.forecast.reading_grad`).
    fn forecast_reading_grad(&self) -> Option<(f64, &[Tensor])> {
        None
    }
    /// Validation scalars (name, value), e.g. `pdcq` (higher is better); none by default.
    fn validate(&self, _cfg: &Config) -> Result<Vec<(String, f64)>> {
        Ok(vec![])
    }
}

/// Where to continue from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Resume {
    /// start from step 0
    No,
    /// continue from the newest valid checkpoint in the run directory, if any
    Auto,
    /// continue from this checkpoint file
    Path(PathBuf),
}

impl std::str::FromStr for Resume {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        Ok(if s == "auto" {
            Resume::Auto
        } else {
            Resume::Path(PathBuf::from(s))
        })
    }
}

/// Options of one invocation (not part of the run's config).
#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub run_dir: PathBuf,
    pub resume: Resume,
    /// stop (with a checkpoint) after this many optimiser steps; the schedule still spans
    /// `train.steps` (used to split a run, e.g. for pre-emptible jobs)
    pub stop_at: Option<u64>,
    /// the process group when several ranks train together (torchrun); see [`crate::train::ddp`]
    pub dist: Option<Arc<ProcessGroup>>,
}

/// How a run ended.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    pub step: u64,
    pub last_checkpoint: Option<PathBuf>,
    pub final_loss: Option<f64>,
}

/// Data stream across epochs that knows its resumable position. The next epoch's loader starts
/// once the current one has at most `prefetch` batches left, so the model does not wait for its
/// first batches at every epoch boundary (the order is a function of (seed, epoch) alone, so
/// starting it early changes nothing).
struct Stream<D: Dataset> {
    loader: Loader<D>,
    pos: LoaderState,
    iter: EpochIter<D::Sample>,
    upcoming: Option<EpochIter<D::Sample>>,
    per_epoch: u64,
}

impl<D: Dataset> Stream<D> {
    fn new(loader: Loader<D>, pos: LoaderState) -> Result<Self> {
        if loader.batches_per_epoch() == 0 {
            bail!("the dataset yields no full batch (data.batch_size larger than the dataset?)");
        }
        let iter = loader.epoch(pos);
        let per_epoch = loader.batches_per_epoch() as u64;
        Ok(Self {
            loader,
            pos,
            iter,
            upcoming: None,
            per_epoch,
        })
    }

    fn next(&mut self) -> Result<Vec<D::Sample>> {
        loop {
            if self.upcoming.is_none()
                && self.pos.batch + self.loader.prefetch() as u64 >= self.per_epoch
            {
                self.upcoming = Some(self.loader.epoch(LoaderState {
                    epoch: self.pos.epoch + 1,
                    batch: 0,
                }));
            }
            if let Some(b) = self.iter.next() {
                self.pos.batch += 1;
                return b;
            }
            self.pos = LoaderState {
                epoch: self.pos.epoch + 1,
                batch: 0,
            };
            self.iter = match self.upcoming.take() {
                Some(it) => it,
                None => self.loader.epoch(self.pos),
            };
        }
    }
}

fn value(t: &Tensor) -> f64 {
    t.double_value(&[])
}

/// The accumulated forward/backward of one optimiser step.
struct Accumulated {
    /// mean of the micro-batch totals: the back-propagated value (exact with accumulation 1)
    loss: f64,
    /// each loss term, mean over the micro-batches
    terms: Vec<(String, f64)>,
    pictures: Vec<Picture>,
    samples: u64,
}

/// process_batch + compute_losses + backward over `train.accumulate` micro-batches.
fn forward_backward<D, T>(
    cfg: &Config,
    task: &T,
    stream: &mut Stream<D>,
    want_pics: bool,
    ddp: Option<&Ddp>,
) -> Result<Accumulated>
where
    D: Dataset,
    T: Task<Sample = D::Sample>,
{
    let n = cfg.train.accumulate;
    let dev = task.var_store().device();
    let mut acc = Accumulated {
        loss: 0.0,
        terms: vec![],
        pictures: vec![],
        samples: 0,
    };
    let mut totals = Vec::with_capacity(n as usize);
    for micro in 0..n {
        let batch = stream.next()?;
        acc.samples += batch.len() as u64;
        let out = device::autocast(dev, cfg.precision, || {
            crate::util::catch_panic("forward", || {
                task.step(cfg, batch, true, want_pics && micro == 0)
            })
        })?;
        let mut total = value(&out.losses.total);
        if let Some(d) = ddp {
            // every rank backpropagates or none does: a backward can hold collectives
            // (synchronised BatchNorm), which would wait forever for a rank that skipped it
            let agreed = d.mean_scalars(&[total.is_finite() as u8 as f64])?;
            if agreed[0] < 1.0 - 1e-9 {
                total = f64::NAN;
            }
        }
        if total.is_finite() {
            let scaled = if n == 1 {
                out.losses.total.shallow_clone()
            } else {
                &out.losses.total / n as f64
            };
            backward(task, &scaled, &out.losses, n)?;
        }
        totals.push(total);
        for (i, (name, term)) in out.losses.terms.iter().enumerate() {
            let v = value(term) / n as f64;
            match acc.terms.get_mut(i) {
                Some(slot) => slot.1 += v,
                None => acc.terms.push((name.clone(), v)),
            }
        }
        acc.pictures.extend(out.pictures);
    }
    acc.loss = if n == 1 {
        totals[0]
    } else {
        totals.iter().sum::<f64>() / n as f64
    };
    Ok(acc)
}

/// `scaled.backward()` (`scaled` = the losses' total / `n` micro-batches), where the task's
/// reading weights keep only their share of the forecast terms' gradient
/// ([`Task::forecast_reading_grad`]): the rest is computed first and subtracted after.
pub fn backward<T: Task>(task: &T, scaled: &Tensor, losses: &Losses, n: u64) -> Result<()> {
    let off = forecast_share_off(task, losses, n)?;
    scaled.f_backward().context("backward")?;
    if let Some((weights, grads)) = off {
        tch::no_grad(|| {
            for (w, g) in weights.iter().zip(&grads) {
                if g.defined() {
                    let _ = w.grad().g_sub_(g);
                }
            }
        });
    }
    Ok(())
}

/// The part of the forecast terms' gradient that the task's reading weights do not keep,
/// `(1 − share) · ∂forecast/∂w / n`, computed before the backward frees the graph (the
/// trainer subtracts it after): the weights and their gradients (undefined where unused).
fn forecast_share_off<T: Task>(
    task: &T,
    losses: &Losses,
    n: u64,
) -> Result<Option<(Vec<Tensor>, Vec<Tensor>)>> {
    let (Some((share, weights)), Some(forecast)) = (task.forecast_reading_grad(), &losses.forecast)
    else {
        return Ok(None);
    };
    let weights: Vec<Tensor> = weights
        .iter()
        .filter(|w| w.requires_grad())
        .map(|w| w.shallow_clone())
        .collect();
    if share >= 1.0 || weights.is_empty() || !forecast.requires_grad() {
        return Ok(None);
    }
    let root = forecast * ((1.0 - share) / n as f64);
    let grads = Tensor::f_run_backward(&[root], &weights, true, false)
        .context("backward of the forecast terms (model.forecast.reading_grad)")?;
    Ok(Some((weights, grads)))
}

/// The state to start from: fresh, or restored (weights, moments, position) from a checkpoint.
fn initial_state(
    cfg: &Config,
    vs: &VarStore,
    opt: &mut Optimizer,
    resume: &Resume,
    run_dir: &std::path::Path,
    config_yaml: &str,
) -> Result<TrainState> {
    let fresh = TrainState {
        seed: cfg.seed,
        schedule: cfg.schedule.clone(),
        ..Default::default()
    };
    let ck = match resume {
        Resume::No => {
            // A fresh run would interleave its checkpoints with the old ones, and retention
            // (newest N by step) would then delete the new run's files.
            if let Some((step, path)) = checkpoint::list(run_dir)?.first() {
                bail!(
                    "run dir {} already holds checkpoints (newest {}, step {step}): pass \
                     `--resume auto` to continue that run, or give a new --run-dir",
                    run_dir.display(),
                    path.display()
                );
            }
            return Ok(fresh);
        }
        Resume::Auto => match checkpoint::latest_valid(run_dir)? {
            Some(ck) => ck,
            None => {
                eprintln!("no checkpoint in {}: starting fresh", run_dir.display());
                return Ok(fresh);
            }
        },
        Resume::Path(p) => checkpoint::load(p)?,
    };
    checkpoint::restore_model(vs, &ck.model, &ck.path)?;
    opt.load_record(&ck.optim, &ck.state.optim)
        .with_context(|| format!("checkpoint {}", ck.path.display()))?;
    if ck.state.seed != cfg.seed {
        bail!(
            "checkpoint {} was trained with seed {}, config says {}",
            ck.path.display(),
            ck.state.seed,
            cfg.seed
        );
    }
    if ck.config_yaml != config_yaml {
        let keys = crate::config::differing_keys(&ck.config_yaml, config_yaml);
        eprintln!(
            "warning: the config differs from the one saved in {} in {} key(s): {}",
            ck.path.display(),
            keys.len(),
            keys.join(", ")
        );
    }
    eprintln!(
        "resuming from {} (step {})",
        ck.path.display(),
        ck.state.step
    );
    Ok(TrainState {
        schedule: cfg.schedule.clone(),
        ..ck.state
    })
}

/// The scalars of one step to TensorBoard.
fn log_scalars(
    tb: &mut TensorBoard,
    step: u64,
    loss: f64,
    lr: f64,
    grad_norm: f64,
    sps: f64,
    terms: &[(String, f64)],
) {
    tb.scalar("train/loss", loss, step);
    tb.scalar("train/lr", lr, step);
    tb.scalar("train/grad_norm", grad_norm, step);
    tb.scalar("train/samples_per_s", sps, step);
    for (name, v) in terms {
        tb.scalar(&format!("train/{name}"), *v, step);
    }
}

/// Train `task` on `ds` as `cfg` says; see the module doc for the resume guarantees.
pub fn train<D, T>(cfg: &Config, task: &T, ds: Arc<D>, opts: &TrainOptions) -> Result<TrainSummary>
where
    D: Dataset,
    T: Task<Sample = D::Sample>,
{
    let t = &cfg.train;
    let run_dir = &opts.run_dir;
    let ddp = opts
        .dist
        .as_ref()
        .map(|pg| Ddp::new(pg.clone(), t.distributed.bucket_mb));
    // rank 0 alone writes the run directory, the logs and the progress bar
    let (rank, world) = ddp.as_ref().map_or((0, 1), |d| (d.rank(), d.world()));
    let lead = rank == 0;
    std::fs::create_dir_all(run_dir)
        .with_context(|| format!("creating run directory {}", run_dir.display()))?;
    let config_yaml = cfg.to_yaml();
    if lead {
        let (files, bytes) = crate::temps::remove_stale_temps(run_dir)?;
        if files > 0 {
            eprintln!(
                "removed {files} stale temporary file(s) of killed runs from {} ({bytes} bytes freed)",
                run_dir.display()
            );
        }
        crate::util::atomic_write(&run_dir.join("config.yaml"), config_yaml.as_bytes())?;
    }

    let vs = task.var_store();
    let n_frozen = freeze_prefixes(vs, &t.freeze)?;
    let mut opt = Optimizer::new(vs, &cfg.optim)?;
    let mut state = initial_state(cfg, vs, &mut opt, &opts.resume, run_dir, &config_yaml)?;
    if let Some(d) = &ddp {
        // the same model, trainable set, resumed step, data position and optimiser state on
        // every rank; then every rank starts from rank 0's weights and buffers
        check_ranks_agree(d, vs, &opt, &state)?;
        d.broadcast_state(vs)
            .map_err(|e| d.pg.explain_failure(state.step, e))?;
    }
    let _sync_bn = t
        .sync_batchnorm
        .then(|| crate::model::sync_batchnorm::enable(opts.dist.clone()));
    let mut metrics = match lead {
        true => Some(MetricsFile::open(
            &run_dir.join("metrics.jsonl"),
            state.step,
        )?),
        false => None,
    };
    let mut tb = match lead {
        true => Some(TensorBoard::new(&run_dir.join("tb"))?),
        false => None,
    };
    let mut lopts = loader_options(&cfg.data, Role::Train, cfg.seed);
    lopts.shard = crate::data::loader::Shard { rank, world };
    let loader = Loader::new(ds, lopts);
    let mut stream = Stream::new(loader, state.loader)?;
    let end = opts.stop_at.map_or(t.steps, |s| s.min(t.steps));
    let progress = Progress::new("train", "step", state.step, end, t.progress && lead);
    let say = |msg: &str| {
        if lead {
            progress.println(msg)
        }
    };
    let ranks = match world {
        1 => String::new(),
        w => format!(
            " × {w} ranks (global batch {})",
            w * cfg.data.batch_size * t.accumulate as usize
        ),
    };
    say(&format!(
        "training {} on {:?}{ranks}: {} trainable tensors ({n_frozen} frozen), steps {}..{end} of {}",
        cfg.model.name,
        vs.device(),
        opt.param_names().len(),
        state.step,
        t.steps
    ));
    let (mut since_ckpt, mut last_ckpt, mut final_loss) = (Vec::new(), None, None);
    // The PDC-Q of a validation run at this step; taken by the checkpoint of the same step only.
    let mut last_val: Option<f64> = None;
    let mut flat = crate::train::flat_depth::FlatDepthWatch::new(&t.flat_depth);
    while state.step < end {
        if let Some(signal) = stop_signal(ddp.as_ref(), state.step)? {
            // the last completed step: on disk already when a checkpoint was written at it
            let existing = checkpoint::step_file(run_dir, state.step);
            let checkpoint = if existing.is_file() || !lead {
                Some(existing)
            } else if state.step == 0 {
                None
            } else {
                let metric = ranking_metric(&t.best_metric, &mut since_ckpt, last_val.take());
                Some(save_checkpoint(
                    cfg,
                    &opt,
                    vs,
                    &state,
                    run_dir,
                    &config_yaml,
                    metric,
                )?)
            };
            progress.finish();
            if let Some(tb) = &mut tb {
                tb.flush();
            }
            return Err(interrupt::Interrupted {
                signal,
                step: state.step,
                checkpoint,
            }
            .into());
        }
        let t0 = Instant::now();
        let step = state.step;
        // each rank draws its own dropout / drop-path noise (rank 0 as a single process does)
        let noise = match rank {
            0 => derive_seed(cfg.seed, &[step, 0x70C4]),
            r => derive_seed(cfg.seed, &[step, 0x70C4, r as u64]),
        };
        device::seed_torch(noise);
        let lr = cfg.schedule.lr_at(cfg.optim.lr, step, t.steps);
        task.begin_step(step);
        opt.zero_grad()?;
        let want_pics = lead && t.image_every > 0 && (step + 1).is_multiple_of(t.image_every);
        let mut acc = match &ddp {
            None => forward_backward(cfg, task, &mut stream, want_pics, None)
                .with_context(|| format!("training step {}", step + 1))?,
            Some(d) => {
                let fail = |e| d.pg.explain_failure(step, e);
                if t.distributed.broadcast_buffers {
                    d.broadcast_buffers(vs).map_err(fail)?;
                }
                let acc =
                    forward_backward(cfg, task, &mut stream, want_pics, Some(d)).map_err(fail)?;
                reduce_step(d, &opt, acc).map_err(fail)?
            }
        };
        acc.samples *= world as u64;
        let loss = acc.loss;
        let grad_norm = match (loss.is_finite(), t.clip_grad_norm > 0.0) {
            (false, _) => f64::NAN,
            (true, true) => opt.clip_grad_norm(t.clip_grad_norm),
            (true, false) => opt.grad_norm(),
        };
        let mut rec = Map::new();
        rec.insert("step".into(), json!(step + 1));
        rec.insert("loss".into(), num(loss));
        rec.insert("lr".into(), json!(lr));
        if loss.is_finite() && grad_norm.is_finite() {
            opt.step(lr);
            since_ckpt.push(loss);
            final_loss = Some(loss);
        } else {
            opt.zero_grad()?;
            rec.insert("skipped".into(), json!("non-finite loss or gradient"));
            if t.non_finite == NonFinitePolicy::Stop {
                rec.insert("grad_norm".into(), num(grad_norm));
                if let Some(m) = &mut metrics {
                    m.write(&rec)?;
                }
                // the last good state: already on disk when a periodic checkpoint was written at
                // this step (keep it and its ranking metric), else saved now
                let existing = checkpoint::step_file(run_dir, state.step);
                let p = if (state.step > 0 && existing.is_file()) || !lead {
                    existing
                } else {
                    let metric = ranking_metric(&t.best_metric, &mut since_ckpt, last_val.take());
                    save_checkpoint(cfg, &opt, vs, &state, run_dir, &config_yaml, metric)?
                };
                bail!(
                    "non-finite loss ({loss}) or gradient norm ({grad_norm}) at step {}; stopped, last good state saved to {}",
                    step + 1,
                    p.display()
                );
            }
            say(&format!(
                "warning: step {}: non-finite loss or gradient, update skipped",
                step + 1
            ));
        }
        state.step += 1;
        state.samples += acc.samples;
        state.loader = stream.pos;
        let sps = acc.samples as f64 / t0.elapsed().as_secs_f64().max(1e-9);
        rec.insert("grad_norm".into(), num(grad_norm));
        rec.insert("samples_per_s".into(), json!(sps));
        rec.insert("epoch".into(), json!(state.loader.epoch));
        for (name, v) in &acc.terms {
            rec.insert(name.clone(), num(*v));
        }
        let s = state.step;
        if lead && t.val_every > 0 && (s.is_multiple_of(t.val_every) || s == end) {
            let val = task.validate(cfg)?;
            for (name, v) in &val {
                rec.insert(format!("val_{name}"), num(*v));
                if let Some(tb) = &mut tb {
                    tb.scalar(&format!("val/{name}"), *v, s);
                }
            }
            last_val = val.iter().find(|(n, _)| n == "pdcq").map(|(_, v)| *v);
            say(&format!("step {s}: validation {val:?}"));
        }
        if let Some(m) = &mut metrics {
            m.write(&rec)?;
        }
        let log_now = s.is_multiple_of(t.log_every) || s == end;
        if let Some((_, v)) = acc.terms.iter().find(|(n, _)| n == "depth_spread") {
            if let Some(line) = log_now.then(|| flat.observe(s, *v)).flatten() {
                say(&line);
            }
        }
        if let Some(tb) = &mut tb {
            if log_now {
                log_scalars(tb, s, loss, lr, grad_norm, sps, &acc.terms);
            }
            for p in &acc.pictures {
                tb.picture(p, s)?;
            }
        }
        progress.set(s, &format!("loss {loss:.4} lr {lr:.2e}"));
        if s.is_multiple_of(t.checkpoint_every) || s == end {
            if lead {
                let metric = ranking_metric(&t.best_metric, &mut since_ckpt, last_val.take());
                last_ckpt = Some(save_checkpoint(
                    cfg,
                    &opt,
                    vs,
                    &state,
                    run_dir,
                    &config_yaml,
                    metric,
                )?);
            } else {
                last_ckpt = Some(checkpoint::step_file(run_dir, s));
            }
            if let Some(tb) = &mut tb {
                tb.flush();
            }
        }
    }
    // `--stop-at-step` promises a checkpoint at the stop, also when the run is already there
    // (`--stop-at-step 0` on a fresh run writes the initialisation itself, step 0)
    if opts.stop_at.is_some() && last_ckpt.is_none() {
        let existing = checkpoint::step_file(run_dir, state.step);
        last_ckpt = Some(if existing.is_file() || !lead {
            existing
        } else {
            save_checkpoint(cfg, &opt, vs, &state, run_dir, &config_yaml, None)?
        });
    }
    progress.finish();
    if let Some(tb) = &mut tb {
        tb.flush();
    }
    if let Some(d) = &ddp {
        // the others wait for rank 0's last checkpoint, so the job ends when it is on disk
        d.pg.barrier()
            .map_err(|e| d.pg.explain_failure(state.step, e))?;
    }
    Ok(TrainSummary {
        step: state.step,
        last_checkpoint: last_ckpt,
        final_loss,
    })
}

/// The signal that stops the run before the next step: this process's, or with several ranks
/// any rank's (all ranks stop at the same step, so no collective waits for a rank that left).
fn stop_signal(ddp: Option<&Ddp>, step: u64) -> Result<Option<i32>> {
    let own = interrupt::pending();
    match ddp {
        None => Ok(own),
        Some(d) => {
            let any = d
                .mean_scalars(&[own.is_some() as u8 as f64])
                .map_err(|e| d.pg.explain_failure(step, e))?[0]
                > 0.0;
            Ok(any.then(|| own.unwrap_or(libc::SIGTERM)))
        }
    }
}

/// The ranks' step combined: losses and terms averaged over the ranks; a non-finite loss on
/// any rank makes every rank skip the update (the loss becomes NaN everywhere); otherwise the
/// gradients are averaged over the ranks.
fn reduce_step(d: &Ddp, opt: &Optimizer, mut acc: Accumulated) -> Result<Accumulated> {
    let finite = acc.loss.is_finite();
    // which parameters hold gradients: their count and a hash of their names, each with its
    // square, so that the sums tell whether every rank had the same (ddp::same_everywhere)
    let with_grad: Vec<&str> = opt
        .param_names()
        .into_iter()
        .zip(opt.params())
        .filter(|(_, p)| p.grad().defined())
        .map(|(n, _)| n)
        .collect();
    let [h0, h1, h2] = hash_parts(&with_grad.join("\n"));
    let n = with_grad.len() as f64;
    let mut v = vec![if finite { acc.loss } else { 0.0 }, finite as u8 as f64];
    for x in [n, h0, h1, h2] {
        v.extend([x, x * x]);
    }
    let k = v.len();
    v.extend(
        acc.terms
            .iter()
            .map(|(_, x)| if x.is_finite() { *x } else { 0.0 }),
    );
    let s = d.sum_scalars(&v)?;
    let world = d.world() as f64;
    let all_finite = s[1] > world - 1e-9;
    acc.loss = if all_finite { s[0] / world } else { f64::NAN };
    for (slot, x) in acc.terms.iter_mut().zip(&s[k..]) {
        slot.1 = *x / world;
    }
    if all_finite {
        let pairs: Vec<(f64, f64)> = s[2..k].chunks(2).map(|c| (c[0], c[1])).collect();
        check_same_gradients(with_grad.len(), &pairs, d.world())?;
        d.average_gradients(opt.params())?;
    }
    Ok(acc)
}

/// What every rank must share before the first step, checked through the store
/// ([`Ddp::check_agreement`]): the variables broadcast from rank 0 (names, shapes, dtypes: the
/// buckets are cut by them), the trainable parameters, the step resumed from, the data order's
/// position and the optimiser's state.
fn check_ranks_agree(d: &Ddp, vs: &VarStore, opt: &Optimizer, state: &TrainState) -> Result<()> {
    let mut vars: Vec<String> = vs
        .variables()
        .into_iter()
        .map(|(n, t)| format!("{n} {:?} {:?}", t.size(), t.kind()))
        .collect();
    vars.sort();
    let trainable = opt.param_names().join("\n");
    d.check_agreement(
        "before the first step",
        &[
            ("variables", vars.join("\n")),
            ("trainable parameters", trainable),
            ("resumed step", state.step.to_string()),
            (
                "data order position",
                format!("epoch {} batch {}", state.loader.epoch, state.loader.batch),
            ),
            ("optimiser state", opt.state_summary()),
        ],
    )
}

/// A JSON number, or null for NaN/inf (JSON has no representation for them).
fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// The checkpoint's ranking metric, lower is better: the mean training loss since the previous
/// checkpoint (`loss`; the window is consumed), or minus the PDC-Q of the validation run at the
/// checkpoint's own step (`val_pdcq`; none when it was not validated, so it cannot be "best").
fn ranking_metric(best: &str, since: &mut Vec<f64>, last_val: Option<f64>) -> Option<f64> {
    let mean = (!since.is_empty()).then(|| since.iter().sum::<f64>() / since.len() as f64);
    since.clear();
    if best == "val_pdcq" {
        last_val.map(|v| -v)
    } else {
        mean
    }
}

fn save_checkpoint(
    cfg: &Config,
    opt: &Optimizer,
    vs: &VarStore,
    state: &TrainState,
    run_dir: &std::path::Path,
    config_yaml: &str,
    metric: Option<f64>,
) -> Result<PathBuf> {
    let mut st = state.clone();
    let (tensors, rec) = opt.to_record();
    st.optim = rec;
    st.metric = metric;
    let path = checkpoint::step_file(run_dir, st.step);
    checkpoint::save(&path, vs, tensors, &st, config_yaml)?;
    // retention: read back the metrics of the others (cheap: header only would do, but the
    // files are small relative to a training interval and this keeps one code path)
    let mut existing = Vec::new();
    for (step, p) in checkpoint::list(run_dir)? {
        let metric = if step == st.step {
            st.metric
        } else {
            read_metric(&p)
        };
        existing.push((step, metric));
    }
    for step in checkpoint::plan_deletions(&existing, cfg.train.keep_last, cfg.train.keep_best) {
        let p = checkpoint::step_file(run_dir, step);
        std::fs::remove_file(&p)
            .with_context(|| format!("removing old checkpoint {}", p.display()))?;
    }
    Ok(path)
}

/// The ranking metric stored in a checkpoint's header (None if unreadable).
fn read_metric(p: &std::path::Path) -> Option<f64> {
    let meta = crate::tensor_io::read_metadata(p).ok()?;
    let st: TrainState = serde_json::from_str(meta.get("state")?).ok()?;
    st.metric
}
