//! `make benchmark` at a tiny scale (`tools/benchmark.py --tiny`: 2 steps on 2-sequence trees),
//! so the pipeline cannot rot: trees, stage 0 (the single-frame models and the pretrained files
//! written through tools/convert_weights.py, loaded by every model's `model.init`), the four
//! models' step-0 and fine-tuned checkpoints (PDCast and the Oracle with three seeds, the baselines two), the evals,
//! the report written between its markers (the hand-written text around it kept), its tables
//! equal to the evals' metrics.json (seeded rows the mean of their seeds), the plots, and the
//! resume that skips finished stages.
mod common;

use std::path::Path;
use std::process::Command;

fn bench(work: &Path, results: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(common::python())
        .arg(common::repo("tools/benchmark.py"))
        .args(["--tiny", "--bin", env!("CARGO_BIN_EXE_pdcast")])
        .arg("--work")
        .arg(work)
        .arg("--results")
        .arg(results)
        .args(extra)
        .output()
        .expect("running tools/benchmark.py")
}

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "benchmark failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Asserts that a benchmark call's output `out` (`what`) ran none of `stages`.
fn ran_none(out: &str, what: &str, stages: &[&str]) {
    for stage in stages {
        assert!(
            !out.contains(&format!("benchmark: {stage}")),
            "{what}: {stage} rerun:\n{out}"
        );
    }
}

/// The cells of the first table row named `name` after `heading`.
fn row(md: &str, heading: &str, name: &str) -> Vec<String> {
    let at = md
        .find(heading)
        .unwrap_or_else(|| panic!("no `{heading}` in\n{md}"));
    let line = md[at..]
        .lines()
        .find(|l| l.starts_with(&format!("| {name} |")))
        .unwrap_or_else(|| panic!("no row {name} after {heading}"));
    line.trim_matches('|')
        .split('|')
        .map(|c| c.trim().to_string())
        .collect()
}

#[test]
fn benchmark_pipeline_end_to_end_and_resume() {
    let dir = common::tmpdir("benchmark");
    let work = dir.join("work");
    let results = dir.join("results.md");
    std::fs::write(
        &results,
        "# Results\n\nhand-written diagnosis\n\n<!-- benchmark:begin -->\nold\n<!-- benchmark:end -->\n\nmore text\n",
    )
    .unwrap();
    let first = ok(&bench(&work, &results, &["--set", "threads=2"]));
    for stage in [
        "gen-data bench",
        "gen-data pretrain",
        "pretrain pretrain_swin",
        "pretrain pretrain_codeps",
        "pretrained files",
        "init pdcast",
        "train oracle",
        "train pdcast seed1",
        "train oracle seed1",
        "train pdcast seed2",
        "train oracle seed2",
        "train codeps_plus seed1",
        "train depth_ps_plus seed1",
        "eval seed2 final",
        "eval seed2 final-seed1",
        "eval seed2 final-seed2",
    ] {
        assert!(first.contains(&format!("benchmark: {stage}:")), "{first}");
    }
    // stage 0: the files the real weights convert to, each written by the converter, and every
    // model's step 0 loaded from them through its `model.init` (run in the work folder)
    for f in [
        "swin_tiny",
        "codeps",
        "codeps_decoders",
        "codeps_pose",
        "codeps_depth_head",
        "codeps_panoptic",
    ] {
        let path = work.join(format!("checkpoints/pretrained/{f}.safetensors"));
        assert!(path.is_file(), "{}", path.display());
    }
    // the benchmark's reading (`--decoders-from swin`): the Swin model's adapter, decoders and
    // PoseNet make the decoder files, so only swin_tiny and codeps go through the converter
    let pre = work.join("checkpoints/pretrained");
    let convert = std::fs::read_to_string(pre.join("convert.log")).unwrap();
    assert_eq!(convert.matches("convert codeps:").count(), 1, "{convert}");
    assert!(convert.contains("convert swin:"), "{convert}");
    assert_eq!(
        std::fs::read_to_string(pre.join("decoders_from.txt")).unwrap(),
        "swin\n"
    );
    // the paper's reading: every CoDEPS file through the converter, from the CoDEPS model
    let paper = dir.join("paper");
    let out = Command::new(common::python())
        .arg(common::repo("tools/pretrained_files.py"))
        .arg("--swin")
        .arg(work.join("runs/pretrain_swin/step-00000002.safetensors"))
        .arg("--codeps")
        .arg(work.join("runs/pretrain_codeps/step-00000002.safetensors"))
        .arg("--out")
        .arg(&paper)
        .args(["--decoders-from", "codeps"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let convert = std::fs::read_to_string(paper.join("convert.log")).unwrap();
    assert_eq!(convert.matches("convert codeps:").count(), 5, "{convert}");
    for f in [
        "codeps_decoders",
        "codeps_pose",
        "codeps_depth_head",
        "codeps_panoptic",
    ] {
        let name = format!("{f}.safetensors");
        let ours = std::fs::read(pre.join(&name)).unwrap();
        let theirs = std::fs::read(paper.join(&name)).unwrap();
        assert!(
            !ours.is_empty() && ours != theirs,
            "{f}: the same file from both models"
        );
    }
    for (model, line) in [
        (
            "pdcast",
            "init: checkpoints/pretrained/swin_tiny.safetensors -> `encoder.`: 177 tensors loaded",
        ),
        (
            // the decoders' 120 tensors and, in this reading, the adapter's 10
            "oracle",
            "init: checkpoints/pretrained/codeps_decoders.safetensors -> ``: 130 tensors loaded",
        ),
        (
            "codeps_plus",
            "init: checkpoints/pretrained/codeps.safetensors -> ``: 748 tensors loaded",
        ),
        (
            "depth_ps_plus",
            "init: checkpoints/pretrained/codeps_pose.safetensors -> ``: 108 tensors loaded",
        ),
    ] {
        let log = std::fs::read_to_string(work.join(format!("runs/{model}-init.log"))).unwrap();
        assert!(log.contains(line), "{model}: {log}");
    }
    let md = std::fs::read_to_string(&results).unwrap();
    assert!(md.starts_with("# Results\n\nhand-written diagnosis\n\n<!-- benchmark:begin -->"));
    assert!(md
        .trim_end()
        .ends_with("<!-- benchmark:end -->\n\nmore text"));
    assert!(!md.contains("\nold\n"));
    // the five lines that head the report (what it shows, how sure it is), and no line of it
    // over 400 characters
    for head in [
        "- What it shows:",
        "- Seeds:",
        "- Spread between seeds",
        "- Within the seed noise",
        "- How sure:",
    ] {
        assert!(md.contains(&format!("\n{head}")), "{head}:\n{md}");
    }
    assert!(md.lines().all(|l| l.chars().count() <= 400), "{md}");
    // every model and the last-seen row, in both trees and at step 0
    for heading in [
        "### After 2 fine-tuning steps, held-out sequences of the benchmark tree",
        "### After 2 fine-tuning steps, held-out sequences of a second tree",
        "### At initialisation (step 0",
    ] {
        for name in [
            "Oracle",
            "Last seen frame",
            "CoDEPS(+)",
            "[Depth + PS](+)",
            "PDCast",
        ] {
            assert_eq!(row(&md, heading, name).len(), 14, "{heading} {name}");
        }
    }
    // the table is the eval's metrics.json (PDCast first; the last-seen row is the Oracle's
    // frame-t prediction copied forward, as the paper's row)
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.join("eval/bench/final/metrics.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(j["model"], "pdcast");
    let models: Vec<&str> = j["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["model"].as_str().unwrap())
        .collect();
    assert_eq!(models, ["codeps_plus", "depth_ps_plus", "oracle"]);
    // the benchmark tree scored on its validation sequences, the second tree on all of its own
    // (the list `all`: its train list, then its val list)
    let lines = |tree: &str, split: &str| -> usize {
        let list =
            format!("data/{tree}/data_2d_semantics/train/2013_05_28_drive_{split}_frames.txt");
        std::fs::read_to_string(work.join(list))
            .unwrap()
            .lines()
            .count()
    };
    let listed = |v: &serde_json::Value| v["entries"][0]["listed"].as_u64().unwrap() as usize;
    assert_eq!(listed(&j), lines("bench_kitti360", "val"));
    let second_eval = |when: &str| -> serde_json::Value {
        let path = work.join(format!("eval/seed2/{when}/metrics.json"));
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let all = lines("second_kitti360", "train") + lines("second_kitti360", "val");
    assert!(lines("second_kitti360", "val") < all);
    assert_eq!(lines("second_kitti360", "all"), all);
    assert_eq!(listed(&second_eval("final")), all);
    assert_eq!(j["last_seen"]["source"], "oracle");
    assert_eq!(
        j["last_seen"]["horizons"],
        j["rows"][2]["last_seen_frame"]["horizons"]
    );
    assert_ne!(j["last_seen"]["horizons"], j["last_seen_frame"]["horizons"]);
    let heading = "### After 2 fine-tuning steps, held-out sequences of the benchmark tree";
    let p = row(&md, heading, "PDCast seed 0");
    let l = row(&md, heading, "Last seen frame seed 0");
    for (k, h) in ["t+0", "t+1", "t+3", "t+5"].iter().enumerate() {
        let want = |v: &serde_json::Value| format!("{:.2}", v.as_f64().unwrap());
        assert_eq!(p[1 + 3 * k], want(&j["horizons"][h]["pdcq"]), "{h}");
        assert_eq!(p[2 + 3 * k], want(&j["horizons"][h]["pq"]), "{h}");
        assert_eq!(
            p[3 + 3 * k],
            want(&j["horizons"][h]["depth"]["rmse"]),
            "{h}"
        );
        assert_eq!(
            l[1 + 3 * k],
            want(&j["last_seen"]["horizons"][h]["pdcq"]),
            "{h}"
        );
    }
    // the seeded rows: the mean of seed 0 (the eval above) and seeds 1 and 2 (their own evals)
    let seed_eval = |s: u32| -> serde_json::Value {
        let path = work.join(format!("eval/bench/final-seed{s}/metrics.json"));
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    };
    let (j1, j2) = (seed_eval(1), seed_eval(2));
    assert_eq!(j1["model"], "pdcast");
    let rows_of = |v: &serde_json::Value| -> Vec<String> {
        v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["model"].as_str().unwrap().to_string())
            .collect()
    };
    // seed 1: every model (the baselines have two seeds); seed 2: PDCast and the Oracle
    assert_eq!(rows_of(&j1), ["codeps_plus", "depth_ps_plus", "oracle"]);
    assert_eq!(rows_of(&j2), ["oracle"]);
    assert!(md.contains("the mean of three training seeds (0, 1 and 2)"));
    assert!(md.contains("CoDEPS(+) and [Depth + PS](+): the mean of two training seeds (0 and 1)"));
    // a baseline's row: the mean of its two seeds, each seed its own row
    let c = row(&md, heading, "CoDEPS(+)");
    let c1 = row(&md, heading, "CoDEPS(+) seed 1");
    for (k, h) in ["t+0", "t+1", "t+3", "t+5"].iter().enumerate() {
        let pq = |v: &serde_json::Value| v["horizons"][h]["pq"].as_f64().unwrap();
        assert_eq!(c1[2 + 3 * k], format!("{:.2}", pq(&j1["rows"][0])), "{h}");
        let cell: f64 = c[2 + 3 * k].parse().unwrap();
        assert!(
            (cell - (pq(&j["rows"][0]) + pq(&j1["rows"][0])) / 2.0).abs() < 0.0051,
            "{h}: {cell}"
        );
    }
    let mean = row(&md, heading, "PDCast");
    let s1 = row(&md, heading, "PDCast seed 1");
    let s2 = row(&md, heading, "PDCast seed 2");
    for (k, h) in ["t+0", "t+1", "t+3", "t+5"].iter().enumerate() {
        let pq = |v: &serde_json::Value| v["horizons"][h]["pq"].as_f64().unwrap();
        assert_eq!(s1[2 + 3 * k], format!("{:.2}", pq(&j1)), "{h}");
        assert_eq!(s2[2 + 3 * k], format!("{:.2}", pq(&j2)), "{h}");
        let cell: f64 = mean[2 + 3 * k].parse().unwrap();
        assert!(
            (cell - (pq(&j) + pq(&j1) + pq(&j2)) / 3.0).abs() < 0.0051,
            "{h}: {cell}"
        );
    }
    // step 0: PDCast and [Depth + PS](+) start as the Oracle's reading of frame t (their
    // temporal modules pass the newest frame on exactly, their forecasters return it)
    let j0: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.join("eval/bench/init/metrics.json")).unwrap(),
    )
    .unwrap();
    let t0 = |v: &serde_json::Value, k: &str| -> f64 {
        let h = &v["horizons"]["t+0"];
        if k == "rmse" {
            h["depth"]["rmse"].as_f64().unwrap()
        } else {
            h[k].as_f64().unwrap()
        }
    };
    let oracle0 = &j0["rows"][2];
    assert_eq!(oracle0["model"], "oracle");
    for (name, v) in [("pdcast", &j0), ("depth_ps_plus", &j0["rows"][1])] {
        for k in ["pq", "pdcq", "rmse"] {
            let (a, b) = (t0(v, k), t0(oracle0, k));
            assert!(
                (a - b).abs() <= 0.01 * b.abs().max(1.0),
                "{name} step 0 t+0 {k}: {a} vs {b}"
            );
        }
    }
    // seed 1 is another run (new parts' init, data order), not a copy of seed 0
    assert_ne!(j["horizons"], j1["horizons"]);
    assert_ne!(j["last_seen"]["horizons"], j1["last_seen"]["horizons"]);
    assert!(md.contains("PDCast's PQ as a share of the Oracle's"));
    assert!(md.contains("stage 0 (pretraining) in all"));
    assert!(md.contains("### Checks (as measured)"));
    assert!(md.contains("every model trains on the same loss, `loss` `preset: paper`, `hard_pixel_mining.top_k_ratio: 1.0`"));
    for png in ["horizons_bench.png", "horizons_seed2.png", "train_loss.png"] {
        let b = std::fs::read(dir.join("results").join(png)).unwrap();
        assert!(b.len() > 10_000 && b.starts_with(b"\x89PNG"), "{png}");
    }
    assert!(work
        .join("runs/pdcast-init/step-00000000.safetensors")
        .is_file());
    // resumed: finished stages are skipped, a missing eval is redone and so is one made on
    // another list (an eval of the second tree's validation sequences alone, before it was
    // scored on all of them), the report rewritten
    std::fs::remove_file(work.join("eval/seed2/final/metrics.json")).unwrap();
    let old_list = work.join("eval/seed2/final-seed2/metrics.json");
    let mut old = second_eval("final-seed2");
    old["entries"][0]["listed"] = lines("second_kitti360", "val").into();
    std::fs::write(&old_list, old.to_string()).unwrap();
    let again = ok(&bench(&work, &results, &["--set", "threads=2"]));
    assert!(again.contains("benchmark: eval seed2 final:"), "{again}");
    assert!(
        again.contains("benchmark: eval seed2 final-seed2:"),
        "{again}"
    );
    assert_eq!(listed(&second_eval("final-seed2")), all);
    // an eval made again counts its last making in the timings, not the sum of both
    let timings: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("timings.json")).unwrap()).unwrap();
    for stage in ["eval seed2 final", "eval seed2 final-seed2", "train pdcast"] {
        assert_eq!(
            timings[stage].as_array().unwrap().len(),
            1,
            "{stage}: {timings}"
        );
    }
    ran_none(
        &again,
        "resumed",
        &[
            "gen-data",
            "pretrain",
            "init ",
            "train ",
            "eval bench",
            "eval seed2 final-seed1",
            "pretrained files",
        ],
    );
    let md2 = std::fs::read_to_string(&results).unwrap();
    assert_eq!(
        row(&md2, heading, "PDCast seed 0"),
        p,
        "the same checkpoints give the same table"
    );
    // bad input: a clear error and exit 2
    let bad = bench(&work, &results, &["--scale", "-1"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).starts_with("error: "));
    let bad = bench(&work, &results, &["--seeds", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).starts_with("error: BENCH_SEEDS"));
    let bad = bench(&work, &results, &["--baseline-seeds", "4"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).starts_with("error: BENCH_BASELINE_SEEDS"));
    // one baseline seed: nothing trained, the seed-1 evals scored again for their new
    // checkpoint lists (an eval counts only for exactly its checkpoints), one baseline row each
    let one = ok(&bench(
        &work,
        &results,
        &["--set", "threads=2", "--baseline-seeds", "1"],
    ));
    assert!(one.contains("benchmark: eval bench final-seed1:"), "{one}");
    ran_none(
        &one,
        "--baseline-seeds 1",
        &["train ", "eval bench final-seed2:"],
    );
    let md1 = std::fs::read_to_string(&results).unwrap();
    assert!(!md1.contains("CoDEPS(+) seed 1"));
    assert_eq!(rows_of(&seed_eval(1)), ["oracle"]);
    // `make protocol-study` on this work folder: two variants fine-tuned from the same files,
    // scored beside the benchmark's Oracle; resumed, nothing is trained or scored again
    let study_seed = |variants: &str, seed: &str| {
        Command::new(common::python())
            .arg(common::repo("tools/protocol_study.py"))
            .args([
                "--tiny",
                "--bin",
                env!("CARGO_BIN_EXE_pdcast"),
                "--variants",
                variants,
                "--seed",
                seed,
            ])
            .arg("--work")
            .arg(&work)
            .output()
            .expect("running tools/protocol_study.py")
    };
    let study = |variants: &str| study_seed(variants, "0");
    let first = ok(&study("paper_ce_current,pretrained_lr0.1"));
    for stage in [
        "check paper_ce_current",
        "train pretrained_lr0.1",
        "eval seed2 paper_ce_current",
    ] {
        assert!(first.contains(&format!("benchmark: {stage}:")), "{first}");
    }
    let table = std::fs::read_to_string(work.join("study/table.md")).unwrap();
    assert!(
        table.starts_with("Written ") && table.contains(" at commit `"),
        "{table}"
    );
    for tree in ["pretraining tree", "second tree"] {
        for name in [
            "benchmark config",
            "paper_ce_current",
            "pretrained_lr0.1",
            "Last seen frame",
        ] {
            let r = row(&table, tree, name);
            assert_eq!(r.len(), 10, "{tree} {name}: {table}");
        }
    }
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("study/table.json")).unwrap())
            .unwrap();
    assert_eq!(t["bench"]["benchmark config"], j["horizons"]);
    assert_eq!(t["bench"]["Last seen frame"], j["last_seen"]["horizons"]);
    assert_ne!(t["bench"]["paper_ce_current"], j["horizons"]);
    let again = ok(&study("paper_ce_current,pretrained_lr0.1"));
    assert!(
        !again.contains("benchmark: train") && !again.contains("benchmark: eval"),
        "{again}"
    );
    // seed 1: its own folder, beside the benchmark's seed-1 PDCast and Oracle; `none` scores
    // the reference rows alone and trains nothing
    let none = ok(&study_seed("none", "1"));
    assert!(!none.contains("benchmark: train"), "{none}");
    let t1: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.join("study-seed1/table.json")).unwrap(),
    )
    .unwrap();
    assert!(
        t1["pretrain"]["benchmark config"]["t+1"]["pq"].is_number(),
        "{t1}"
    );
    assert!(t1["pretrain"].get("t0_weight2").is_none(), "{t1}");
    ok(&study_seed("t0_weight2", "1"));
    let t1: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.join("study-seed1/table.json")).unwrap(),
    )
    .unwrap();
    let s1: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.join("eval/bench/final-seed1/metrics.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(t1["bench"]["benchmark config"], s1["horizons"]);
    assert_eq!(t1["bench"]["Last seen frame"], s1["last_seen"]["horizons"]);
    assert!(
        t1["pretrain"]["t0_weight2"]["t+1"]["pq"].is_number(),
        "{t1}"
    );
    // a later call keeps the rows of the variants earlier calls ran, and trains nothing
    let later = ok(&study_seed("none", "1"));
    assert!(!later.contains("benchmark: train"), "{later}");
    let t1b: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(work.join("study-seed1/table.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(t1b["pretrain"]["t0_weight2"], t1["pretrain"]["t0_weight2"]);
    assert!(
        row(
            &std::fs::read_to_string(work.join("study-seed1/table.md")).unwrap(),
            "pretraining tree",
            "t0_weight2"
        )
        .len()
            == 10
    );
    let bad = study("no_such_variant");
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no_such_variant"));
    // a finished run whose stamp names another recipe (here: trained at another thread count
    // than this call's `--set threads=2`), or that has no stamp, is trained again, and its
    // evals with it; the other runs are kept
    let stamp = work.join("runs/pdcast-seed1/stamp.json");
    let text = std::fs::read_to_string(&stamp).unwrap();
    assert!(text.contains("\"threads=2\""), "{text}");
    std::fs::write(&stamp, text.replace("\"threads=2\"", "\"threads=1\"")).unwrap();
    std::fs::remove_file(work.join("runs/oracle-seed2/stamp.json")).unwrap();
    let redo = ok(&bench(&work, &results, &["--set", "threads=2"]));
    for line in [
        "benchmark: runs/pdcast-seed1: was trained with another recipe",
        "benchmark: train pdcast seed1:",
        "benchmark: runs/oracle-seed2: has no stamp of what trained it",
        "benchmark: train oracle seed2:",
        "benchmark: eval bench final-seed1:",
        "benchmark: eval seed2 final-seed2:",
    ] {
        assert!(redo.contains(line), "{line}:\n{redo}");
    }
    ran_none(
        &redo,
        "restamped",
        &[
            "pretrain",
            "init ",
            "train pdcast:",
            "train oracle:",
            "eval bench final:",
        ],
    );
    // the work folder holds twelve runs' checkpoints (about 8 GB): do not leave it behind
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `make depth-study` at a tiny scale (`tools/depth_study.py --tiny`: 2 steps of two variants):
/// the tree, the step-0 constant predictor, the runs, the per-checkpoint evals and the table,
/// whose numbers are the evals' metrics.json; a second call trains and scores nothing anew.
#[test]
fn depth_study_runs_at_a_tiny_scale_and_resumes() {
    let work = common::tmpdir("depth-study");
    let study = || {
        Command::new(common::python())
            .arg(common::repo("tools/depth_study.py"))
            .args(["--tiny", "--variants", "posenet,exact_min2"])
            .args(["--bin", env!("CARGO_BIN_EXE_pdcast")])
            .arg("--work")
            .arg(&work)
            .output()
            .expect("running tools/depth_study.py")
    };
    let out = ok(&study());
    let table = std::fs::read_to_string(work.join("table.md")).unwrap();
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("table.json")).unwrap()).unwrap();
    for (run, step) in [
        ("step0", 0),
        ("posenet", 1),
        ("posenet", 2),
        ("exact_min2", 2),
    ] {
        let m: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(work.join(format!("eval/{run}-{step}/metrics.json"))).unwrap(),
        )
        .unwrap();
        let rmse = m["horizons"]["t+0"]["depth"]["rmse"].as_f64().unwrap();
        assert_eq!(
            j[run][step.to_string()]["rmse"].as_f64(),
            Some(rmse),
            "{run} {step}"
        );
        assert!(
            table.contains(&format!("| {run} | {step} | {rmse:.2} |")),
            "{table}"
        );
    }
    assert!(out.contains("table.md"), "{out}");
    // the far-field columns (tools/depth_far.py bins) and the model-free table (signal)
    assert!(table.contains("GT > 30 m: share of SE"), "{table}");
    assert!(j["exact_min2"]["2"]["far_se"].as_f64().is_some(), "{j}");
    // the shares of pixels pinned at the decoder's depth bounds, and the t+0 PQ
    assert!(
        table.contains("at min / max depth") && table.contains("| PQ |"),
        "{table}"
    );
    for k in ["at_min", "at_max"] {
        let v = j["posenet"]["2"][k].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&v), "{k} {v}");
    }
    assert!(j["posenet"]["2"]["pq"].as_f64().is_some(), "{j}");
    let far = std::fs::read_to_string(work.join("far_field.md")).unwrap();
    assert!(
        far.contains("| t-1, t+1 | exact ×1.0 |") && far.contains("| t-2, t+2 | exact ×0.2 |"),
        "{far}"
    );
    let again = ok(&study());
    assert!(
        !again.contains(" train ") && !again.contains(" eval "),
        "{again}"
    );
    std::fs::remove_dir_all(&work).unwrap();
}
