//! `pdcast score` against the independent numpy reference `tools/reference/metrics.py`
//! (panopticapi PQ semantics, PDC-Q depth masking, Monodepth2 compute_errors; docs/metrics.md).
//! The reference writes seeded random GT/prediction PNG trees (stuff, thing instances, crowd,
//! void, out-of-set classes, missing depth, two image sizes per horizon) and the numbers it
//! expects; every number must agree to 1e-9 (relative). The panoptic fusion is compared exactly
//! with the reference's numpy fusion.
mod common;
use common::{pdcast, run_py, tmpdir};
use serde_json::Value;

/// Walk `want` and compare every number with the same path in `got`.
fn compare(want: &Value, got: &Value, path: &str, n: &mut usize) {
    match want {
        Value::Object(m) => {
            for (k, v) in m {
                compare(v, &got[k.as_str()], &format!("{path}/{k}"), n);
            }
        }
        Value::Number(x) => {
            let (a, b) = (
                x.as_f64().unwrap(),
                got.as_f64()
                    .unwrap_or_else(|| panic!("{path}: missing in pdcast output ({got})")),
            );
            assert!(
                (a - b).abs() <= 1e-9 * a.abs().max(1.0),
                "{path}: reference {a} vs pdcast {b}"
            );
            *n += 1;
        }
        Value::Array(items) => {
            let g = got
                .as_array()
                .unwrap_or_else(|| panic!("{path}: reference list, pdcast {got}"));
            assert_eq!(g.len(), items.len(), "{path}: list lengths");
            for (i, (w, x)) in items.iter().zip(g).enumerate() {
                compare(w, x, &format!("{path}/{i}"), n);
            }
        }
        Value::Null => assert!(got.is_null(), "{path}: reference null, pdcast {got}"),
        Value::String(s) => assert_eq!(got.as_str(), Some(s.as_str()), "{path}"),
        _ => {}
    }
}

fn case(seed: u64, labels: &str, median: bool) {
    let dir = tmpdir(&format!("parity-metrics-{seed}-{labels}-{median}"));
    let out = dir.to_string_lossy().to_string();
    let seed_s = seed.to_string();
    let mut py = vec!["make", "--out", &out, "--seed", &seed_s, "--labels", labels];
    if median {
        py.push("--median-scaling");
    }
    run_py("tools/reference/metrics.py", &py);
    let (gt, pred, json) = (
        dir.join("gt"),
        dir.join("pred"),
        dir.join("out/metrics.json"),
    );
    let mut args = vec![
        "score",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--labels",
        labels,
        "--out",
        json.to_str().unwrap(),
    ];
    if median {
        args.push("--median-scaling");
    }
    let o = pdcast(&args);
    assert!(
        o.status.success(),
        "score failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let want: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let got: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let mut n = 0;
    compare(&want, &got, "", &mut n);
    assert!(n > 50, "only {n} numbers compared");
    // the cases must exercise matches and misses, not only zeros
    let pq = want["horizons"]["t+0"]["pq"].as_f64().unwrap();
    assert!(pq > 0.0 && pq < 100.0, "degenerate case: PQ {pq}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn score_matches_numpy_reference_codeps14() {
    for seed in [1, 2, 3] {
        case(seed, "codeps14", false);
    }
}

#[test]
fn score_matches_numpy_reference_cityscapes19() {
    for seed in [11, 12] {
        case(seed, "cityscapes19", false);
    }
}

#[test]
fn score_matches_numpy_reference_with_median_scaling() {
    case(21, "codeps14", true);
    case(22, "cityscapes19", true);
}

/// Panoptic-DeepLab / CoDEPS fusion against the numpy reference (`metrics.py fusion`): random
/// semantic logits, centre heatmaps with several peaks and noisy offsets; exact equality of the
/// panoptic maps (top-k 200 and 3, so the strict top-k rule is exercised; stuff area 0 and 30).
#[test]
fn panoptic_fusion_matches_numpy_reference() {
    use pdcast::data::labels::LabelSet;
    use pdcast::metrics::postprocess::{panoptic_fusion, PostProcessConfig};
    let dir = tmpdir("parity-fusion");
    for (seed, top_k, stuff_area) in [(1u64, 200i64, 30i64), (2, 3, 0), (3, 200, 0)] {
        let f = dir.join(format!("fusion-{seed}.safetensors"));
        let (fs, ss, ks, aas) = (
            f.to_str().unwrap(),
            seed.to_string(),
            top_k.to_string(),
            stuff_area.to_string(),
        );
        run_py(
            "tools/reference/metrics.py",
            &[
                "fusion",
                "--out",
                fs,
                "--seed",
                &ss,
                "--top-k",
                &ks,
                "--stuff-area",
                &aas,
            ],
        );
        let t = pdcast::tensor_io::read(&f).unwrap().tensors;
        let cfg = PostProcessConfig {
            top_k,
            stuff_area,
            ..Default::default()
        };
        let got = panoptic_fusion(
            &t["semantic"],
            &t["center"],
            &t["offset"],
            LabelSet::Codeps14,
            &cfg,
        )
        .panoptic;
        let want = &t["expected"];
        let diff = got.ne_tensor(want).sum(tch::Kind::Int64).int64_value(&[]);
        assert_eq!(diff, 0, "seed {seed}: {diff} pixels differ");
        let things = want
            .lt(14000)
            .logical_and(&want.ge(9000))
            .logical_and(&want.remainder(1000).gt(0));
        assert!(
            things.sum(tch::Kind::Int64).int64_value(&[]) > 100,
            "seed {seed}: too few instance pixels"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
