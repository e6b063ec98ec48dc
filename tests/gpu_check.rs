//! `make gpu-check` cannot rot before a GPU is at hand (issue 46): its dry run,
//! `GPU_CHECK_DEVICE=cpu bash tools/gpu_check.sh`, runs every part at a tiny size (the CUDA runs
//! are the CPU runs themselves, gloo for NCCL) and every row must hold; without a
//! GPU and without the flag the script says so and exits 0. docs/benchmarks.md, "gpu-check".
mod common;
use common::*;
use std::process::Command;

fn script(env: &[(&str, &str)], args: &[&str]) -> std::process::Output {
    let mut c = Command::new("bash");
    c.arg(repo("tools/gpu_check.sh"))
        .args(args)
        .env("PDCAST_BIN", env!("CARGO_BIN_EXE_pdcast"))
        .env("PDCAST_PYTHON", python())
        .env_remove("GPU_CHECK_DEVICE");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("running bash")
}

#[test]
fn dry_run_every_part_holds() {
    let dir = tmpdir("gpu-check");
    let out = dir.join("out");
    let o = script(
        &[("GPU_CHECK_DEVICE", "cpu")],
        &["--out", out.to_str().unwrap()],
    );
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{text}");
    let raw: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(
        table.contains("| part | check | result | measured | bound | s |"),
        "{table}"
    );
    for part in [
        "doctor",
        "data",
        "correctness",
        "bf16",
        "speed",
        "export",
        "nccl",
    ] {
        let rows = raw[part]["rows"]
            .as_array()
            .unwrap_or_else(|| panic!("{part}: {text}"));
        assert!(!rows.is_empty(), "{part}: no rows");
        for r in rows {
            assert_eq!(r["result"], "ok", "{part}: {r}\n{table}");
        }
    }
    // the dry run's speed row: the largest-batch probe (batch 2) at bf16, beside the peer
    let speed = raw["speed"]["rows"].as_array().unwrap();
    assert_eq!(speed.len(), 1, "{table}");
}

#[test]
fn no_gpu_no_flag_says_so_and_exits_0() {
    if Command::new("nvidia-smi")
        .arg("-L")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        eprintln!("a GPU is present: the no-GPU answer is not what this machine gives");
        return;
    }
    let o = script(&[], &[]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("no GPU"));
}
