//! Scoring at the GT's native size (`eval --score-resolution native`, `metrics::native`) against
//! the independent upsample-then-score reference `tools/reference/native_scoring.py`, which reads
//! the GT from the synthetic trees itself (Cityscapes labels and disparity at 128×256; KITTI raw
//! LiDAR through Monodepth2's `generate_depth_map` at 96×320) and scores with metrics.py.
//!
//! The head outputs are made from each sample's feed-size targets (64×128, 64×160) plus seeded
//! noise, so that the forecasts are good but imperfect (PQ well inside (0, 100)), and are scored
//! through `metrics::evaluate::Scorer`, what `eval` uses per batch.
mod common;
use common::{run_py, tmpdir};
use pdcast::config::PostProcessConfig;
use pdcast::data::batch::collate;
use pdcast::data::config::{DataConfig, DatasetKind, EntryFrame};
use pdcast::data::labels::LabelSet;
use pdcast::data::loader::{Dataset, Draw};
use pdcast::data::pipeline::{build_dataset_with, Role};
use pdcast::metrics::evaluate::{postprocess_with, Scorer, Scoring};
use pdcast::metrics::native::ScoreResolution;
use pdcast::metrics::{DepthConfig, MetricsConfig};
use pdcast::model::task::HorizonOutputs;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;
use tch::{Device, Kind, Tensor};

const RANGE: (f64, f64) = (0.1, 100.0);

fn gen(kind: &str, dir: &Path, extra: &[&str]) -> std::path::PathBuf {
    common::gen_tree(kind, dir, extra)
}

/// Head outputs of horizon index `k` of batch `b`: the targets with noise (random logits and no
/// centres where the dataset has no panoptic labels).
fn outputs(b: &pdcast::data::batch::Batch, k: usize, classes: i64) -> HorizonOutputs {
    let t = &b.targets[k];
    let d = t.depth.size();
    let (n, h, w) = (d[0], d[2], d[3]);
    let opts = (Kind::Float, Device::Cpu);
    let (semantic, center, offset) = match &t.panoptic {
        Some(p) => (
            p.semantic
                .clamp(0, classes - 1)
                .one_hot(classes)
                .permute([0, 3, 1, 2])
                .to_kind(Kind::Float)
                * 2.0
                + Tensor::randn([n, classes, h, w], opts) * 0.8,
            &p.center + Tensor::randn([n, 1, h, w], opts) * 0.02,
            &p.offset + Tensor::randn([n, 2, h, w], opts) * 0.3,
        ),
        None => (
            Tensor::randn([n, classes, h, w], opts),
            Tensor::zeros([n, 1, h, w], opts),
            Tensor::zeros([n, 2, h, w], opts),
        ),
    };
    let disp = (Tensor::rand([n, 1, h, w], opts) * 0.3 + 0.05).avg_pool2d(
        [5, 5],
        [1, 1],
        [2, 2],
        false,
        false,
        None,
    );
    HorizonOutputs {
        disp: vec![disp],
        semantic,
        center,
        offset,
    }
}

fn case(name: &str, cfg: DataConfig, depth: DepthConfig, post: PostProcessConfig) {
    let dir = tmpdir(&format!("native-scoring-{name}"));
    let raw_dir = dir.join("raw");
    std::fs::create_dir_all(&raw_dir).unwrap();
    tch::manual_seed(3);
    let labels = cfg.label_set;
    let classes = labels.num_classes() as i64;
    let ds = build_dataset_with(&cfg, Role::Val, true).unwrap();
    let mut scorer = Scorer::new(MetricsConfig::new(labels, depth), None);
    let how = Scoring {
        resolution: ScoreResolution::Native,
        depth_range: RANGE,
        post,
    };
    let mut items = vec![];
    let mut native_sizes = vec![];
    for i in 0..ds.len() {
        let s = ds
            .sample(
                i,
                Draw {
                    sample_seed: 0,
                    batch_seed: 0,
                },
            )
            .unwrap();
        let b = collate(&[s], Device::Cpu).unwrap();
        let h = b.targets[0].horizon;
        let mut raw = BTreeMap::new();
        raw.insert(h, outputs(&b, 0, classes));
        raw.entry(0).or_insert_with(|| outputs(&b, 0, classes));
        let out = postprocess_with(RANGE, &raw, labels, &post);
        scorer.batch(&b, &raw, &out, &how).unwrap();
        let native = &b.targets[0].native.as_ref().unwrap()[0];
        native_sizes.push(native.depth.size());
        let o = &raw[&h];
        let file = format!("{i}.safetensors");
        Tensor::write_safetensors(
            &[
                ("semantic", o.semantic.get(0).contiguous()),
                ("center", o.center.get(0).contiguous()),
                ("offset", o.offset.get(0).contiguous()),
                ("disp", o.disp[0].get(0).contiguous()),
            ],
            raw_dir.join(&file),
        )
        .unwrap();
        items.push(json!({"file": file, "horizon": h, "target": b.targets[0].names[0]}));
    }
    // the GT is scored at its own size, not the feed's
    let feed = (cfg.resize[0] as i64, cfg.resize[1] as i64);
    for s in &native_sizes {
        assert!(s[2] > feed.0 && s[3] > feed.1, "{s:?} vs feed {feed:?}");
    }
    let meta = json!({
        "kind": cfg.kind.name(), "root": cfg.root, "split": cfg.val_split,
        "labels": labels.name(), "items": items,
        "min_depth": depth.min_depth, "max_depth": depth.max_depth,
        "median_scaling": depth.median_scaling, "garg_crop": depth.garg_crop,
        "model_depth_range": [RANGE.0, RANGE.1], "data_max_depth": cfg.max_depth,
        "postprocess": post,
    });
    std::fs::write(raw_dir.join("meta.json"), meta.to_string()).unwrap();
    let want_path = dir.join("expected.json");
    run_py(
        "tools/reference/native_scoring.py",
        &[
            "--raw",
            raw_dir.to_str().unwrap(),
            "--out",
            want_path.to_str().unwrap(),
        ],
    );
    let want: Value = serde_json::from_str(&std::fs::read_to_string(&want_path).unwrap()).unwrap();
    let got = scorer.model.compute().to_json();
    let mut compared = 0;
    for (key, w) in want["horizons"].as_object().unwrap() {
        let g = &got["horizons"][key];
        assert_eq!(g["frames"], w["frames"], "{key} frames");
        for f in ["pq", "sq", "rq", "pq_things", "pq_stuff", "pdcq"] {
            if let Some(x) = w[f].as_f64() {
                let y = g[f]
                    .as_f64()
                    .unwrap_or_else(|| panic!("{key} {f}: missing"));
                assert!(
                    x > 1.0 && x < 99.9,
                    "{key} {f} {x}: the case should be neither trivial nor hopeless"
                );
                assert!(
                    (x - y).abs() < 1e-6,
                    "{key} {f}: reference {x} vs pdcast {y}"
                );
                compared += 1;
            }
        }
        for f in ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"] {
            let (x, y) = (
                w["depth"][f].as_f64().unwrap(),
                g["depth"][f].as_f64().unwrap(),
            );
            assert!(
                (x - y).abs() <= 1e-5 * x.abs().max(1.0),
                "{key} depth {f}: reference {x} vs pdcast {y}"
            );
            compared += 1;
        }
    }
    assert!(compared >= 14, "{compared} numbers compared");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cityscapes_native_scoring_matches_the_reference() {
    let dir = tmpdir("native-cityscapes-tree");
    let root = gen(
        "cityscapes",
        &dir,
        &["--sequences", "4", "--height", "128", "--width", "256"],
    );
    let cfg = DataConfig {
        kind: DatasetKind::Cityscapes,
        root: root.display().to_string(),
        val_split: "val".into(),
        resize: [64, 128],
        label_set: LabelSet::Cityscapes19,
        past_frames: 3,
        horizons: vec![0, 1, 3],
        frame_stride: 3,
        entry_frame: EntryFrame::EachTarget,
        cache_dir: dir.join("cache").display().to_string(),
        ..Default::default()
    };
    let depth = DepthConfig {
        median_scaling: true,
        ..Default::default()
    };
    let post = PostProcessConfig {
        stuff_area: 16,
        ..Default::default()
    };
    case("cityscapes", cfg, depth, post);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eigen_native_scoring_matches_monodepth2() {
    let dir = tmpdir("native-eigen-tree");
    let root = gen(
        "kitti-raw",
        &dir,
        &[
            "--sequences",
            "2",
            "--frames",
            "10",
            "--height",
            "96",
            "--width",
            "320",
        ],
    );
    let cfg = DataConfig {
        kind: DatasetKind::KittiRaw,
        root: root.display().to_string(),
        val_split: "test".into(),
        resize: [64, 160],
        label_set: LabelSet::Codeps14,
        past_frames: 2,
        horizons: vec![1, 3],
        entry_frame: EntryFrame::EachTarget,
        cache_dir: dir.join("cache").display().to_string(),
        ..Default::default()
    };
    let depth = DepthConfig {
        median_scaling: true,
        garg_crop: true,
        ..Default::default()
    };
    case("eigen", cfg, depth, PostProcessConfig::default());
    let _ = std::fs::remove_dir_all(&dir);
}
