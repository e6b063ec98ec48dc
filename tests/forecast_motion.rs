//! Does the forecaster learn motion? The motion probe (tests/motion_probe/mod.rs) trains PDCast's
//! spatio-temporal module and forecaster alone on moving feature maps.
mod motion_probe;
use motion_probe::{run, Model, Motion, Setting};
use pdcast::model::forecast::ForecastInit;
use pdcast::model::st_conv::StConvConfig;
use pdcast::model::temporal::TemporalInit;

fn env_or<T: std::str::FromStr>(k: &str, d: T) -> T {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

fn model_named(name: &str) -> Model {
    let (t, f) = name.split_once('/').unwrap_or((name, "copy"));
    if t == "stconv" {
        return Model::StConv(StConvConfig::default());
    }
    let t = match t {
        "copy" => TemporalInit::Copy,
        "copy_open" => TemporalInit::CopyOpen,
        "copy_gate" => TemporalInit::CopyGate,
        "default" => TemporalInit::Default,
        o => panic!("temporal init {o}"),
    };
    let f = match f {
        "copy" => ForecastInit::Copy,
        "default" => ForecastInit::Default,
        o => panic!("forecast init {o}"),
    };
    Model::pdcast(t, f)
}

/// The sweep behind docs/results.md's probe table: `PROBE_MODELS=copy/copy,stconv
/// PROBE_LRS=3e-4,1e-3 PROBE_STEPS=600 PROBE_MOTION=translate|zoom cargo test --release --test
/// forecast_motion -- --ignored --nocapture sweep`.
#[test]
#[ignore]
fn sweep() {
    let models = std::env::var("PROBE_MODELS").unwrap_or("copy/copy,stconv".into());
    let lrs = std::env::var("PROBE_LRS").unwrap_or("3e-4".into());
    let motion = match std::env::var("PROBE_MOTION").as_deref() {
        Ok("zoom") => Motion::Zoom {
            max: env_or("PROBE_MAX", 0.05),
        },
        _ => Motion::Translate {
            max: env_or("PROBE_MAX", 0.5),
        },
    };
    let cut_past = env_or("PROBE_CUT", 0) == 1;
    for m in models.split(',') {
        for lr in lrs.split(',') {
            let s = Setting {
                model: model_named(m),
                motion,
                lr: lr.parse().unwrap(),
                steps: env_or("PROBE_STEPS", 600),
                batch: env_or("PROBE_BATCH", 8),
                every: env_or("PROBE_EVERY", 50),
                cut_past,
                seed: env_or("PROBE_SEED", 0),
            };
            let o = run(&s);
            let curve: Vec<String> = o
                .curve
                .iter()
                .map(|(k, r)| format!("{k}:{:.2}/{:.2}/{:.2}", r[0], r[1], r[2]))
                .collect();
            println!(
                "probe {m} lr {lr} {motion:?} cut {cut_past}: half@t+3 {:?} grads0 {:?} grads1 {:?} {:.0}s\n  {}",
                o.half_at,
                o.frame_grad[0].map(|g| format!("{g:.1e}")),
                o.frame_grad[1].map(|g| format!("{g:.1e}")),
                o.secs,
                curve.join(" ")
            );
        }
    }
}

/// The share of the loss gradient at the k past frames' features that reaches the earlier
/// three (t−3 … t−1) rather than frame t, after the run.
fn past_share(o: &motion_probe::Outcome) -> f64 {
    let g = o.frame_grad[1];
    (g[0] + g[1] + g[2]) / g.iter().sum::<f64>()
}

fn short_run(model: Model, cut_past: bool) -> motion_probe::Outcome {
    run(&Setting {
        model,
        motion: Motion::Translate { max: 0.5 },
        lr: 3e-4, // the benchmark's
        steps: 25,
        batch: 2,
        every: 25,
        cut_past,
        seed: 0,
    })
}

/// What reaches the past frames in 25 Adam steps (batch 2, as the benchmark's) at the benchmark's learning rate
/// (docs/results.md, "The motion probe"): under the benchmark's inits (`temporal.init: copy`,
/// `forecast.init: copy`) the earlier frames get no gradient at all at the start (the DPC's
/// output and the merge's context half are both zero: a saddle) and under 1 % of it after 25
/// steps, while CoDEPS(+)'s block, which also starts as the copy (a
/// zero last convolution), passes them a share that grows from its first step. With the past
/// cut off (`cut_past`: every past frame fed as frame t) the block's share is zero and the
/// second assertion fails (run once, docs/results.md).
#[test]
fn the_benchmark_init_keeps_the_past_out_and_the_codeps_block_lets_it_in() {
    let pd = short_run(Model::pdcast(TemporalInit::Copy, ForecastInit::Copy), false);
    assert!(
        pd.frame_grad[0][..3].iter().all(|&g| g == 0.0),
        "{:?}",
        pd.frame_grad
    );
    assert!(pd.frame_grad[0][3] > 0.0);
    let pd_share = past_share(&pd);
    assert!(pd_share < 0.01, "PDCast's past share {pd_share}");
    let st = short_run(Model::StConv(StConvConfig::default()), false);
    let st_share = past_share(&st);
    eprintln!("past share after 25 steps: PDCast {pd_share:.2e}, CoDEPS(+)'s block {st_share:.2e}");
    assert!(
        st_share > 5.0 * pd_share.max(1e-3),
        "block {st_share} vs PDCast {pd_share}"
    );
}
