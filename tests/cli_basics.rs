//! The binary: linking (RUNPATH, libtorch_cuda), doctor, and strict config errors (exit 2).
mod common;

#[test]
fn binary_has_runpath_and_links_libtorch_for_real() {
    let out = std::process::Command::new("readelf")
        .args(["-d", env!("CARGO_BIN_EXE_pdcast")])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let runpath = text
        .lines()
        .find(|l| l.contains("(RUNPATH)") || l.contains("(RPATH)"))
        .expect("no RUNPATH");
    assert!(runpath.contains("torch/lib"), "{runpath}");
    assert!(
        text.contains("[libtorch.so]"),
        "libtorch.so is not NEEDED (it pulls libtorch_cuda):\n{text}"
    );
    assert!(text.contains("[libtorch_cpu.so]"));
}

#[test]
fn doctor_reports_a_sane_install() {
    let out = common::pdcast(&["doctor"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("libtorch version:   2.11.0"), "{text}");
    assert!(text.contains("libtorch_cuda.so:   loaded"), "{text}");
    assert!(text.contains("CPU bf16:"));
}

fn expect_error(args: &[&str], needles: &[&str]) {
    let out = common::pdcast(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.starts_with("error: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in: {err}");
    }
}

#[test]
fn config_errors_name_key_and_file_and_exit_2() {
    let dir = common::tmpdir("cli-config");
    let bad = dir.join("typo.yaml");
    std::fs::write(&bad, "train:\n  stpes: 10\n").unwrap();
    let bad_s = bad.to_str().unwrap();
    expect_error(&["train", "--config", bad_s], &["typo.yaml", "stpes"]);
    let ok = dir.join("ok.yaml");
    std::fs::write(&ok, "train:\n  steps: 10\n").unwrap();
    let ok_s = ok.to_str().unwrap();
    expect_error(
        &["train", "--config", ok_s, "--set", "optim.lr=-1"],
        &["ok.yaml", "optim.lr"],
    );
    expect_error(
        &["train", "--config", ok_s, "--set", "optim.nope=1"],
        &["optim.nope"],
    );
    expect_error(
        &["train", "--config", ok_s, "--set", "justakey"],
        &["justakey", "key=value"],
    );
    expect_error(
        &["train", "--config", ok_s, "--set", "model.name=resnet9000"],
        &["model.name", "resnet9000"],
    );
    // a relative data.root resolves against the working directory, and the problem says which
    let cwd = std::env::current_dir().unwrap().display().to_string();
    let out = common::pdcast(&[
        "check-data",
        "--config",
        ok_s,
        "--set",
        "data.root=no/such/tree",
    ]);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.code(), Some(2), "{said}");
    for n in ["no/such/tree", "relative to the working directory", &cwd] {
        assert!(said.contains(n), "`{n}` not in: {said}");
    }
    expect_error(
        &[
            "train",
            "--config",
            dir.join("missing.yaml").to_str().unwrap(),
        ],
        &["missing.yaml"],
    );
    expect_error(
        &[
            "train",
            "--config",
            ok_s,
            "--resume",
            dir.join("nope.safetensors").to_str().unwrap(),
        ],
        &["nope.safetensors"],
    );
    std::fs::write(&bad, "train: [unclosed\n").unwrap();
    expect_error(&["train", "--config", bad_s], &["typo.yaml", "YAML"]);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn setup_refuses_a_venv_with_the_wrong_torch() {
    // a fake venv whose python claims torch 2.10.0: both scripts fail fast with a clear message
    let dir = common::tmpdir("fake-venv");
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let py = bin.join("python");
    std::fs::write(&py, "#!/bin/sh\necho 2.10.0\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&py, std::fs::Permissions::from_mode(0o755)).unwrap();
    let setup = std::process::Command::new("bash")
        .arg(common::repo("tools/setup_venv.sh"))
        .args([
            "python3",
            dir.to_str().unwrap(),
            "2.11.0",
            "0.26.0",
            "1.0.31",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&setup.stderr);
    assert_eq!(setup.status.code(), Some(2), "{err}");
    assert!(
        err.contains("error:") && err.contains("2.10.0") && err.contains("torch==2.11.0"),
        "{err}"
    );
    let check = std::process::Command::new("bash")
        .arg(common::repo("tools/check_venv.sh"))
        .args([py.to_str().unwrap(), "2.11.0"])
        .output()
        .unwrap();
    assert_eq!(check.status.code(), Some(2));
    std::fs::remove_dir_all(dir).unwrap();
}
