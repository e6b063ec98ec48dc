//! `pdcast score`, `eval` and `predict` from the command line: hand-made PNG folders with known
//! scores and every input error of `score`; `eval` and `predict` on the synthetic KITTI-360 tree
//! with a 2-step smoke checkpoint trained here through the CLI.
mod common;
use common::{pdcast, repo, tmpdir};
use std::path::{Path, PathBuf};

fn png16(path: &Path, w: u32, h: u32, data: &[u16]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, data.to_vec())
        .unwrap()
        .save(path)
        .unwrap();
}

/// A 4x6 frame: road left, a car (11001) right, void bottom row (crowd is covered by the PQ unit
/// tests and the numpy parity cases).
fn frame() -> (Vec<u16>, Vec<u16>) {
    let (w, h) = (6usize, 4usize);
    let mut pan = vec![0u16; w * h];
    let mut depth = vec![0u16; w * h];
    for y in 0..h {
        for x in 0..w {
            pan[y * w + x] = match (y, x) {
                (3, _) => 32000,
                (_, 3..=5) => 11001,
                _ => 0,
            };
            depth[y * w + x] = ((5 + x) * 256) as u16;
        }
    }
    (pan, depth)
}

fn write_tree(root: &Path, horizons: &[i64], pan: &[u16], depth: &[u16]) {
    for h in horizons {
        png16(&root.join(format!("t+{h}/a_panoptic.png")), 6, 4, pan);
        png16(&root.join(format!("t+{h}/a_depth.png")), 6, 4, depth);
    }
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn score(gt: &Path, pred: &Path, out: Option<&Path>) -> std::process::Output {
    let mut a = vec![
        "score".to_string(),
        "--gt".into(),
        gt.display().to_string(),
        "--pred".into(),
        pred.display().to_string(),
        "--labels".into(),
        "codeps14".into(),
    ];
    if let Some(o) = out {
        a.extend(["--out".into(), o.display().to_string()]);
    }
    pdcast(&a.iter().map(|s| s.as_str()).collect::<Vec<_>>())
}

#[test]
fn score_perfect_and_imperfect_predictions() {
    let d = tmpdir("score-ok");
    let (pan, depth) = frame();
    write_tree(&d.join("gt"), &[0, 3], &pan, &depth);
    // perfect at t+0; at t+3 the car's left column is predicted as road and the depth of the
    // road columns is 30 % too far
    write_tree(&d.join("pred"), &[0], &pan, &depth);
    let bad_pan: Vec<u16> = pan
        .iter()
        .enumerate()
        .map(|(i, &v)| if i % 6 == 3 && v == 11001 { 0 } else { v })
        .collect();
    let bad_depth: Vec<u16> = depth
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if i % 6 < 3 {
                (v as f64 * 1.3) as u16
            } else {
                v
            }
        })
        .collect();
    write_tree(&d.join("pred"), &[3], &bad_pan, &bad_depth);
    let out = d.join("res/metrics.json");
    let o = score(&d.join("gt"), &d.join("pred"), Some(&out));
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let h0 = &j["horizons"]["t+0"];
    assert_eq!(h0["pq"], 100.0);
    assert_eq!(h0["pdcq"], 100.0);
    assert_eq!(h0["pdcq_u"]["0.1"], 100.0);
    assert_eq!(h0["depth"]["abs_rel"], 0.0);
    assert_eq!(h0["n_classes"], 2);
    // t+3: road 12 predicted px, 9 on GT road -> IoU 9/12; car 6 of 9 px -> IoU 6/9: PQ =
    // (3/4 + 2/3) / 2. At u = 0.1 and 0.25 the road pixels with bad depth are void: the 3 px left
    // of the road lie on the car (road FN + FP), so PDC-Q = (0 + 2/3) / 2; at u = 0.5 = PQ.
    let h3 = &j["horizons"]["t+3"];
    let close = |v: &serde_json::Value, want: f64| (v.as_f64().unwrap() - want).abs() < 1e-9;
    let pq = 100.0 * (0.75 + 2.0 / 3.0) / 2.0;
    let masked = 100.0 * (2.0 / 3.0) / 2.0;
    assert!(close(&h3["pq"], pq), "{h3}");
    assert!(
        close(&h3["pdcq_u"]["0.1"], masked) && close(&h3["pdcq_u"]["0.25"], masked),
        "{h3}"
    );
    assert!(close(&h3["pdcq_u"]["0.5"], pq), "{h3}");
    let pdcq3 = (2.0 * masked + pq) / 3.0;
    assert!(close(&h3["pdcq"], pdcq3));
    assert!(close(&j["pdcq"], (100.0 + pdcq3) / 2.0));
    assert!(
        (h3["depth"]["abs_rel"].as_f64().unwrap() - 0.5 * 0.3).abs() < 1e-3,
        "{h3}"
    );
    assert_eq!(j["label_set"], "codeps14");
    assert_eq!(j["frames"], 2);
    assert!(j["per_class"]["t+3"].is_array());
    let md = std::fs::read_to_string(d.join("res/report.md")).unwrap();
    assert!(
        md.contains("PDC-Q per depth threshold") && md.contains("| prediction |"),
        "{md}"
    );
    // no temporary files left behind
    let names: Vec<String> = std::fs::read_dir(d.join("res"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

fn assert_error(o: &std::process::Output, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.starts_with("error: "), "{e}");
    assert!(e.contains(needle), "expected `{needle}` in {e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn score_input_errors_name_the_file() {
    let d = tmpdir("score-err");
    let (pan, depth) = frame();
    let gt = d.join("gt");
    write_tree(&gt, &[0], &pan, &depth);
    // missing prediction
    let pred = d.join("pred");
    write_tree(&pred, &[0], &pan, &depth);
    std::fs::remove_file(pred.join("t+0/a_depth.png")).unwrap();
    assert_error(
        &score(&gt, &pred, None),
        "pred/t+0/a_depth.png: missing prediction",
    );
    // missing horizon folder
    let pred2 = d.join("pred2");
    write_tree(&pred2, &[1], &pan, &depth);
    assert_error(&score(&gt, &pred2, None), "pred2/t+0");
    // size mismatch
    let pred3 = d.join("pred3");
    write_tree(&pred3, &[0], &pan, &depth);
    png16(&pred3.join("t+0/a_panoptic.png"), 4, 6, &pan);
    assert_error(
        &score(&gt, &pred3, None),
        "pred3/t+0/a_panoptic.png: size 4x6 differs",
    );
    // wrong bit depth: an 8-bit grey PNG
    let pred4 = d.join("pred4");
    write_tree(&pred4, &[0], &pan, &depth);
    image::ImageBuffer::<image::Luma<u8>, _>::from_raw(6, 4, vec![0u8; 24])
        .unwrap()
        .save(pred4.join("t+0/a_depth.png"))
        .unwrap();
    assert_error(
        &score(&gt, &pred4, None),
        "pred4/t+0/a_depth.png: wrong bit depth",
    );
    // not a PNG at all
    std::fs::write(pred4.join("t+0/a_depth.png"), b"hello").unwrap();
    assert_error(&score(&gt, &pred4, None), "a_depth.png");
    // GT without horizon folders, unknown label set, nothing written on error
    assert_error(&score(&d, &pred, None), "no horizon folder");
    let o = pdcast(&[
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        gt.to_str().unwrap(),
        "--labels",
        "coco",
    ]);
    assert_error(&o, "--labels coco");
    let out = d.join("never/metrics.json");
    assert_error(&score(&gt, &pred, Some(&out)), "missing prediction");
    assert!(!out.exists());
}

fn input_frames() -> Vec<PathBuf> {
    let dir =
        repo("data/synthetic/kitti360/data_2d_raw/2013_05_28_drive_0000_sync/image_00/data_rect");
    (10..14).map(|i| dir.join(format!("{i:010}.png"))).collect()
}

#[test]
fn eval_and_predict_on_a_smoke_checkpoint() {
    common::smoke_data();
    let d = tmpdir("eval-predict");
    let run = d.join("run");
    let cfg = repo("configs/smoke.yaml");
    let o = pdcast(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--run-dir",
        run.to_str().unwrap(),
        "--set",
        "train.steps=2",
        "--set",
        "train.image_every=1",
    ]);
    assert!(o.status.success(), "train: {}", stderr(&o));
    let ckpt = run.join("step-00000002.safetensors");
    assert!(ckpt.is_file());

    // eval: both rows, every horizon, the baseline equal to the model at t+0
    let out = d.join("eval");
    let j = common::eval_json(&cfg, &[&ckpt], &out, 2, &["--save-predictions"]);
    // the labelled picture of the first sample, with the frame, GT panoptic and GT depth rows
    let pic = image::open(out.join("grid.png")).unwrap();
    assert!(
        pic.width() > 4 * 384 && pic.height() > 6 * 128,
        "{}x{}",
        pic.width(),
        pic.height()
    );
    for h in ["t+0", "t+1", "t+3", "t+5"] {
        for row in [&j, &j["last_seen_frame"]] {
            let x = &row["horizons"][h];
            assert_eq!(x["frames"], 2, "{h}");
            let p = x["pdcq"].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&p), "{h} pdcq {p}");
            assert!(x["depth"]["rmse"].as_f64().unwrap() > 0.0);
            assert!(x["pdcq_u"]["0.25"].is_number());
        }
    }
    assert_eq!(
        j["horizons"]["t+0"],
        j["last_seen_frame"]["horizons"]["t+0"]
    );
    assert_eq!(j["model"], "pdcast");
    // the frames eval saved, re-scored by the model-free `score` (an independent read of the
    // PNGs), give eval's numbers: PQ exactly, depth-based values up to the PNG's 1/256 m steps
    let frames = out.join("frames");
    let rescored = d.join("rescored.json");
    let o = pdcast(&[
        "score",
        "--gt",
        frames.join("gt").to_str().unwrap(),
        "--pred",
        frames.join("pred").to_str().unwrap(),
        "--labels",
        "codeps14",
        "--median-scaling",
        "--out",
        rescored.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "score: {}", stderr(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rescored).unwrap()).unwrap();
    for h in ["t+0", "t+1", "t+3", "t+5"] {
        let (a, b) = (&j["horizons"][h], &r["horizons"][h]);
        assert_eq!(b["frames"], 2, "{h}");
        for k in ["pq", "sq", "rq"] {
            assert_eq!(a[k], b[k], "{h} {k}: eval {} vs score {}", a[k], b[k]);
        }
        // PQ must be equal and the depth errors within what the PNGs' 1/256 m steps allow: GT
        // and prediction are both rounded (±1/512 m each), which moves a pixel's |d̂−d|/d by up
        // to ≈ (1 + |d̂−d|/d)/(256·d), ≈ 0.006 at 1 m for this barely trained model (abs_rel ≈
        // 0.5). PDC-Q combines both through a per-pixel threshold, so a step can flip a pixel,
        // and with it a segment match (IoU 0.5) of these 2-frame sets: one flip in one of the 14
        // classes moves it by up to ≈ 1/14 · 0.5.
        for (k, tol) in [
            ("pdcq", 0.04),
            ("depth.rmse", 0.02),
            ("depth.abs_rel", 0.006),
        ] {
            let get = |v: &serde_json::Value| {
                k.split('.')
                    .fold(v, |v, p| &v[p])
                    .as_f64()
                    .unwrap_or(f64::NAN)
            };
            let (x, y) = (get(a), get(b));
            common::measured(
                &format!("cli_eval/eval vs score {h} {k}"),
                (x - y).abs(),
                f64::NAN,
                tol,
            );
            assert!((x - y).abs() <= tol, "{h} {k}: eval {x} vs score {y}");
        }
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("| Last seen frame |") && md.contains("| pdcast |"),
        "{md}"
    );

    // the config's `postprocess` section is what eval applies: every stuff segment voided
    let out2 = d.join("eval-stuff");
    let set = ["--set", "postprocess.stuff_area=100000000"];
    let j2 = common::eval_json(&cfg, &[&ckpt], &out2, 1, &set);
    assert_eq!(j2["postprocess"]["stuff_area"], 100000000);
    assert_eq!(
        j2["horizons"]["t+0"]["pq_stuff"], 0.0,
        "{}",
        j2["horizons"]["t+0"]
    );

    // several checkpoints: one table, a row each, on the same frames (here the same model twice,
    // so the rows must agree)
    let out3 = d.join("eval-rows");
    let j3 = common::eval_json(&cfg, &[&ckpt, &ckpt], &out3, 1, &[]);
    let rows = j3["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["name"], "pdcast (2)");
    assert_eq!(rows[0]["horizons"], j3["horizons"]);
    let md = std::fs::read_to_string(out3.join("report.md")).unwrap();
    assert!(
        md.contains("| pdcast |")
            && md.contains("| pdcast (2) |")
            && md.contains("| Last seen frame |"),
        "{md}"
    );

    // predict: PNG encodings (docs/formats.md) at the input size, one folder per horizon, the grid
    let frames = input_frames();
    let fr: Vec<&str> = frames.iter().map(|p| p.to_str().unwrap()).collect();
    let pout = d.join("pred");
    let mut args = vec![
        "predict",
        "--config",
        cfg.to_str().unwrap(),
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--out",
        pout.to_str().unwrap(),
        "--frames",
    ];
    args.extend(&fr);
    let o = pdcast(&args);
    assert!(o.status.success(), "predict: {}", stderr(&o));
    for h in [0, 1, 3, 5] {
        for kind in ["panoptic", "depth"] {
            let p = pout.join(format!("t+{h}/0000000013_{kind}.png"));
            let img = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(img.color(), image::ColorType::L16, "{}", p.display());
            assert_eq!((img.width(), img.height()), (192, 64));
            let v = img.into_luma16().into_raw();
            if kind == "depth" {
                assert!(
                    v.iter().all(|&x| x > 0),
                    "every predicted pixel has a depth"
                );
            } else {
                assert!(
                    v.iter().all(|&x| x == 32000 || (x as u32) < 14 * 1000),
                    "ids of codeps14 or void"
                );
            }
        }
    }
    let grid = image::open(pout.join("grid.png")).unwrap();
    // labelled picture: 4 horizon columns of the feed ×2 (64 px high feeds are upscaled) plus
    // the row-name column; input, panoptic and depth rows plus headings, colour bar and legend
    assert!(
        grid.width() > 4 * 384 && grid.height() > 3 * 128,
        "{}x{}",
        grid.width(),
        grid.height()
    );
    // the prediction folder scores against itself perfectly
    let selfj = d.join("self.json");
    let o = score(&pout, &pout, Some(&selfj));
    assert!(o.status.success(), "{}", stderr(&o));
    let sj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&selfj).unwrap()).unwrap();
    for h in ["t+0", "t+5"] {
        let x = &sj["horizons"][h];
        assert_eq!(
            (x["pq"].as_f64(), x["pdcq"].as_f64()),
            (Some(100.0), Some(100.0)),
            "{h}"
        );
        assert_eq!(x["depth"]["abs_rel"].as_f64(), Some(0.0), "{h}");
    }
    // more frames than the model reads: the newest four are used, the output is the same
    let extra = d.join("pred5");
    let mut args5 = args.clone();
    let at = args5
        .iter()
        .position(|a| *a == pout.to_str().unwrap())
        .unwrap();
    args5[at] = extra.to_str().unwrap();
    args5.insert(args5.len() - 4, fr[3]);
    let o = pdcast(&args5);
    assert!(o.status.success(), "predict with 5 frames: {}", stderr(&o));
    for h in [0, 5] {
        let f = format!("t+{h}/0000000013_panoptic.png");
        assert_eq!(
            std::fs::read(pout.join(&f)).unwrap(),
            std::fs::read(extra.join(&f)).unwrap()
        );
    }

    // predict --set: the feed config's horizons overridden, only those are written
    let only = d.join("pred-set");
    let mut args_set = args.clone();
    args_set[at] = only.to_str().unwrap();
    args_set.splice(1..1, ["--set", "data.horizons=[3]"]);
    let o = pdcast(&args_set);
    assert!(o.status.success(), "predict --set: {}", stderr(&o));
    assert!(only.join("t+3/0000000013_depth.png").is_file());
    assert!(!only.join("t+1").exists() && !only.join("t+0").exists());
    assert_eq!(
        std::fs::read(pout.join("t+3/0000000013_panoptic.png")).unwrap(),
        std::fs::read(only.join("t+3/0000000013_panoptic.png")).unwrap()
    );

    // predict input errors
    let mut bad = fr.clone();
    let missing = d.join("nope.png");
    bad[1] = missing.to_str().unwrap();
    let run_p = |frames: &[&str]| {
        let mut a = vec![
            "predict",
            "--config",
            cfg.to_str().unwrap(),
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--out",
            d.join("bad").to_str().unwrap().to_owned().leak(),
            "--frames",
        ];
        a.extend(frames);
        pdcast(&a)
    };
    assert_error(&run_p(&bad), "nope.png");
    let text = d.join("text.png");
    std::fs::write(&text, b"not an image").unwrap();
    bad[1] = text.to_str().unwrap();
    assert_error(&run_p(&bad), "text.png");
    let small = d.join("small.png");
    image::RgbImage::new(20, 10).save(&small).unwrap();
    bad[1] = small.to_str().unwrap();
    assert_error(&run_p(&bad), "small.png: size 20x10 differs");
    assert_error(&run_p(&fr[..3]), "3 files given");
    assert!(!d.join("bad").exists(), "nothing written on error");
    let o = pdcast(&[
        "eval",
        "--config",
        cfg.to_str().unwrap(),
        "--checkpoint",
        d.join("none.safetensors").to_str().unwrap(),
    ]);
    assert_error(&o, "none.safetensors");
}
