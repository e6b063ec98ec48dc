//! Data-loader throughput (samples/s) on a synthetic KITTI-360 tree at the paper's 192×704:
//! k = 4 past frames, Δ ∈ {0, 1, 3, 5}, photometric sources ±1 (10 decoded frames and 4
//! target sets per sample). Cold = first pass (LiDAR projected and cached), warm = cached.
//! Then, single-threaded, the cost of each stage (best of 5, so that other load on the machine
//! shows less). Run: `cargo bench --bench data_loader` (same environment as `make build`);
//! `PDCAST_BENCH_WORKERS=N` sets the worker count (default: all cores).
use pdcast::data::bench::bench_loader;
use pdcast::data::config::DataConfig;
use pdcast::data::loader::Draw;
use pdcast::data::pipeline::{build_dataset, open_reader, Role};
use pdcast::data::synth::{generate, Dataset, GenRequest};
use std::time::Instant;

/// Best wall time of `n` runs, in ms.
fn best(n: u64, mut f: impl FnMut(u64) -> anyhow::Result<()>) -> anyhow::Result<f64> {
    let mut t = f64::MAX;
    for i in 0..n {
        let s = Instant::now();
        f(i)?;
        t = t.min(s.elapsed().as_secs_f64() * 1e3);
    }
    Ok(t)
}

fn main() -> anyhow::Result<()> {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("target/bench-data/kitti360-192x704");
    if !root.join("synthetic_manifest.json").exists() {
        let _ = std::fs::remove_dir_all(&root);
        let req = GenRequest {
            dataset: Dataset::Kitti360,
            out: root.clone(),
            sequences: 2,
            frames: 50,
            height: 192,
            width: 704,
            seed: 0,
            threads: 0,
            supersample: 1,
            progress: false,
        };
        generate(&req)?;
    }
    let cache = root.join("bench-cache");
    let _ = std::fs::remove_dir_all(&cache);
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let workers: usize = std::env::var("PDCAST_BENCH_WORKERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(cores);
    let cfg = DataConfig {
        root: root.display().to_string(),
        batch_size: 4,
        workers,
        prefetch: 4,
        cache_dir: cache.display().to_string(),
        ..Default::default()
    };
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "data loader, KITTI-360 synthetic 192x704, batch {}, {} workers, {} cores, device cpu, load average {}",
        cfg.batch_size,
        workers,
        cores,
        load.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
    );
    let runs = [
        ("train, cold cache", Role::Train, true),
        ("train, warm cache", Role::Train, true),
        ("val, cold cache", Role::Val, false),
        ("val (no augmentation)", Role::Val, true),
    ];
    for (what, role, print) in runs {
        let r = bench_loader(&cfg, role, 8, tch::Device::Cpu)?;
        if !print {
            continue;
        }
        let cpu = r
            .cpu_seconds
            .map(|c| format!(", {:.0} ms CPU per sample", c * 1e3 / r.samples as f64))
            .unwrap_or_default();
        println!(
            "  {what:<24} {:>7.1} samples/s ({} samples in {:.2} s{cpu}, frames {:?})",
            r.samples_per_s, r.samples, r.seconds, r.frames_shape
        );
    }
    println!("single-threaded cost per sample (best of 5, warm cache):");
    let reader = open_reader(&cfg, &cfg.datasets()[0], "train", Role::Train)?;
    let ms = best(5, |_| reader.load(0).map(|_| ()))?;
    println!("  decode + resize + depth (10 frames, 4 label sets) {ms:>7.1} ms");
    let (val, train) = (
        build_dataset(&cfg, Role::Val)?,
        build_dataset(&cfg, Role::Train)?,
    );
    let draw = |i| Draw {
        sample_seed: i,
        batch_seed: 1,
    };
    let ms = best(5, |i| val.sample(0, draw(i)).map(|_| ()))?;
    println!("  + targets (val sample)                            {ms:>7.1} ms");
    let ms = best(5, |i| train.sample(0, draw(i)).map(|_| ()))?;
    println!("  + crop, flip, colour jitter (train sample)        {ms:>7.1} ms");
    let batch = (0..cfg.batch_size)
        .map(|i| train.sample(i, draw(1)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let ms = best(5, |_| {
        pdcast::data::collate(&batch, tch::Device::Cpu).map(|_| ())
    })?;
    println!(
        "  collate a batch of {} on the CPU                   {ms:>7.1} ms",
        cfg.batch_size
    );
    Ok(())
}
