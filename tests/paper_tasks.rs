//! The paper's three tasks end to end on synthetic trees in the published layouts: Cityscapes
//! panoptic forecasting (Graber et al.'s frames), KITTI Eigen depth forecasting (every Eigen
//! entry the target of every horizon, Garg crop) and Cityscapes-DVPS panoptic-depth forecasting
//! (per-snippet intrinsics from Cityscapes camera files). Each shipped config trains a step at a
//! tiny width, is evaluated, and its report leads with the paper's table.
mod common;
use common::{pdcast, tmpdir};
use pdcast::data::config::{DataConfig, DatasetKind, EntryFrame};
use pdcast::data::labels::LabelSet;
use pdcast::data::loader::{Dataset, Draw};
use pdcast::data::pipeline::{build_dataset, Role};
use std::path::{Path, PathBuf};

const DRAW: Draw = Draw {
    sample_seed: 1,
    batch_seed: 2,
};

fn gen(kind: &str, dir: &Path, extra: &[&str]) -> PathBuf {
    common::gen_tree(kind, dir, extra)
}

fn manifest(root: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(root.join("synthetic_manifest.json")).unwrap())
        .unwrap()
}

/// Intrinsics of the manifest's sequence `name`.
fn camera(m: &serde_json::Value, name: &str) -> [f64; 4] {
    let s = m["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no sequence {name}"));
    let c = &s["camera"];
    ["fx", "fy", "cx", "cy"].map(|k| c[k].as_f64().unwrap())
}

/// RGB HWC → the CHW planes a sample stores.
fn chw(p: &Path) -> Vec<u8> {
    let img = image::open(p).unwrap().into_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.into_raw();
    let mut out = vec![0u8; raw.len()];
    for i in 0..h * w {
        for c in 0..3 {
            out[c * h * w + i] = raw[3 * i + c];
        }
    }
    out
}

fn close(a: [f64; 4], b: [f64; 4]) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6)
}

#[test]
fn cityscapes_reader_follows_graber_frames() {
    let dir = tmpdir("cityscapes-reader");
    let root = gen(
        "cityscapes",
        &dir,
        &["--sequences", "3", "--height", "64", "--width", "128"],
    );
    let m = manifest(&root);
    let c = DataConfig {
        kind: DatasetKind::Cityscapes,
        root: root.display().to_string(),
        resize: [64, 128],
        label_set: LabelSet::Cityscapes19,
        frame_stride: 3,
        horizons: vec![0, 1, 3],
        entry_frame: EntryFrame::EachTarget,
        ..Default::default()
    };
    // horizons in one group must all land on the annotated frame
    let bad = DataConfig {
        entry_frame: EntryFrame::Anchor,
        ..c.clone()
    };
    let e = build_dataset(&bad, Role::Train)
        .err()
        .expect("anchor entries");
    assert!(format!("{e:#}").contains("each-target"), "{e:#}");
    let ds = build_dataset(&c, Role::Val).unwrap();
    // one val snippet (munster), one group per horizon
    assert_eq!(ds.len(), 3);
    for (i, h) in [0i64, 1, 3].into_iter().enumerate() {
        let s = ds.sample(i, DRAW).unwrap();
        let anchor = 19 - 3 * h;
        assert_eq!(s.name, format!("cityscapes/munster_000000_{anchor:06}"));
        assert_eq!(s.targets.len(), 1);
        assert_eq!(s.targets[0].horizon, h);
        // the past frames are every 3rd frame up to t (no photometric sources at evaluation)
        let plane = 3 * 64 * 128;
        for (k, &fi) in s.input_frames.iter().enumerate() {
            let f = anchor - 3 * (3 - k as i64);
            let png = root.join(format!(
                "leftImg8bit_sequence/val/munster/munster_000000_{f:06}_leftImg8bit.png"
            ));
            assert_eq!(
                &s.images[fi * plane..(fi + 1) * plane],
                chw(&png).as_slice(),
                "frame {f}"
            );
        }
        let t = &s.targets[0];
        let tf = t.frame;
        let png =
            root.join("leftImg8bit_sequence/val/munster/munster_000000_000019_leftImg8bit.png");
        assert_eq!(
            &s.images[tf * plane..(tf + 1) * plane],
            chw(&png).as_slice()
        );
        // the city's own camera file, not the default intrinsics
        assert!(
            close(s.intrinsics, camera(&m, "munster_000000")),
            "{:?}",
            s.intrinsics
        );
        // labels: trainIds of the label ids, every car/person pixel a numbered instance
        let p = t.panoptic.as_ref().unwrap();
        let ids =
            image::open(root.join("gtFine/val/munster/munster_000000_000019_gtFine_labelIds.png"))
                .unwrap()
                .into_luma8()
                .into_raw();
        let lut = LabelSet::Cityscapes19.raw_id_table();
        for (k, &id) in ids.iter().enumerate() {
            assert_eq!(p.semantic[k] as u8, lut[id as usize]);
            if id == 24 || id == 26 {
                assert!(
                    p.panoptic[k] % 1000 > 0,
                    "thing pixel {k} without an instance"
                );
            }
        }
        // depth from the disparity map matches the exact depth within its quantisation
        let exact = image::open(
            root.join("synthetic_exact_depth/val/munster/munster_000000_000019_depth.png"),
        )
        .unwrap()
        .into_luma16()
        .into_raw();
        let mut n = 0;
        for (d, e) in t.depth.iter().zip(&exact) {
            let e = *e as f32 / 256.0;
            if e > 0.0 && e < 60.0 {
                assert!(
                    (d - e).abs() <= 0.02 * e + 0.01,
                    "disparity depth {d} vs {e}"
                );
                n += 1;
            }
        }
        assert!(n > 1000, "{n}");
    }
    // training: two snippets per horizon, photometric sources ±3 frames around the target
    let tr = build_dataset(&c, Role::Train).unwrap();
    assert_eq!(tr.len(), 6);
    let s = tr.sample(5, DRAW).unwrap();
    assert_eq!(s.frame_offsets, vec![-3, -2, -1, 0, 2, 3, 4]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eigen_entries_are_the_target_of_every_horizon() {
    let dir = tmpdir("eigen-each-target");
    let root = gen(
        "kitti-raw",
        &dir,
        &[
            "--sequences",
            "2",
            "--frames",
            "14",
            "--height",
            "64",
            "--width",
            "192",
        ],
    );
    let c = DataConfig {
        kind: DatasetKind::KittiRaw,
        root: root.display().to_string(),
        val_split: "test".into(),
        resize: [64, 192],
        cache_dir: dir.join("cache").display().to_string(),
        horizons: vec![1, 3, 5],
        entry_frame: EntryFrame::EachTarget,
        ..Default::default()
    };
    let ds = build_dataset(&c, Role::Val).unwrap();
    let test = std::fs::read_to_string(root.join("splits/eigen/test_files.txt")).unwrap();
    let entries: Vec<(String, i64)> = test
        .lines()
        .map(|l| {
            let mut f = l.split_whitespace();
            (
                f.next().unwrap().to_string(),
                f.next().unwrap().parse().unwrap(),
            )
        })
        .collect();
    // an entry is kept for horizon Δ when its frames entry−Δ−3 .. entry exist (no future frame needed)
    let kept = |h: i64| entries.iter().filter(|(_, f)| *f - h - 3 >= 0).count();
    assert_eq!(ds.len(), kept(1) + kept(3) + kept(5));
    let groups = ds.describe_groups();
    assert_eq!(groups.len(), 3);
    assert!(
        groups[2].contains(&format!("{} samples", kept(5))),
        "{groups:?}"
    );
    let mut i = 0;
    for h in [1i64, 3, 5] {
        let listed: Vec<i64> = entries
            .iter()
            .map(|e| e.1)
            .filter(|f| f - h - 3 >= 0)
            .collect();
        for &f in &listed {
            let s = ds.sample(i, DRAW).unwrap();
            assert_eq!(s.targets[0].horizon, h);
            let anchor: i64 = s.name.rsplit('/').next().unwrap().parse().unwrap();
            assert_eq!(anchor + h, f, "{}", s.name);
            assert_eq!(s.frame_offsets.last(), Some(&h));
            i += 1;
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dvps_camera_dir_gives_each_city_its_intrinsics() {
    let dir = tmpdir("dvps-camera");
    let root = gen(
        "cityscapes-dvps",
        &dir,
        &["--sequences", "3", "--height", "64", "--width", "128"],
    );
    let m = manifest(&root);
    let c = DataConfig {
        kind: DatasetKind::CityscapesDvps,
        root: root.display().to_string(),
        resize: [64, 128],
        horizons: vec![0, 1, 2],
        photometric_offsets: vec![-1],
        camera_dir: "camera".into(),
        flip_prob: 0.0,
        ..Default::default()
    };
    let ds = build_dataset(&c, Role::Train).unwrap();
    assert_eq!(ds.len(), 2);
    let plain = build_dataset(
        &DataConfig {
            camera_dir: String::new(),
            ..c.clone()
        },
        Role::Train,
    )
    .unwrap();
    for i in 0..2 {
        let s = ds.sample(i, DRAW).unwrap();
        let want = camera(&m, &format!("{i:06}"));
        assert!(close(s.intrinsics, want), "{:?} vs {want:?}", s.intrinsics);
        // without camera files every city gets the default (lindau's in the synthetic tree)
        let p = plain.sample(i, DRAW).unwrap();
        assert_eq!(close(p.intrinsics, want), i == 1, "sequence {i}");
    }
    let e = build_dataset(
        &DataConfig {
            camera_dir: "nowhere".into(),
            ..c
        },
        Role::Train,
    )
    .err()
    .expect("missing camera folder");
    assert!(format!("{e:#}").contains("camera_dir"), "{e:#}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The tiny-width overrides every task is trained with here.
fn tiny(root: &Path, resize: &str) -> Vec<String> {
    [
        format!("data.root={}", root.display()),
        format!("data.resize={resize}"),
        "model.init=[]".into(),
        "model.encoder.embed_dim=24".into(),
        "model.encoder.num_heads=[1,2,4,8]".into(),
        "model.forecast.embed_dim=24".into(),
        "model.forecast.num_heads=[1,2,4,8]".into(),
        "device=cpu".into(),
        "data.workers=1".into(),
        "data.batch_size=1".into(),
        "train.steps=1".into(),
        "train.checkpoint_every=1".into(),
        "train.log_every=1".into(),
        "train.image_every=0".into(),
        format!("data.cache_dir={}", root.join("cache").display()),
    ]
    .into_iter()
    .flat_map(|s| ["--set".to_string(), s])
    .collect()
}

/// `pdcast stream` of the Cityscapes model (`data.frame_stride` 3, horizons 0 / 1 / 3) over one
/// 30-frame snippet of the synthetic tree: from frame 9 on every frame ends a window of frames 3
/// apart, the outputs are named in video frames ahead (t+0, t+3, t+9), and the window of the
/// snippet's annotated frame shows its GT (found by frame name, `_leftImg8bit` dropped).
fn stream_every_third_frame(cs: &Path, dir: &Path) {
    let mut snippet: Vec<PathBuf> = vec![];
    for split in std::fs::read_dir(cs.join("leftImg8bit_sequence")).unwrap() {
        for city in std::fs::read_dir(split.unwrap().path()).unwrap() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(city.unwrap().path())
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            files.sort();
            // `<city>_<seq>_<frame>_leftImg8bit.png`: the snippet is `<city>_<seq>`
            let key = |p: &PathBuf| {
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                let base = name.trim_end_matches("_leftImg8bit.png").to_string();
                base.rsplit_once('_')
                    .map(|(s, _)| s.to_string())
                    .unwrap_or(base)
            };
            if let Some(first) = files.first().map(key) {
                snippet = files.into_iter().filter(|p| key(p) == first).collect();
            }
        }
    }
    let n = snippet.len();
    assert!(n >= 20, "{n} frames in the snippet");
    let out = dir.join("stream-cityscapes");
    let ckpt = dir.join("run-pdcast_cityscapes/step-00000001.safetensors");
    let config = common::repo("configs/pdcast_cityscapes.yaml");
    let mut a: Vec<String> = vec![
        "stream".into(),
        "--config".into(),
        config.display().to_string(),
    ];
    a.extend(tiny(cs, "[64,128]"));
    a.extend(["--checkpoint".into(), ckpt.display().to_string()]);
    a.extend(["--out".into(), out.display().to_string(), "--frames".into()]);
    a.extend(snippet.iter().map(|p| p.display().to_string()));
    let stdout = run(&a);
    let steps = n - 9;
    assert!(
        stdout.contains(&format!("{n} frames, {steps} steps"))
            && !stdout.contains("GT shown for 0"),
        "{stdout}"
    );
    for h in ["t+0", "t+3", "t+9"] {
        let written = std::fs::read_dir(out.join(h)).unwrap().count();
        assert_eq!(written, 2 * steps, "{h}");
    }
    assert!(!out.join("t+1").exists());
    let newest = snippet[n - 1]
        .file_stem()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    assert!(out.join(format!("t+9/{newest}_depth.png")).is_file());
}

fn run(args: &[String]) -> String {
    let o = pdcast(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        o.status.success(),
        "pdcast {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// check-data and one training step of each shipped config (sharing the data section), then
/// one `eval` of all their checkpoints with the first config; returns (report.md, metrics.json).
fn task(
    configs: &[&str],
    root: &Path,
    resize: &str,
    eval_sets: &[&str],
    dir: &Path,
) -> (String, serde_json::Value) {
    let path = |c: &str| {
        common::repo(&format!("configs/{c}.yaml"))
            .display()
            .to_string()
    };
    let sets = tiny(root, resize);
    let mut ckpts = vec![];
    for config in configs {
        let mut a: Vec<String> = vec!["check-data".into(), "--config".into(), path(config)];
        a.extend(sets.iter().cloned());
        assert!(run(&a).contains("no problems"));
        let run_dir = dir.join(format!("run-{config}"));
        let mut a: Vec<String> = vec!["train".into(), "--config".into(), path(config)];
        a.extend(["--run-dir".into(), run_dir.display().to_string()]);
        a.extend(sets.iter().cloned());
        run(&a);
        ckpts.push(run_dir.join("step-00000001.safetensors"));
    }
    let out = dir.join(format!("eval-{}", configs[0]));
    let mut a: Vec<String> = vec!["eval".into(), "--config".into(), path(configs[0])];
    for c in &ckpts {
        a.extend(["--checkpoint".into(), c.display().to_string()]);
    }
    a.extend(["--out".into(), out.display().to_string()]);
    a.extend(sets[..4].iter().cloned());
    a.extend(sets[sets.len() - 2..].iter().cloned());
    for s in eval_sets {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    run(&a);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let j =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    (md, j)
}

/// The `t+Δ` keys of metrics.json's horizons.
fn horizons(j: &serde_json::Value) -> Vec<String> {
    j["horizons"].as_object().unwrap().keys().cloned().collect()
}

fn keys(hs: &[i64]) -> Vec<String> {
    hs.iter().map(|h| format!("t+{h}")).collect()
}

#[test]
fn each_task_trains_evaluates_and_writes_its_table() {
    let dir = tmpdir("paper-tasks");
    // Tab. II: Cityscapes, short term Δt = 3 and mid term Δt = 9
    let cs = gen(
        "cityscapes",
        &dir,
        &["--sequences", "3", "--height", "64", "--width", "128"],
    );
    let (md, j) = task(&["pdcast_cityscapes"], &cs, "[64,128]", &[], &dir);
    assert!(md.contains("Tab. II"), "{md}");
    assert!(
        md.contains("Δt=3 PQ Things") && md.contains("Δt=9 RQ Stuff"),
        "{md}"
    );
    assert_eq!(horizons(&j), keys(&[0, 1, 3]));
    assert_eq!(j["score_resolution"], "native");
    stream_every_third_frame(&cs, &dir);
    // Tab. III: KITTI Eigen, Δt = 1, 3, 5, Garg crop and median scaling
    let kr = gen(
        "kitti-raw",
        &dir,
        &[
            "--sequences",
            "2",
            "--frames",
            "14",
            "--height",
            "64",
            "--width",
            "192",
        ],
    );
    let (md, j) = task(
        &["pdcast_kitti_eigen"],
        &kr,
        "[64,192]",
        &["data.val_split=test"],
        &dir,
    );
    assert!(
        md.contains("Tab. III") && md.contains("t+5 δ<1.25³"),
        "{md}"
    );
    assert!(
        md.contains("inside the Garg crop") && md.contains("median scaling on"),
        "{md}"
    );
    assert!(!md.contains("PDC-Q per depth threshold"), "{md}");
    assert_eq!(horizons(&j), keys(&[0, 1, 3, 5]));
    // scored as Monodepth2 scores it, with the entry counts and the common-entry table
    assert_eq!(j["score_resolution"], "native");
    assert!(md.contains("scored at the GT's native size"), "{md}");
    let listed = std::fs::read_to_string(kr.join("splits/eigen/test_files.txt"))
        .unwrap()
        .lines()
        .count();
    let scored: Vec<u64> = j["entries"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| {
            assert_eq!(g["listed"].as_u64(), Some(listed as u64), "{g}");
            g["samples"].as_u64().unwrap()
        })
        .collect();
    assert!(scored[3] < scored[0], "t+5 lacks entries: {scored:?}");
    assert!(
        md.contains(&format!("t+5: {} of the {listed} entries", scored[3])),
        "{md}"
    );
    let common = j["common"]["frames"].as_u64().unwrap();
    assert_eq!(common, scored[3]);
    assert!(
        md.contains(&format!(
            "The same on the {common} target frames that every horizon scores"
        )),
        "{md}"
    );
    assert_eq!(j["common"]["model"]["horizons"]["t+1"]["frames"], common);
    for h in j["horizons"].as_object().unwrap().values() {
        assert!(h["depth"]["abs_rel"].as_f64().unwrap().is_finite());
    }
    // Tab. I, Cityscapes rows: Cityscapes-DVPS, t+1 / t+2, PDCast and the Oracle in one table
    let dv = gen(
        "cityscapes-dvps",
        &dir,
        &["--sequences", "3", "--height", "64", "--width", "128"],
    );
    let (md, j) = task(
        &["pdcast_cityscapes_dvps", "oracle_cityscapes_dvps"],
        &dv,
        "[64,128]",
        &[],
        &dir,
    );
    assert!(
        md.contains("PDC-Q t+2") && md.contains("\"Δt = 5\""),
        "{md}"
    );
    assert!(
        md.contains("| oracle |") && md.contains("t+0 prediction of oracle"),
        "{md}"
    );
    assert_eq!(horizons(&j), keys(&[0, 1, 2]));
    assert_eq!(j["rows"][0]["model"], "oracle");
    let _ = std::fs::remove_dir_all(&dir);
}
