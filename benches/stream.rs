//! `make bench`: what the streaming split saves (docs/benchmarks.md).
//!
//! 1. Per new frame of a video, `pdcast stream`'s work (encode the new frame, then the temporal
//!    module, forecaster and decoders on the cached window) against recomputing the whole
//!    window (`forward_t` on k frames), for PDCast at the paper's size (`PDCAST_STREAM_CONFIG`,
//!    default configs/pdcast_kitti360.yaml: Swin-T, 192×704, k = 4, four horizons; random
//!    weights), inference mode, batch 1, on the device the config names.
//! 2. `pdcast eval`'s time on the smoke tree's validation split with the feature cache and
//!    without it (configs/smoke.yaml, randomly initialised PDCast), and the outputs' agreement.
//!
//! Not a test: prints numbers.
use pdcast::config::Config;
use pdcast::metrics::depth::DepthConfig;
use pdcast::metrics::evaluate::{evaluate, EvalOptions};
use pdcast::model::stream::FrameRing;
use pdcast::run::build_task;
use std::time::Instant;
use tch::{Kind, Tensor};

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// Median of `reps` timings of `f` (seconds), after one warm-up call.
fn median_secs(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn per_frame_cost() -> anyhow::Result<()> {
    let path = std::env::var("PDCAST_STREAM_CONFIG")
        .unwrap_or_else(|_| "configs/pdcast_kitti360.yaml".into());
    let cfg = Config::load(
        std::path::Path::new(&path),
        &["model.init=[]".into(), "device=cpu".into()],
    )?;
    if cfg.threads > 0 {
        tch::set_num_threads(cfg.threads);
    }
    let task = build_task(&cfg)?;
    let model = task.model.as_ref();
    let dev = task.vs.device();
    let [h, w] = cfg.data.resize;
    let k = model.past_frames();
    let horizons = cfg.data.horizons.clone();
    let reps = env_or("PDCAST_STREAM_REPS", 3);
    let _g = tch::no_grad_guard();
    let video = Tensor::rand([k + 1, 3, h as i64, w as i64], (Kind::Float, dev));
    let window = video.narrow(0, 1, k).unsqueeze(0);
    let whole = median_secs(reps, || {
        let _ = model.forward_t(&window, &horizons, false);
    });
    let mut ring = FrameRing::new(k as usize);
    for i in 0..k {
        ring.push(model.encode_frames(&video.narrow(0, i, 1), false));
    }
    let new_frame = video.narrow(0, k, 1);
    let (mut enc, mut rest) = (vec![], vec![]);
    let step = median_secs(reps, || {
        let t = Instant::now();
        ring.push(model.encode_frames(&new_frame, false));
        enc.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let _ = ring.forecast(model, &horizons);
        rest.push(t.elapsed().as_secs_f64());
    });
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "stream per new frame, {} at {h}x{w}, k = {k}, horizons {:?}, {:?}, {} threads, median of {reps}:",
        cfg.model.name,
        horizons,
        dev,
        tch::get_num_threads()
    );
    println!(
        "  recompute the window (forward_t on {k} frames)   {whole:.3} s\n  stream (encode 1 frame + \
         temporal/forecast/decoders) {step:.3} s  (encode {:.3} s, rest {:.3} s)\n  speed-up {:.2}x",
        med(&mut enc),
        med(&mut rest),
        whole / step
    );
    Ok(())
}

fn eval_cache() -> anyhow::Result<()> {
    let cfg = Config::load(
        std::path::Path::new("configs/smoke.yaml"),
        &["device=cpu".into()],
    )?;
    let task = build_task(&cfg)?;
    let limit = env_or("PDCAST_STREAM_EVAL_SAMPLES", 16);
    let run = |cache: bool| {
        let opts = EvalOptions {
            post: cfg.postprocess,
            depth: DepthConfig::default(),
            max_samples: limit,
            save: None,
            feature_cache: cache,
            resolution: Default::default(),
        };
        evaluate(&cfg, &task, &opts)
    };
    let on = run(true)?;
    let off = run(false)?;
    println!(
        "eval on the smoke tree's validation split ({} samples, k = {}, PDCast smoke config): \
         feature cache on {:.2} s, off {:.2} s ({:.2}x); PDC-Q mean {:.4} vs {:.4}",
        on.samples,
        cfg.data.past_frames,
        on.seconds,
        off.seconds,
        off.seconds / on.seconds,
        on.model.pdcq_mean().unwrap_or(f64::NAN),
        off.model.pdcq_mean().unwrap_or(f64::NAN)
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    per_frame_cost()?;
    eval_cache()
}
