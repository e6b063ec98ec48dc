//! The training engine on a small real regression task: exact resume, corrupt-checkpoint
//! fallback, retention, accumulation, non-finite policies, bf16 autocast.
//!
//! The task here is test-only (a small conv net with dropout on seeded synthetic data); the
//! product models plug into the same `Task` trait.
use anyhow::Result;
use pdcast::config::Config;
use pdcast::data::loader::{Dataset, Draw, Loader, LoaderOptions, LoaderState};
use pdcast::train::checkpoint;
use pdcast::train::trainer::{train, Losses, Resume, StepOutput, Task, TrainOptions};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tch::{nn, nn::ModuleT, Device, Kind, Tensor};

/// torch's generators are process-global: the tests of this file must not interleave.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

struct Noise(usize);
impl Dataset for Noise {
    type Sample = (Vec<f32>, f32);
    fn len(&self) -> usize {
        self.0
    }
    fn get(&self, index: usize, draw: Draw) -> Result<Self::Sample> {
        // deterministic "image" from the index, plus augmentation noise from the draw seed
        let mut x = vec![0f32; 3 * 8 * 8];
        let mut s = ((index as u64 + 1) * 2654435761) ^ draw.sample_seed;
        for v in x.iter_mut() {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *v = ((s >> 33) as f32 / (1u64 << 31) as f32) - 0.5;
        }
        Ok((x, (index % 5) as f32))
    }
}

struct Regress {
    vs: nn::VarStore,
    net: nn::SequentialT,
    nan_at: Option<i64>,
    dropout: bool,
    calls: std::cell::Cell<i64>,
    /// dtype of the network's output in the last training step (autocast shows here)
    out_kind: std::cell::Cell<Option<Kind>>,
}

impl Regress {
    fn new(seed: u64) -> Self {
        tch::manual_seed(seed as i64);
        let vs = nn::VarStore::new(Device::Cpu);
        let p = vs.root();
        let net = nn::seq_t()
            .add(nn::conv2d(&p / "conv", 3, 8, 3, Default::default()))
            .add_fn(|x| x.relu())
            .add_fn_t(|x, train| x.dropout(0.3, train))
            .add_fn(|x| x.flatten(1, -1))
            .add(nn::linear(&p / "head", 8 * 6 * 6, 1, Default::default()));
        Self {
            vs,
            net,
            nan_at: None,
            dropout: true,
            calls: std::cell::Cell::new(0),
            out_kind: std::cell::Cell::new(None),
        }
    }
}

impl Task for Regress {
    type Sample = (Vec<f32>, f32);
    fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }
    fn step(
        &self,
        _cfg: &Config,
        samples: Vec<Self::Sample>,
        train: bool,
        _pics: bool,
    ) -> Result<StepOutput> {
        let n = samples.len() as i64;
        let x: Vec<f32> = samples.iter().flat_map(|s| s.0.iter().copied()).collect();
        let y: Vec<f32> = samples.iter().map(|s| s.1).collect();
        let x = Tensor::from_slice(&x).view([n, 3, 8, 8]);
        let y = Tensor::from_slice(&y).view([n, 1]);
        let pred = self.net.forward_t(&x, train && self.dropout);
        if train {
            self.out_kind.set(Some(pred.kind()));
        }
        let pred = pred.to_kind(Kind::Float);
        let mut mse = (&pred - &y).square().mean(Kind::Float);
        let c = self.calls.get();
        self.calls.set(c + 1);
        if Some(c) == self.nan_at {
            mse = &mse * f64::NAN;
        }
        let l1 = (&pred - &y).abs().mean(Kind::Float);
        let total = &mse + &l1 * 0.1;
        Ok(StepOutput {
            losses: Losses {
                total,
                terms: vec![("loss_mse".into(), mse), ("loss_l1".into(), l1)],
                forecast: None,
            },
            pictures: vec![],
        })
    }
}

fn cfg(extra: &str) -> Config {
    let yaml = format!(
        "seed: 11\ndevice: cpu\nmodel: {{name: test}}\ndata: {{batch_size: 2, workers: 2, prefetch: 2}}\n\
         optim: {{kind: adamw, lr: 0.01, weight_decay: 0.01}}\nschedule: {{kind: cosine, warmup_steps: 2}}\n\
         train: {{steps: 8, checkpoint_every: 2, keep_last: 10, log_every: 1, progress: false, clip_grad_norm: 5.0}}\n{extra}"
    );
    Config::from_yaml(&yaml, &[]).unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pdcast-engine-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn losses(dir: &Path) -> Vec<(u64, String)> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (v["step"].as_u64().unwrap(), v["loss"].to_string())
        })
        .collect()
}

fn run(
    c: &Config,
    dir: &Path,
    resume: Resume,
    stop_at: Option<u64>,
) -> Result<pdcast::train::trainer::TrainSummary> {
    let task = Regress::new(c.seed);
    let opts = TrainOptions {
        run_dir: dir.to_path_buf(),
        resume,
        stop_at,
        dist: None,
    };
    train(c, &task, Arc::new(Noise(13)), &opts)
}

#[test]
fn resume_is_exact_and_corrupt_checkpoints_are_skipped() {
    let _serial = serial();
    let c = cfg("");
    let (a, b) = (tmp("straight"), tmp("split"));
    run(&c, &a, Resume::No, None).unwrap();
    // a fresh run into a folder that holds checkpoints is refused (it would mix two runs)
    let e = run(&c, &a, Resume::No, None).unwrap_err().to_string();
    assert!(
        e.contains("already holds checkpoints") && e.contains("--resume auto"),
        "{e}"
    );
    run(&c, &b, Resume::No, Some(4)).unwrap();
    assert_eq!(losses(&b).len(), 4);
    run(&c, &b, Resume::Auto, None).unwrap();
    let (la, lb) = (losses(&a), losses(&b));
    assert_eq!(la.len(), 8);
    assert_eq!(
        la, lb,
        "N straight vs N/2 + resume + N/2 must give identical per-step losses"
    );
    // weights identical too
    let (ca, cb) = (
        checkpoint::load(&checkpoint::step_file(&a, 8)).unwrap(),
        checkpoint::load(&checkpoint::step_file(&b, 8)).unwrap(),
    );
    for (k, t) in &ca.model {
        assert!(t.equal(&cb.model[k]), "{k}");
    }
    // a truncated newest checkpoint is detected and the previous one used
    let newest = checkpoint::step_file(&b, 8);
    let bytes = std::fs::read(&newest).unwrap();
    std::fs::write(&newest, &bytes[..bytes.len() / 2]).unwrap();
    let ck = checkpoint::latest_valid(&b).unwrap().unwrap();
    assert_eq!(ck.state.step, 6);
    // a bit flip in the data is caught by the checksum
    let mut flipped = std::fs::read(checkpoint::step_file(&b, 6)).unwrap();
    let n = flipped.len();
    flipped[n - 10] ^= 1;
    std::fs::write(checkpoint::step_file(&b, 6), &flipped).unwrap();
    assert_eq!(checkpoint::latest_valid(&b).unwrap().unwrap().state.step, 4);
    // resuming from step 4 re-runs steps 5..8 and reproduces them exactly, metrics rewritten
    run(&c, &b, Resume::Auto, None).unwrap();
    assert_eq!(losses(&b), la);
    // and an explicit `--resume PATH` does the same from the file it names
    run(&c, &b, Resume::Path(checkpoint::step_file(&b, 4)), None).unwrap();
    assert_eq!(losses(&b), la);
    // no temporary files left behind, resolved config saved
    for e in std::fs::read_dir(&b).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        assert!(!name.contains(".tmp-"), "leftover {name}");
    }
    let saved = Config::from_yaml(
        &std::fs::read_to_string(b.join("config.yaml")).unwrap(),
        &[],
    )
    .unwrap();
    assert_eq!(saved, c);
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn retention_keeps_last_n_and_best() {
    let _serial = serial();
    let c = cfg("");
    let mut c = c;
    c.train.keep_last = 2;
    let d = tmp("keep");
    run(&c, &d, Resume::No, None).unwrap();
    let steps: Vec<u64> = checkpoint::list(&d)
        .unwrap()
        .into_iter()
        .map(|s| s.0)
        .collect();
    assert!(steps.starts_with(&[8, 6]), "{steps:?}");
    assert!(steps.len() <= 3);
    // the best of *all* saved checkpoints (by the mean loss of the steps since the previous one,
    // recomputed from metrics.jsonl) survives, with that metric
    let per_step: Vec<f64> = losses(&d).iter().map(|(_, l)| l.parse().unwrap()).collect();
    let (best_step, best_mean) = per_step
        .chunks(2)
        .enumerate()
        .map(|(i, w)| (2 * (i as u64 + 1), (w[0] + w[1]) / 2.0))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    assert!(
        steps.contains(&best_step),
        "best {best_step} not kept: {steps:?}"
    );
    let kept = checkpoint::load(&checkpoint::step_file(&d, best_step)).unwrap();
    let m = kept.state.metric.unwrap();
    assert!(
        (m - best_mean).abs() < 1e-6 * best_mean.abs().max(1.0),
        "{m} vs {best_mean}"
    );
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn non_finite_loss_skip_and_stop() {
    let _serial = serial();
    let c = cfg("");
    let d = tmp("nan-skip");
    let mut task = Regress::new(c.seed);
    task.nan_at = Some(2);
    let opts = TrainOptions {
        run_dir: d.clone(),
        resume: Resume::No,
        stop_at: Some(4),
        dist: None,
    };
    train(&c, &task, Arc::new(Noise(13)), &opts).unwrap();
    let text = std::fs::read_to_string(d.join("metrics.jsonl")).unwrap();
    let line3: serde_json::Value = serde_json::from_str(text.lines().nth(2).unwrap()).unwrap();
    assert!(line3["skipped"].is_string() && line3["loss"].is_null());
    std::fs::remove_dir_all(&d).unwrap();

    let mut c = c;
    c.train.non_finite = pdcast::config::NonFinitePolicy::Stop;
    let mut task = Regress::new(c.seed);
    task.nan_at = Some(2);
    let err = train(&c, &task, Arc::new(Noise(13)), &opts)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("non-finite") && err.contains("step 3"),
        "{err}"
    );
    let ck = checkpoint::latest_valid(&d).unwrap().unwrap();
    assert_eq!(ck.state.step, 2, "the last good state is saved");
    // the periodic checkpoint of step 2 was kept as it was (with its ranking metric)
    assert!(ck.state.metric.is_some());
    let last: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(d.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .last()
            .unwrap(),
    )
    .unwrap();
    assert!(
        last["skipped"].is_string() && last.get("grad_norm") == Some(&serde_json::Value::Null),
        "{last}"
    );
    std::fs::remove_dir_all(&d).unwrap();

    // no periodic checkpoint at the last good step: the stop writes one, and nothing later
    c.train.checkpoint_every = 4;
    let mut task = Regress::new(c.seed);
    task.nan_at = Some(2);
    assert!(train(&c, &task, Arc::new(Noise(13)), &opts).is_err());
    let steps: Vec<u64> = checkpoint::list(&d)
        .unwrap()
        .into_iter()
        .map(|s| s.0)
        .collect();
    assert_eq!(steps, vec![2], "only the stop checkpoint");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn accumulation_equals_the_gradient_of_the_joined_batch() {
    let _serial = serial();
    // dropout off, so the gradient of 2 accumulated micro-batches of 2 must equal the gradient
    // of the 4 samples as one batch (equal-size means)
    let mut c = cfg("");
    c.train.steps = 1;
    c.train.accumulate = 2;
    c.train.clip_grad_norm = 0.0;
    let d = tmp("accum");
    let mut task = Regress::new(c.seed);
    task.dropout = false;
    let opts = TrainOptions {
        run_dir: d.clone(),
        resume: Resume::No,
        stop_at: None,
        dist: None,
    };
    train(&c, &task, Arc::new(Noise(13)), &opts).unwrap();
    let rec: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(d.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();

    // the same two batches, straight from an identically configured loader
    let loader = Loader::new(
        Arc::new(Noise(13)),
        LoaderOptions {
            batch_size: 2,
            shuffle: true,
            drop_last: true,
            seed: c.seed,
            workers: 1,
            prefetch: 1,
            shard: Default::default(),
        },
    );
    let mut it = loader.epoch(LoaderState::default());
    let (b1, b2) = (it.next().unwrap().unwrap(), it.next().unwrap().unwrap());
    let mut fresh = Regress::new(c.seed);
    fresh.dropout = false;
    let l1 = fresh
        .step(&c, b1.clone(), true, false)
        .unwrap()
        .losses
        .total
        .double_value(&[]);
    let l2 = fresh
        .step(&c, b2.clone(), true, false)
        .unwrap()
        .losses
        .total
        .double_value(&[]);
    let joined: Vec<_> = b1.into_iter().chain(b2).collect();
    let out = fresh.step(&c, joined, true, false).unwrap();
    let mse = out.losses.terms[0].1.shallow_clone();
    // the joined MSE is the mean of the halves; the L1 likewise: so the total's gradient is too
    out.losses.total.backward();
    let norm: f64 = fresh
        .vs
        .trainable_variables()
        .iter()
        .map(|v| v.grad().square().sum(Kind::Double).double_value(&[]))
        .sum::<f64>()
        .sqrt();
    let logged_norm = rec["grad_norm"].as_f64().unwrap();
    assert!(
        (logged_norm - norm).abs() <= 1e-5 * norm,
        "{logged_norm} vs {norm}"
    );
    assert_eq!(rec["loss"].as_f64().unwrap(), (l1 + l2) / 2.0);
    assert!(mse.double_value(&[]).is_finite());
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn bf16_autocast_on_cpu_trains() {
    let _serial = serial();
    let c = cfg("precision: bf16\n");
    let d = tmp("bf16");
    let mut c = c;
    c.train.steps = 2;
    let task = Regress::new(c.seed);
    let opts = TrainOptions {
        run_dir: d.clone(),
        resume: Resume::No,
        stop_at: None,
        dist: None,
    };
    let s = train(&c, &task, Arc::new(Noise(13)), &opts).unwrap();
    assert!(s.final_loss.unwrap().is_finite());
    // the training forward really ran under bf16 autocast (and an fp32 run does not)
    assert_eq!(task.out_kind.get(), Some(Kind::BFloat16));
    let fp32 = Regress::new(c.seed);
    let mut c32 = c.clone();
    c32.precision = pdcast::device::Precision::Fp32;
    let d32 = tmp("bf16-ref");
    let opts32 = TrainOptions {
        run_dir: d32.clone(),
        ..opts.clone()
    };
    train(&c32, &fp32, Arc::new(Noise(13)), &opts32).unwrap();
    assert_eq!(fp32.out_kind.get(), Some(Kind::Float));
    std::fs::remove_dir_all(d32).unwrap();
    // weights stay fp32
    let ck = checkpoint::load(&checkpoint::step_file(&d, 2)).unwrap();
    assert!(ck.model.values().all(|t| t.kind() == Kind::Float));
    std::fs::remove_dir_all(d).unwrap();
}
