//! Streaming (issue 14): the split forward (`encode_frames` per frame, `forward_encoded` on a
//! window of cached features) equals the whole forward for every model; the content-keyed eval
//! cache gives the same outputs as recomputing each window; `pdcast stream` over a sequence of
//! the smoke tree writes, for each step, the PNGs `pdcast predict` writes for the same window,
//! and a GIF with one frame per step showing the dataset's GT.
use pdcast::config::Config;
use pdcast::model::stream::{FeatureCache, FrameRing};
use pdcast::model::task::HorizonOutputs;
use pdcast::run::build_task;
use std::collections::BTreeMap;
use tch::{Device, Kind, Tensor};

mod common;

/// Largest difference over every output of every horizon, relative to the output's largest
/// magnitude (at least 1).
fn max_diff(a: &BTreeMap<i64, HorizonOutputs>, b: &BTreeMap<i64, HorizonOutputs>) -> f64 {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    let d = |x: &Tensor, y: &Tensor| {
        let scale = y.abs().max().double_value(&[]).max(1.0);
        (x - y).abs().max().double_value(&[]) / scale
    };
    a.iter()
        .map(|(h, x)| {
            let y = &b[h];
            let mut m = d(&x.semantic, &y.semantic)
                .max(d(&x.center, &y.center))
                .max(d(&x.offset, &y.offset));
            for (p, q) in x.disp.iter().zip(&y.disp) {
                m = m.max(d(p, q));
            }
            m
        })
        .fold(0.0, f64::max)
}

#[test]
fn split_forward_equals_the_whole_forward_for_every_model() {
    let _g = tch::no_grad_guard();
    // (config, tolerance relative to the outputs' magnitude): encoding one frame or a batch of
    // frames picks different convolution kernels, whose float rounding through a randomly
    // initialised ResNet-101 (CoDEPS(+)) reaches 1.2e-5 of outputs near 70 (measured); in double
    // precision every model agrees to 1e-9, but a double ResNet-101 takes minutes here
    for (config, tol) in [
        ("smoke.yaml", 1e-5),
        ("codeps_plus_smoke.yaml", 1e-4),
        ("depth_ps_plus_smoke.yaml", 1e-5),
    ] {
        tch::manual_seed(1);
        let path = common::repo(&format!("configs/{config}"));
        let cfg = Config::load(&path, &["model.init=[]".into()]).unwrap();
        let task = build_task(&cfg).unwrap();
        let model = task.model.as_ref();
        let [h, w] = cfg.data.resize;
        let k = model.past_frames();
        let horizons = cfg.data.horizons.clone();
        // a video of k + 2 frames: three windows
        let video = Tensor::rand([k + 2, 3, h as i64, w as i64], (Kind::Float, Device::Cpu));
        let mut ring = FrameRing::new(k as usize);
        let mut cache = FeatureCache::new();
        let mut windows = vec![];
        for i in 0..k + 2 {
            ring.push(model.encode_frames(&video.narrow(0, i, 1), false));
            if !ring.is_full() {
                continue;
            }
            let window = video.narrow(0, i + 1 - k, k).unsqueeze(0); // [1, k, 3, H, W]
            let whole = model.forward_t(&window, &horizons, false);
            let d = max_diff(&ring.forecast(model, &horizons), &whole);
            // floor: the whole forward (the reference) at another thread count; the tolerance
            // is the larger of the measured kernel bound above and 4 × that floor
            let floor =
                common::thread_floor(|| model.forward_t(&window, &horizons, false), max_diff);
            let tol = common::tol_from_floor(floor, 4.0, 64.0, 1.0).max(tol);
            common::measured(
                &format!("stream/split forward {config} window {i}"),
                d,
                floor,
                tol,
            );
            assert!(
                d <= tol,
                "{config}: window ending at {i}: stream differs by {d} (tol {tol})"
            );
            windows.push(window);
        }
        // eval's cache on a batch of the three overlapping windows, then on the next batch
        let batch = Tensor::cat(&windows, 0); // [3, k, 3, H, W]
        let whole = model.forward_t(&batch, &horizons, false);
        let d = max_diff(&cache.forecast(model, &batch, &horizons), &whole);
        common::measured(&format!("stream/cached batch {config}"), d, f64::NAN, tol);
        assert!(d <= tol, "{config}: cached batch differs by {d}");
        assert_eq!(
            (cache.misses, cache.hits),
            (k as usize + 2, 2 * k as usize - 2),
            "{config}: each distinct frame encoded once"
        );
        let again = cache.forecast(model, &batch.narrow(0, 1, 2), &horizons);
        assert!(
            max_diff(
                &again,
                &model.forward_t(&batch.narrow(0, 1, 2), &horizons, false)
            ) <= tol
        );
        assert_eq!(
            cache.misses,
            k as usize + 2,
            "{config}: the next batch reuses the features"
        );
    }
}

/// A smoke-tree sequence's frames, in order.
fn sequence_frames(root: &std::path::Path) -> Vec<std::path::PathBuf> {
    let raw = root.join("data_2d_raw");
    let mut seqs: Vec<_> = std::fs::read_dir(&raw)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    seqs.sort();
    let dir = seqs.last().unwrap().join("image_00").join("data_rect");
    let mut frames: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    frames.sort();
    frames
}

#[test]
fn stream_writes_what_predict_writes_and_a_gif_with_gt() {
    let root = common::smoke_data();
    let d = common::tmpdir("stream");
    let run = d.join("run");
    let cfg = common::repo("configs/smoke.yaml");
    let o = common::pdcast(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--run-dir",
        run.to_str().unwrap(),
        "--stop-at-step",
        "0",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ckpt = run.join("step-00000000.safetensors");
    let frames: Vec<_> = sequence_frames(&root).into_iter().take(9).collect();
    let root_set = format!("data.root={}", root.display());
    let mut args = vec![
        "stream".to_string(),
        "--config".into(),
        cfg.display().to_string(),
        "--set".into(),
        root_set,
        "--checkpoint".into(),
        ckpt.display().to_string(),
        "--out".into(),
        d.join("stream").display().to_string(),
        "--frames".into(),
    ];
    args.extend(frames.iter().map(|f| f.display().to_string()));
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = common::pdcast(&argv);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("9 frames, 6 steps"), "{stdout}");
    assert!(!stdout.contains("GT shown for 0 steps"), "{stdout}");
    // predict on the last window writes the same PNGs as the stream's last step
    let last = &frames[frames.len() - 4..];
    let mut pargs = vec![
        "predict".to_string(),
        "--config".into(),
        cfg.display().to_string(),
        "--checkpoint".into(),
        ckpt.display().to_string(),
        "--out".into(),
        d.join("predict").display().to_string(),
        "--frames".into(),
    ];
    pargs.extend(last.iter().map(|f| f.display().to_string()));
    let pargv: Vec<&str> = pargs.iter().map(String::as_str).collect();
    let o = common::pdcast(&pargv);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stem = last[3].file_stem().unwrap().to_string_lossy().into_owned();
    for h in ["t+0", "t+1", "t+3", "t+5"] {
        for suffix in ["_panoptic.png", "_depth.png"] {
            let read = |who: &str| {
                image::open(d.join(who).join(h).join(format!("{stem}{suffix}")))
                    .unwrap()
                    .into_luma16()
                    .into_raw()
            };
            let (s, p) = (read("stream"), read("predict"));
            assert_eq!(s.len(), p.len());
            let differ = s.iter().zip(&p).filter(|(a, b)| a != b).count();
            // the same window through the split and the whole forward: at most float rounding
            assert!(
                differ * 1000 <= s.len(),
                "{h}{suffix}: {differ} pixels differ"
            );
        }
        // one PNG pair per step
        let n = std::fs::read_dir(d.join("stream").join(h)).unwrap().count();
        assert_eq!(n, 2 * 6, "{h}");
    }
    let gif = std::fs::File::open(d.join("stream").join("stream.gif")).unwrap();
    let dec = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(gif)).unwrap();
    let n = image::AnimationDecoder::into_frames(dec).count();
    assert_eq!(n, 6, "one GIF frame per step");
    // too few frames, and a missing file, are clear errors
    let o = common::pdcast(&[
        "stream",
        "--config",
        cfg.to_str().unwrap(),
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--out",
        d.join("x").to_str().unwrap(),
        "--frames",
        frames[0].to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("error: --frames"));
    std::fs::remove_dir_all(d).unwrap();
}
