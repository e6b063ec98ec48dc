//! `model.forecast.reading_grad` (docs/config.md): the share of the forecast terms' gradient
//! (Δ > 0) that reaches the parts that also read frame t. The reference is autograd itself on a
//! model with the default share 1: the gradients of the reading terms alone (Δ = 0) and of the
//! whole loss. With share a, the trainer's backward must give the encoder, the spatio-temporal
//! module, the adapter and the decoders `g_read + a · (g_all − g_read)`, and the forecaster and
//! PoseNet `g_all`, for PDCast and for [Depth + PS](+) (whose two branches have their own names),
//! at shares 1, 0 and 0.5; and the outputs must not depend on it. Exactly so with eval-mode
//! BatchNorm; in train mode the decoders' batch statistics over the stacked horizons carry the
//! forecast terms into the encoder's side by a path the share does not cut, so there the adapter,
//! decoders, forecaster and PoseNet are checked.
mod common;
use pdcast::config::Config;
use pdcast::model::task::ForecastTask;
use pdcast::run::build_task;
use std::collections::BTreeMap;
use tch::Tensor;

fn task(model: &str, share: f64) -> (Config, ForecastTask) {
    let sets = [
        format!("data.root={}", common::smoke_data().display()),
        "data.horizons=[0,1]".to_string(),
        "model.encoder.drop_path_rate=0".to_string(),
        "data.batch_size=1".to_string(),
        format!("model.forecast.reading_grad={share}"),
    ];
    let cfg = Config::load(&common::repo(&format!("configs/{model}.yaml")), &sets).unwrap();
    tch::manual_seed(3);
    let task = build_task(&cfg).unwrap();
    (cfg, task)
}

/// Trainable variables by name.
fn trainable(t: &ForecastTask) -> BTreeMap<String, Tensor> {
    t.vs.variables()
        .into_iter()
        .filter(|(_, v)| v.requires_grad())
        .collect()
}

/// Gradients of `loss` for every trainable variable (zeros where unused).
fn grads_of(loss: &Tensor, vars: &BTreeMap<String, Tensor>) -> BTreeMap<String, Tensor> {
    let list: Vec<&Tensor> = vars.values().collect();
    let g = Tensor::run_backward(&[loss], &list, true, false);
    vars.iter()
        .zip(g)
        .map(|((k, v), g)| {
            let g = if g.defined() { g } else { v.zeros_like() };
            (k.clone(), g)
        })
        .collect()
}

fn part(name: &str) -> &'static str {
    let segs: Vec<&str> = name.split('.').collect();
    if segs.iter().any(|s| ["forecast", "pose"].contains(s)) {
        "forecaster or PoseNet"
    } else {
        "reading"
    }
}

/// What share `a` must give a variable, from the share-1 model's split of the loss.
fn expected(name: &str, share: f64, all: &Tensor, read: &Tensor) -> Tensor {
    match part(name) {
        "reading" => read + (all - read) * share,
        _ => all.shallow_clone(),
    }
}

#[test]
fn the_reading_parts_keep_their_share_of_the_forecast_gradient() {
    for model in ["smoke", "depth_ps_plus_smoke"] {
        let (cfg, full) = task(model, 1.0);
        let b = common::first_train_batch(&cfg, tch::Device::Cpu);
        let shared: Vec<(f64, ForecastTask)> = [1.0, 0.0, 0.5]
            .into_iter()
            .map(|a| {
                let (_, mut t) = task(model, a);
                t.vs.copy(&full.vs).unwrap();
                (a, t)
            })
            .collect();
        // eval-mode BatchNorm: the horizons' rows are decoded independently, so every weight's
        // gradient splits exactly into the reading terms' and the forecast terms'. In train mode
        // the decoders' batch statistics couple the rows, a path into the encoder that the share
        // does not cut (docs/config.md); there the decoders', the forecaster's and PoseNet's
        // gradients are still exact.
        for train in [false, true] {
            tch::manual_seed(9);
            let (losses, out_full) = full.losses(&b, train).unwrap();
            let forecast = losses.forecast.as_ref().expect("a forecast part at Δ = 1");
            let vars = trainable(&full);
            let g_all = grads_of(&losses.total, &vars);
            let g_read = grads_of(&(&losses.total - forecast), &vars);
            for (share, t) in &shared {
                tch::manual_seed(9);
                let (l, out) = t.losses(&b, train).unwrap();
                // the forward pass does not depend on the share
                let d = (&l.total - &losses.total).abs().double_value(&[]);
                assert!(
                    d <= 1e-5 * losses.total.abs().double_value(&[]),
                    "{model}: loss {d}"
                );
                let d = (&out[&1].semantic - &out_full[&1].semantic).abs().max();
                assert!(d.double_value(&[]) <= 1e-5, "{model}: Δ = 1 outputs differ");
                for v in trainable(t).values() {
                    let mut g = v.grad();
                    if g.defined() {
                        let _ = g.zero_();
                    }
                }
                pdcast::train::backward(t, &l.total, &l, 1).unwrap();
                // per variable: err / (the scale of the gradients subtracted), where exact; over
                // the reading variables together: |got − want|² and |g_all − g_read|²
                let (mut checked, mut worst) = (0, 0.0f64);
                let (mut err2, mut gap2, mut read2) = (0.0f64, 0.0f64, 0.0f64);
                for (name, v) in trainable(t) {
                    let reading = part(&name) == "reading";
                    // train mode: the decoders' batch statistics reach the encoder's side
                    let coupled = train && ["encoder", "temporal"].iter().any(|p| name.contains(p));
                    if coupled {
                        continue;
                    }
                    let want = expected(&name, *share, &g_all[&name], &g_read[&name]);
                    let got = v.grad();
                    let got = if got.defined() { got } else { v.zeros_like() };
                    let sq = |x: &Tensor| x.square().sum(tch::Kind::Double).double_value(&[]);
                    let gap = &g_all[&name] - &g_read[&name];
                    if reading {
                        checked += 1;
                        err2 += sq(&(&got - &want));
                        gap2 += sq(&gap);
                        read2 += sq(&g_read[&name]);
                    }
                    // train mode: a few weights' gradients are sums that cancel to a small part of
                    // their terms (BatchNorm over the stacked rows), so the share's subtraction, a
                    // different order of the same sums, moves them by up to 2 % of their own
                    // size; they are judged together below
                    if reading && train {
                        continue;
                    }
                    let scale = [&want, &g_all[&name], &g_read[&name]]
                        .iter()
                        .map(|g| g.abs().max().double_value(&[]))
                        .fold(1e-8, f64::max);
                    let err = (&got - &want).abs().max().double_value(&[]);
                    worst = worst.max(err / scale);
                    assert!(
                        err <= 1e-4 * scale + 1e-9,
                        "{model} share {share} train {train}: {name} ({}) off by {err:.3e} of {scale:.3e}",
                        part(&name)
                    );
                }
                // the forecast terms reach the reading variables at a size comparable to the
                // reading terms (so the shares are told apart), and the share's part of them
                // comes out within 1e-4 of its size (measured: under 1e-6)
                let (rel, moved) = ((err2 / gap2).sqrt(), (gap2 / read2).sqrt());
                assert!(checked > 50, "{model}: {checked} reading variables");
                assert!(
                    moved > 0.1,
                    "{model}: the forecast gradient is {moved} of the reading one"
                );
                let removed = 1.0 - share;
                assert!(
                    rel <= 1e-4 * removed + 1e-6,
                    "{model} share {share} train {train}: reading gradients off by {rel:.2e} of the forecast part"
                );
                println!(
                    "{model} share {share} train {train}: {checked} reading variables, off by \
                     {rel:.2e} of the forecast part (|forecast| / |reading| = {moved:.2}); worst \
                     exact-checked variable {worst:.2e}"
                );
            }
        }
    }
}

#[test]
fn a_share_outside_zero_to_one_is_refused() {
    let out = common::pdcast(&[
        "check-data",
        "--config",
        common::repo("configs/smoke.yaml").to_str().unwrap(),
        "--set",
        &format!("data.root={}", common::smoke_data().display()),
        "--set",
        "model.forecast.reading_grad=1.5",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("model.forecast.reading_grad"), "{err}");
}
