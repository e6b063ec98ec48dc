//! `make bench`: data-parallel training throughput. On this CPU, the smoke config at one global
//! batch of 2 as 1 process × 2 threads against 2 processes × 1 thread (batch 1 each, Gloo over
//! loopback), launched as torchrun would (RANK, WORLD_SIZE, MASTER_ADDR, ...). With two or more
//! CUDA devices it also measures the scaling efficiency: N processes on N GPUs against one, at
//! the same per-GPU batch. Samples/s are global (all ranks), read from rank 0's metrics.jsonl
//! over the steps after the first two (warm-up). Not a test: prints numbers.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or(29533)
}

struct Job<'a> {
    bin: &'a Path,
    run: PathBuf,
    procs: usize,
    threads: usize,
    batch: usize,
    steps: u64,
    device: &'a str,
}

/// Run the job to the end; (global samples/s averaged over the steps after warm-up, wall s).
fn run(job: &Job) -> anyhow::Result<(f64, f64)> {
    let _ = std::fs::remove_dir_all(&job.run);
    let mut args: Vec<String> = vec![
        "train".into(),
        "--config".into(),
        "configs/smoke.yaml".into(),
        "--run-dir".into(),
        job.run.display().to_string(),
    ];
    for s in [
        format!("train.steps={}", job.steps),
        format!("threads={}", job.threads),
        format!("data.batch_size={}", job.batch),
        format!("device={}", job.device),
        "train.checkpoint_every=1000".into(),
        "train.image_every=0".into(),
        "train.log_every=1".into(),
        "train.progress=false".into(),
    ] {
        args.push("--set".into());
        args.push(s);
    }
    let port = free_port();
    let t0 = std::time::Instant::now();
    let kids: Vec<_> = (0..job.procs)
        .map(|rank| {
            let mut c = Command::new(job.bin);
            c.args(&args).stdout(Stdio::null()).stderr(Stdio::piped());
            if job.procs > 1 {
                c.env("RANK", rank.to_string())
                    .env("LOCAL_RANK", rank.to_string())
                    .env("WORLD_SIZE", job.procs.to_string())
                    .env("LOCAL_WORLD_SIZE", job.procs.to_string())
                    .env("MASTER_ADDR", "127.0.0.1")
                    .env("MASTER_PORT", port.to_string());
            }
            c.spawn()
        })
        .collect::<Result<_, _>>()?;
    for k in kids {
        let out = k.wait_with_output()?;
        if !out.status.success() {
            anyhow::bail!("{}", String::from_utf8_lossy(&out.stderr));
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let sps: Vec<f64> = std::fs::read_to_string(job.run.join("metrics.jsonl"))?
        .lines()
        .skip(2)
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|j| j["samples_per_s"].as_f64())
        .collect();
    anyhow::ensure!(!sps.is_empty(), "no steps after the warm-up");
    let _ = std::fs::remove_dir_all(&job.run);
    Ok((sps.iter().sum::<f64>() / sps.len() as f64, wall))
}

fn main() -> anyhow::Result<()> {
    let bin = PathBuf::from(
        std::env::var("PDCAST_BIN").unwrap_or_else(|_| "target/release/pdcast".into()),
    );
    anyhow::ensure!(
        bin.is_file(),
        "{}: build pdcast first (make build)",
        bin.display()
    );
    let steps: u64 = env_or("PDCAST_BENCH_STEPS", 8);
    let tmp = std::env::temp_dir().join(format!("pdcast-bench-dist-{}", std::process::id()));
    let job = |procs, threads, batch, device| Job {
        bin: &bin,
        run: tmp.join(format!("{procs}x{threads}-{device}")),
        procs,
        threads,
        batch,
        steps,
        device,
    };
    println!("data-parallel throughput, smoke config (configs/smoke.yaml), {steps} steps, global batch 2:");
    let (a, wa) = run(&job(1, 2, 2, "cpu"))?;
    println!("  1 process  × 2 threads, batch 2:           {a:6.3} samples/s  (wall {wa:.1} s)");
    let (b, wb) = run(&job(2, 1, 1, "cpu"))?;
    println!("  2 processes × 1 thread, batch 1 each (Gloo): {b:6.3} samples/s  (wall {wb:.1} s); ratio {:.2}", b / a);
    let gpus = tch::Cuda::device_count() as usize;
    if gpus >= 2 {
        let per_gpu: usize = env_or("PDCAST_BENCH_GPU_BATCH", 2);
        let (one, _) = run(&job(1, 0, per_gpu, "cuda"))?;
        let (all, _) = run(&job(gpus, 0, per_gpu, "cuda"))?;
        println!(
            "  CUDA: 1 GPU {one:.2} samples/s, {gpus} GPUs {all:.2} samples/s (batch {per_gpu} per GPU): scaling efficiency {:.0} %",
            100.0 * all / (gpus as f64 * one)
        );
    } else {
        println!("  (fewer than 2 CUDA devices: no GPU scaling measured)");
    }
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(())
}
