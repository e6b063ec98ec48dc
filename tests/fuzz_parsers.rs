//! Fuzz-style robustness of the parsers of outside files (issue 21): random truncations and byte
//! flips of valid files — a safetensors checkpoint (header, metadata, CRCs), KITTI-360 and KITTI
//! raw calibration, poses, split lists, a Cityscapes camera JSON and PNG label maps. Each mutant
//! must give an error or, where the format cannot tell (a digit of a text number), a value; never
//! a panic, and never different tensors or pixels from a binary file that verifies. A few mutants
//! also go through the binary, which must exit 2 with `error:` (not a signal). Seeded, a few
//! seconds.
mod common;
mod data_fixtures;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// Mutants of `bytes`: every kind a truncation at a random length, one to three random byte
/// flips, or an inserted / deleted byte; the first few are the edge cases (empty, one byte).
fn mutants(bytes: &[u8], n: usize, seed: u64) -> Vec<Vec<u8>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![
        vec![],
        bytes[..1].to_vec(),
        bytes[..bytes.len() - 1].to_vec(),
    ];
    while out.len() < n {
        let mut b = bytes.to_vec();
        match rng.random_range(0..4) {
            0 => b.truncate(rng.random_range(0..bytes.len())),
            1 => {
                for _ in 0..rng.random_range(1..=3) {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
            2 => {
                let i = rng.random_range(0..b.len());
                b[i] = rng.random();
            }
            _ => {
                let i = rng.random_range(0..b.len());
                if rng.random() {
                    b.remove(i);
                } else {
                    b.insert(i, rng.random());
                }
            }
        }
        if b != bytes {
            out.push(b);
        }
    }
    out
}

/// Runs `f`, failing the test on a panic (the mutant's index is named).
fn no_panic<T>(what: &str, i: usize, f: impl FnOnce() -> T) -> T {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
        .unwrap_or_else(|_| panic!("{what}: mutant {i} panicked"))
}

fn checkpoint_bytes() -> Vec<u8> {
    let state = pdcast::train::checkpoint::TrainState {
        step: 3,
        ..Default::default()
    };
    let meta = [
        ("format", "pdcast-checkpoint-1".to_string()),
        ("state", serde_json::to_string(&state).unwrap()),
        ("config", "train:\n  steps: 4\n".to_string()),
    ]
    .map(|(k, v)| (k.to_string(), v));
    let t = |n: i64| tch::Tensor::arange(n, tch::kind::FLOAT_CPU) * 0.5;
    let tensors = vec![
        ("model.a.weight".to_string(), t(12).view([3, 4])),
        ("model.b".to_string(), t(5)),
        ("optim.exp_avg.b".to_string(), t(5)),
    ];
    pdcast::tensor_io::to_bytes(&tensors, meta.into_iter().collect()).unwrap()
}

#[test]
fn safetensors_and_checkpoint_mutants_are_errors_or_the_same_content() {
    let good = checkpoint_bytes();
    let reference = pdcast::tensor_io::from_bytes(&good).unwrap();
    let mut errors = 0;
    for (i, m) in mutants(&good, 600, 1).iter().enumerate() {
        match no_panic("safetensors", i, || pdcast::tensor_io::from_bytes(m)) {
            Err(_) => errors += 1,
            Ok(l) => {
                // only a change the format ignores (header padding spelled otherwise) may load
                assert_eq!(l.metadata, reference.metadata, "mutant {i}");
                for (k, t) in &reference.tensors {
                    assert!(l.tensors[k].equal(t), "mutant {i}: tensor {k} differs");
                }
            }
        }
    }
    assert!(errors > 550, "{errors}");
    // the checkpoint reader on files: also its metadata checks; and the header-only reader
    let d = common::tmpdir("fuzz-ckpt");
    for (i, m) in mutants(&good, 80, 2).iter().enumerate() {
        let p = d.join(format!("step-{i:08}.safetensors"));
        std::fs::write(&p, m).unwrap();
        if let Ok(c) = no_panic("checkpoint", i, || pdcast::train::checkpoint::load(&p)) {
            assert_eq!(c.state.step, 3, "mutant {i}");
        }
        let _ = no_panic("header", i, || pdcast::tensor_io::read_metadata(&p));
        std::fs::remove_file(&p).unwrap();
    }
    std::fs::remove_dir_all(d).unwrap();
}

/// A file `name` in `dir` with `bytes`.
fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Whether a mutated file parses.
type Parse = Box<dyn Fn(&Path) -> bool>;

#[test]
fn calibration_pose_split_and_camera_mutants_never_panic() {
    use pdcast::data::{calib, cityscapes, kitti360, kitti_raw};
    let d = common::tmpdir("fuzz-text");
    let k360 = d.join("k360");
    data_fixtures::kitti360(&k360);
    let kraw = d.join("kraw");
    data_fixtures::kitti_raw(&kraw);
    let cal = k360.join("calibration");
    let date = kraw.join("2011_09_26");
    let camera = br#"{"extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.026, "yaw": -0.0195, "z": 1.18}, "intrinsic": {"fx": 2262.52, "fy": 2265.3017905988554, "u0": 1096.98, "v0": 513.137}}"#;
    // (file, how to parse it); every file's original parses
    let files: Vec<(PathBuf, Parse)> = vec![
        (
            cal.join("perspective.txt"),
            Box::new(|p: &Path| calib::Kitti360Calib::load(p.parent().unwrap()).is_ok()),
        ),
        (
            cal.join("calib_cam_to_velo.txt"),
            Box::new(|p: &Path| calib::Kitti360Calib::load(p.parent().unwrap()).is_ok()),
        ),
        (
            cal.join("calib_cam_to_pose.txt"),
            Box::new(|p: &Path| calib::Kitti360Calib::load(p.parent().unwrap()).is_ok()),
        ),
        (
            date.join("calib_cam_to_cam.txt"),
            Box::new(|p: &Path| calib::KittiRawCalib::load(p.parent().unwrap(), 2).is_ok()),
        ),
        (
            date.join("calib_velo_to_cam.txt"),
            Box::new(|p: &Path| calib::KittiRawCalib::load(p.parent().unwrap(), 2).is_ok()),
        ),
        (
            k360.join(format!("data_poses/{}/poses.txt", data_fixtures::SEQ)),
            Box::new(|p: &Path| {
                std::fs::read_to_string(p).is_ok_and(|t| calib::parse_poses(p, &t).is_ok())
            }),
        ),
        (
            k360.join("data_2d_semantics/train/2013_05_28_drive_val_frames.txt"),
            Box::new(|p: &Path| kitti360::read_split(p).is_ok_and(|(_, bad)| bad.is_empty())),
        ),
        (
            kraw.join("splits/eigen_zhou/train_files.txt"),
            Box::new(|p: &Path| kitti_raw::read_split(p).is_ok_and(|(_, bad)| bad.is_empty())),
        ),
        (
            put(&d, "camera.json", camera),
            Box::new(|p: &Path| cityscapes::read_camera(p).is_ok()),
        ),
    ];
    for (n, (file, parse)) in files.iter().enumerate() {
        let good = std::fs::read(file).unwrap();
        assert!(parse(file), "{} does not parse", file.display());
        let mut refused = 0;
        let all = mutants(&good, 120, 10 + n as u64);
        for (i, m) in all.iter().enumerate() {
            std::fs::write(file, m).unwrap();
            if !no_panic(&file.display().to_string(), i, || parse(file)) {
                refused += 1;
            }
        }
        std::fs::write(file, &good).unwrap();
        // most mutants break a number, a key or a path; some only change a digit
        assert!(
            refused * 3 > all.len(),
            "{}: only {refused} of {} refused",
            file.display(),
            all.len()
        );
    }
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn png_label_map_mutants_are_errors_or_the_same_pixels() {
    use pdcast::data::io::{read_gray16, read_gray8, read_rgb8};
    let d = common::tmpdir("fuzz-png");
    let k360 = d.join("k360");
    data_fixtures::kitti360(&k360);
    let sem = data_fixtures::kitti360_semantic_path(&k360, 3);
    let inst = data_fixtures::kitti360_instance_path(&k360, 3);
    let rgb = data_fixtures::kitti360_image_path(&k360, 3);
    type Read = fn(&Path) -> anyhow::Result<Vec<u8>>;
    let readers: [(&PathBuf, Read); 3] = [
        (&sem, |p| read_gray8(p).map(|x| x.data)),
        (&inst, |p| {
            read_gray16(p).map(|x| x.data.iter().flat_map(|v| v.to_le_bytes()).collect())
        }),
        (&rgb, |p| read_rgb8(p).map(|x| x.data)),
    ];
    for (n, (file, read)) in readers.iter().enumerate() {
        let good = std::fs::read(file).unwrap();
        let pixels = read(file).unwrap();
        let m = d.join(format!("m{n}.png"));
        for (i, bytes) in mutants(&good, 200, 30 + n as u64).iter().enumerate() {
            std::fs::write(&m, bytes).unwrap();
            match no_panic("png", i, || read(&m)) {
                Err(e) => assert!(format!("{e:#}").contains("m"), "{e:#}"),
                Ok(px) => assert_eq!(
                    px,
                    pixels,
                    "{}: mutant {i} decoded to other pixels",
                    file.display()
                ),
            }
        }
    }
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn the_binary_exits_2_on_corrupt_checkpoints() {
    let good = checkpoint_bytes();
    let d = common::tmpdir("fuzz-bin");
    for (i, m) in mutants(&good, 6, 3).iter().enumerate() {
        let p = d.join(format!("c{i}.safetensors"));
        std::fs::write(&p, m).unwrap();
        let out = d.join(format!("x{i}.safetensors"));
        let o = common::pdcast(&[
            "export",
            "--checkpoint",
            p.to_str().unwrap(),
            "--format",
            "safetensors",
            "--out",
            out.to_str().unwrap(),
        ]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "mutant {i}: {e}");
        assert!(e.starts_with("error: ") && !out.exists(), "mutant {i}: {e}");
    }
    std::fs::remove_dir_all(d).unwrap();
}
