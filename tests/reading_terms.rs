//! Reading terms (`data.horizons` Δ < 0, docs/config.md): the output of Δ = −j is the past frame
//! t−j decoded from its own encoder features. The reference is each model's own Δ = 0 on the
//! window shifted by j frames, whose last frame is that same frame: CoDEPS(+)'s Δ = 0 is the last
//! frame's features by construction, and PDCast's and [Depth + PS](+)'s with
//! `temporal.init: copy` (which passes F_t on exactly). Eval mode, so that no frame's output
//! depends on the others in the batch.
mod common;
use pdcast::config::Config;
use pdcast::model::task::HorizonOutputs;
use pdcast::run::build_task;
use tch::{Kind, Tensor};

fn flat(o: &HorizonOutputs) -> Vec<Tensor> {
    let mut v: Vec<Tensor> = o.disp.iter().map(Tensor::shallow_clone).collect();
    v.extend([o.semantic.shallow_clone(), o.center.shallow_clone()]);
    v.push(o.offset.shallow_clone());
    v
}

#[test]
fn a_reading_term_decodes_the_past_frame_itself() {
    for (model, sets) in [
        (
            "smoke",
            &["model.temporal.init=copy", "model.forecast.init=copy"][..],
        ),
        ("codeps_plus_smoke", &[][..]),
        (
            "depth_ps_plus_smoke",
            &["model.temporal.init=copy", "model.forecast.init=copy"][..],
        ),
    ] {
        // the k the model reads (CoDEPS(+)'s smoke config reads 2 of 3 loaded frames)
        let plain = Config::load(&common::repo(&format!("configs/{model}.yaml")), &[]).unwrap();
        let past = build_task(&plain).unwrap().model.past_frames();
        let n = past - 1; // reading terms Δ = −n..−1
        let hs: Vec<i64> = (-n..=1).collect();
        let mut all = vec![format!("data.horizons={hs:?}").replace(' ', "")];
        all.extend(sets.iter().map(|s| s.to_string()));
        let cfg = Config::load(&common::repo(&format!("configs/{model}.yaml")), &all).unwrap();
        tch::manual_seed(5);
        let task = build_task(&cfg).unwrap();
        let k = task.model.past_frames();
        assert_eq!(k, past, "{model}");
        let [h, w] = cfg.data.resize;
        // k + n frames: window j (j = 0..=n) is frames j..j+k, so its last frame is t−(n−j)
        let clip = Tensor::rand(
            [1, k + n, 3, h as i64, w as i64],
            (Kind::Float, task.vs.device()),
        );
        let newest = clip.narrow(1, n, k);
        let read = tch::no_grad(|| task.model.forward_t(&newest, &hs, false));
        for j in 1..=n {
            let window = clip.narrow(1, n - j, k);
            let copy = tch::no_grad(|| task.model.forward_t(&window, &[0], false));
            let (a, b) = (flat(&read[&-j]), flat(&copy[&0]));
            let mut worst: f64 = 0.0;
            let mut scale: f64 = 0.0;
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.size(), y.size(), "{model} Δ = -{j}");
                worst = worst.max((x - y).abs().max().double_value(&[]));
                scale = scale.max(y.abs().max().double_value(&[]));
            }
            println!("{model} Δ = -{j}: max |Δ| = {worst:.3e} of {scale:.3e}");
            // another frame's reading differs at O(scale); the encoder batch's layout gives ~1e-5
            assert!(
                worst <= 1e-3 * scale,
                "{model} Δ = -{j}: {worst} (scale {scale})"
            );
        }
        // and the reading terms are not the forecast: Δ = −1 differs from Δ = 0
        let d = (&read[&-1].semantic - &read[&0].semantic)
            .abs()
            .max()
            .double_value(&[]);
        assert!(d > 1e-3, "{model}: Δ = -1 equals Δ = 0 ({d})");
    }
}

#[test]
fn a_reading_term_before_the_window_is_refused() {
    // data.past_frames 4 (configs/smoke.yaml) allows Δ >= −3
    let cfg = Config::load(
        &common::repo("configs/smoke.yaml"),
        &["data.horizons=[-3,0,1]".to_string()],
    )
    .unwrap();
    assert!(build_task(&cfg).is_ok());
    let e = Config::load(
        &common::repo("configs/smoke.yaml"),
        &["data.horizons=[-4,0,1]".to_string()],
    )
    .and_then(|c| c.data.validate_values())
    .unwrap_err();
    assert!(format!("{e:#}").contains("data.horizons"), "{e:#}");
    // a model that reads fewer frames than the data loads: the task's own check names the key
    let cfg = Config::load(
        &common::repo("configs/codeps_plus_smoke.yaml"),
        &["data.horizons=[-2,0,1]".to_string()],
    )
    .unwrap();
    let e = build_task(&cfg)
        .err()
        .expect("Δ = -2 with k = 2 was accepted");
    assert!(format!("{e:#}").contains("data.horizons"), "{e:#}");
}

#[test]
fn current_frame_encoder_reads_frame_t_itself() {
    // `model.forecast.current_frame: encoder`, a random temporal module: Δ = 0 is frame t's own
    // features decoded (the reading term Δ = −1 of the window one frame later), and the past
    // frames move the forecast of Δ = 1 but not Δ = 0
    for model in ["smoke", "depth_ps_plus_smoke"] {
        let sets = [
            "data.horizons=[-1,0,1]".to_string(),
            "model.temporal.init=default".to_string(),
            "model.forecast.current_frame=encoder".to_string(),
        ];
        let cfg = Config::load(&common::repo(&format!("configs/{model}.yaml")), &sets).unwrap();
        tch::manual_seed(6);
        let task = build_task(&cfg).unwrap();
        let k = task.model.past_frames();
        let [h, w] = cfg.data.resize;
        let clip = Tensor::rand(
            [1, k + 1, 3, h as i64, w as i64],
            (Kind::Float, task.vs.device()),
        );
        let (older, newer) = (clip.narrow(1, 0, k), clip.narrow(1, 1, k));
        let a = tch::no_grad(|| task.model.forward_t(&older, &[0, 1], false));
        let b = tch::no_grad(|| task.model.forward_t(&newer, &[-1, 1], false));
        let worst = flat(&a[&0])
            .iter()
            .zip(flat(&b[&-1]))
            .map(|(x, y)| (x - y).abs().max().double_value(&[]))
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-3,
            "{model}: Δ = 0 is not frame t's reading ({worst})"
        );
        let moved = older.copy();
        let _ = moved.select(1, 0).g_add_scalar_(0.5);
        let c = tch::no_grad(|| task.model.forward_t(&moved, &[0, 1], false));
        let d0 = (&c[&0].semantic - &a[&0].semantic)
            .abs()
            .max()
            .double_value(&[]);
        let d1 = (&c[&1].semantic - &a[&1].semantic)
            .abs()
            .max()
            .double_value(&[]);
        assert!(d0 < 1e-4, "{model}: an earlier frame moved Δ = 0 ({d0})");
        assert!(
            d1 > 1e-4,
            "{model}: an earlier frame did not move Δ = 1 ({d1})"
        );
    }
}
