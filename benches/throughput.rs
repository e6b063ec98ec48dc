//! `make bench`: training-step throughput of the smoke config (or `PDCAST_BENCH_CONFIG`, with
//! `PDCAST_BENCH_SET="k=v,k=v"` overrides) on the device the config names: one real training
//! step (forward, PoseNet + losses, backward, optimiser step) split into its phases, the data
//! wait, the time of every model part and loss built alone (benches/parts.rs), the fp32 matmul
//! peak of the same process, and the parameter count per module. `PDCAST_BENCH_PEER=1` also
//! times the PyTorch eager peer (tools/reference/pdcast.py) on the same batch and threads.
//! Not a test: prints numbers.
#[path = "parts.rs"]
mod parts;

use pdcast::config::Config;
use pdcast::data::loader::{Loader, LoaderState};
use pdcast::data::pipeline::{build_shared, loader_options, Role};
use pdcast::run::build_task;
use pdcast::train::optim::Optimizer;
use tch::{Device, Kind, Tensor};

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// Best fp32 GFLOP/s of an n×n matmul on `device` (the machine's practical peak for this process).
fn matmul_peak(device: Device) -> f64 {
    let n = 1024;
    let a = Tensor::randn([n, n], (Kind::Float, device));
    let b = Tensor::randn([n, n], (Kind::Float, device));
    let mut best = f64::INFINITY;
    for _ in 0..6 {
        let t0 = std::time::Instant::now();
        let c = a.matmul(&b);
        let _ = c.double_value(&[0, 0]); // synchronises a CUDA device
        best = best.min(t0.elapsed().as_secs_f64());
    }
    2.0 * (n as f64).powi(3) / best / 1e9
}

fn main() -> anyhow::Result<()> {
    let path = std::env::var("PDCAST_BENCH_CONFIG").unwrap_or_else(|_| "configs/smoke.yaml".into());
    let sets: Vec<String> = std::env::var("PDCAST_BENCH_SET")
        .map(|s| {
            s.split(',')
                .filter(|x| !x.is_empty())
                .map(str::to_string)
                .collect()
        })
        .unwrap_or_default();
    let steps: usize = env_or("PDCAST_BENCH_STEPS", 5);
    let part_reps: usize = env_or("PDCAST_BENCH_PART_REPS", 2);
    let cfg = Config::load(std::path::Path::new(&path), &sets)?;
    if cfg.threads > 0 {
        tch::set_num_threads(cfg.threads);
    }
    let task = build_task(&cfg)?;
    let mut opt = Optimizer::new(&task.vs, &cfg.optim)?;
    let ds = build_shared(&cfg.data, Role::Train)?;
    let loader = Loader::new(ds, loader_options(&cfg.data, Role::Train, cfg.seed));
    let mut it = loader.epoch(LoaderState::default());
    let mut t = [0.0f64; 5]; // data, forward, pose+losses, backward, optimiser
    let mut n = 0;
    let mut last = None;
    for i in 0..=steps {
        let t0 = parts::now();
        let samples = it
            .next()
            .ok_or_else(|| anyhow::anyhow!("dataset too small"))??;
        let bsz = samples.len();
        let batch = pdcast::data::batch::collate(&samples, task.vs.device())?;
        let t1 = parts::now();
        let out = task.forward(&batch, true)?;
        let t2 = parts::now();
        let losses = task.losses_of(&batch, &out, true)?;
        let _ = losses.total.double_value(&[]);
        let t3 = parts::now();
        opt.zero_grad()?;
        losses.total.backward();
        let t4 = parts::now();
        opt.step(cfg.optim.lr);
        let t5 = parts::now();
        drop(out);
        if i > 0 {
            // the first step warms up allocators and caches
            for (acc, d) in t
                .iter_mut()
                .zip([t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4])
            {
                *acc += d;
            }
            n += bsz;
        }
        last = Some(batch);
    }
    let mut per_module: std::collections::BTreeMap<String, i64> = Default::default();
    for (name, t) in task.vs.variables() {
        if t.requires_grad() {
            let top = name.split('.').next().unwrap_or("").to_string();
            *per_module.entry(top).or_default() += t.numel() as i64;
        }
    }
    let total: i64 = per_module.values().sum();
    println!("parameters ({} model): {total}", cfg.model.name);
    for (m, n) in &per_module {
        println!("  {m:<16} {n:>12}");
    }
    let s = steps as f64;
    let step = (t[1] + t[2] + t[3] + t[4]) / s;
    println!(
        "config {path}: device {:?}, threads {}, batch {}",
        task.vs.device(),
        tch::get_num_threads(),
        cfg.data.batch_size
    );
    println!(
        "per step: data {:.3}s  forward {:.3}s  pose+losses {:.3}s  backward {:.3}s  optimiser {:.3}s  (step {:.3}s)",
        t[0] / s,
        t[1] / s,
        t[2] / s,
        t[3] / s,
        t[4] / s,
        step
    );
    println!(
        "training throughput: {:.2} samples/s (forward+losses+backward+optimiser)",
        n as f64 / (t[1] + t[2] + t[3] + t[4])
    );
    let batch = last.ok_or_else(|| anyhow::anyhow!("no batch"))?;
    let parts = parts::profile_parts(&cfg, &task, &batch, part_reps);
    let sum: f64 = parts.iter().map(|p| p.forward + p.backward).sum();
    println!("parts, each built alone (forward / backward seconds per step, share of their sum):");
    for p in &parts {
        println!(
            "  {:<42} {:>8.4} {:>8.4}  {:>5.1} %",
            p.name,
            p.forward,
            p.backward,
            100.0 * (p.forward + p.backward) / sum
        );
    }
    println!("  {:<42} {:>17.4}  (the step: {:.4})", "sum", sum, step);
    let peak = matmul_peak(task.vs.device());
    println!("fp32 matmul peak (1024², best of 6): {peak:.1} GFLOP/s");
    if std::env::var("PDCAST_BENCH_PEER").as_deref() != Ok("0") {
        peer(&cfg, &task, &batch, steps, step, peak)?;
    }
    Ok(())
}

/// The PyTorch eager peer (tools/reference/pdcast.py bench) on this model's weights and this
/// batch, same threads: its step time, the ratio, and the FLOPs it counts per step (matmuls and
/// convolutions of forward + backward) against pdcast's step time and the matmul peak.
fn peer(
    cfg: &Config,
    task: &pdcast::model::task::ForecastTask,
    batch: &pdcast::data::batch::Batch,
    steps: usize,
    step: f64,
    peak: f64,
) -> anyhow::Result<()> {
    if task.vs.device() != Device::Cpu || cfg.model.name != "pdcast" {
        println!("PyTorch peer: skipped (CPU and model.name pdcast only)");
        return Ok(());
    }
    let dir = std::env::temp_dir().join(format!("pdcast-bench-peer-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let state = pdcast::train::checkpoint::TrainState::default();
    let ckpt = dir.join("checkpoint.safetensors");
    pdcast::train::checkpoint::save(&ckpt, &task.vs, vec![], &state, &cfg.to_yaml())?;
    batch.save(&dir.join("batch.safetensors"))?;
    let python = std::env::var("PDCAST_PYTHON").unwrap_or_else(|_| ".venv/bin/python".into());
    let out = std::process::Command::new(python)
        .args(["tools/reference/pdcast.py", "bench", "--dir"])
        .arg(&dir)
        .args(["--threads", &tch::get_num_threads().to_string()])
        .args(["--steps", &steps.max(1).to_string()])
        .output()?;
    let _ = std::fs::remove_dir_all(&dir);
    let text = String::from_utf8_lossy(&out.stdout);
    let Some(line) = text.lines().rev().find(|l| l.starts_with('{')) else {
        anyhow::bail!(
            "PyTorch peer failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let v: serde_json::Value = serde_json::from_str(line)?;
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let peer_step = f("step_s");
    println!(
        "PyTorch eager peer, same batch and threads: step {:.3}s (forward {:.3}s, pose+losses {:.3}s, backward {:.3}s, optimiser {:.3}s); pdcast {:.3}s: pdcast is {:.2}x the peer",
        peer_step,
        f("forward_s"),
        f("pose_losses_s"),
        f("backward_s"),
        f("optim_s"),
        step,
        peer_step / step
    );
    let flops = f("flops_per_step");
    println!(
        "counted FLOPs per step (forward+backward, matmul/conv, torch FlopCounterMode): {:.1} GFLOP; pdcast achieves {:.1} GFLOP/s = {:.0} % of the matmul peak",
        flops / 1e9,
        flops / 1e9 / step,
        100.0 * flops / 1e9 / step / peak
    );
    Ok(())
}
