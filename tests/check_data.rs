//! `pdcast check-data`: a clean tree passes; every kind of corruption is listed with its file
//! name, all at once, and the command exits 2 with a count.
mod data_fixtures;

use data_fixtures::*;
use std::path::Path;
use std::process::Output;

fn check(cfg: &Path) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args(["check-data", "--config"])
        .arg(cfg)
        .output()
        .expect("running pdcast")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn k360_config(dir: &Path, root: &Path) -> std::path::PathBuf {
    let cfg = dir.join("cfg.yaml");
    let yaml = format!(
        "kind: kitti360\nroot: {}\nresize: [48, 64]\nsize_multiple: 16\n",
        root.display()
    );
    write_config(&cfg, &yaml);
    cfg
}

#[test]
fn clean_trees_pass() {
    let dir = tmp_dir("check_clean");
    let (k, d, r) = (dir.join("k360"), dir.join("dvps"), dir.join("kraw"));
    kitti360(&k);
    cityscapes_dvps(&d);
    kitti_raw(&r);
    let cfg = dir.join("cfg.yaml");
    let yaml = format!(
        "kind: kitti360\nroot: {}\nresize: [48, 64]\nsize_multiple: 16\nmixed:\n  - {{kind: cityscapes-dvps, root: {}, \
         val_split: '', resize: [32, 64], horizons: [0, 1, 2], photometric_offsets: [-1]}}\n  - {{kind: kitti-raw, root: {}, \
         val_split: '', resize: [32, 48], horizons: [0, 1]}}\n",
        k.display(),
        d.display(),
        r.display()
    );
    write_config(&cfg, &yaml);
    // calib_cam_to_pose.txt is optional (the reader then gives no poses): not a problem
    std::fs::remove_file(k.join("calibration/calib_cam_to_pose.txt")).unwrap();
    let out = check(&cfg);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("no problems"), "{stdout}");
    assert!(
        stdout.contains("kitti360 train: 2 samples") && stdout.contains("kitti360 val: 3 samples"),
        "{stdout}"
    );
    assert!(
        stdout.contains("cityscapes-dvps train: 2 samples")
            && stdout.contains("kitti-raw train: 4 samples"),
        "{stdout}"
    );
}

#[test]
fn kitti360_corruptions_are_all_listed_with_their_files() {
    let dir = tmp_dir("check_k360");
    let root = dir.join("k360");
    kitti360(&root);
    // truncated PNG
    let img = kitti360_image_path(&root, 5);
    let b = std::fs::read(&img).unwrap();
    std::fs::write(&img, &b[..b.len() / 2]).unwrap();
    // missing LiDAR scan of a labelled frame
    std::fs::remove_file(kitti360_scan_path(&root, 2)).unwrap();
    // truncated LiDAR scan
    let scan = kitti360_scan_path(&root, 8);
    let b = std::fs::read(&scan).unwrap();
    std::fs::write(&scan, &b[..b.len() - 6]).unwrap();
    // garbled calibration
    write(
        &root.join("calibration/calib_cam_to_velo.txt"),
        "0 0 1 0.8 -1 0 0 0.3 0 -1 0\n",
    );
    // wrong bit depth (16-bit semantic) and wrong channels (RGB instance)
    save_gray16(&kitti360_semantic_path(&root, 1), W, H, |_, _| 7);
    save_rgb(&kitti360_instance_path(&root, 3), W, H, |_, _| [1, 2, 3]);
    // split entry without its instance file, and a missing frame inside the sequence
    std::fs::remove_file(kitti360_instance_path(&root, 4)).unwrap();
    std::fs::remove_file(kitti360_image_path(&root, 7)).unwrap();
    // a garbled split line
    let list = root.join("data_2d_semantics/train/2013_05_28_drive_val_frames.txt");
    let mut t = std::fs::read_to_string(&list).unwrap();
    t.push_str("not/a/kitti360/path.png\n");
    std::fs::write(&list, t).unwrap();
    // garbled poses
    write(
        &root.join(format!("data_poses/{SEQ}/poses.txt")),
        "0 1 0 0 0 0 1 0 0 0 0 1 0\n1 1 0 zero\n",
    );

    let out = check(&k360_config(&dir, &root));
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    let has = |file: &str, what: &str| {
        stdout
            .lines()
            .any(|l| l.starts_with("problem: ") && l.contains(file) && l.contains(what))
    };
    let expected = [
        ("data_rect/0000000005.png", "truncated"),
        ("velodyne_points/data/0000000002.bin", "missing LiDAR scan"),
        (
            "velodyne_points/data/0000000008.bin",
            "truncated LiDAR scan",
        ),
        ("calib_cam_to_velo.txt", "expected 12 numbers, found 11"),
        ("semantic/0000000001.png", "expected 8-bit grey"),
        ("instance/0000000003.png", "expected 16-bit grey"),
        ("instance/0000000004.png", "missing instance label"),
        ("data_rect/0000000007.png", "missing frame 7"),
        ("drive_val_frames.txt", "line 13"),
        ("poses.txt", "line 2"),
    ];
    for (file, what) in expected {
        assert!(
            has(file, what),
            "no problem `{what}` for {file} in:\n{stdout}"
        );
    }
    let n = stdout
        .lines()
        .filter(|l| l.starts_with("problem: "))
        .count();
    assert_eq!(n, expected.len(), "{stdout}");
    assert!(
        stderr.contains(&format!("error: check-data: {n} problem(s)")),
        "{stderr}"
    );
}

#[test]
fn cityscapes_dvps_and_kitti_raw_corruptions() {
    let dir = tmp_dir("check_other");
    let (d, r) = (dir.join("dvps"), dir.join("kraw"));
    cityscapes_dvps(&d);
    kitti_raw(&r);
    let split = d.join("video_sequence/train");
    std::fs::remove_file(split.join(format!("{}_depth.png", dvps_stem(0, 2)))).unwrap();
    save_gray8(
        &split.join(format!("{}_gtFine_instanceTrainIds.png", dvps_stem(1, 4))),
        DW,
        DH,
        |_, _| 0,
    );
    for suffix in ["leftImg8bit", "gtFine_instanceTrainIds", "depth"] {
        std::fs::remove_file(split.join(format!("{}_{suffix}.png", dvps_stem(1, 2)))).unwrap();
    }
    std::fs::write(split.join("stray.png"), b"x").unwrap();
    std::fs::remove_file(r.join(format!("{DRIVE}/velodyne_points/data/0000000005.bin"))).unwrap();
    write(
        &r.join("2011_09_26/calib_velo_to_cam.txt"),
        "R: 1 0 0 0 1 0 0 0 1\n",
    );
    let cfg = dir.join("cfg.yaml");
    let yaml = format!(
        "kind: cityscapes-dvps\nroot: {}\nval_split: ''\nresize: [32, 64]\nsize_multiple: 16\nhorizons: [0, 1, 2]\nphotometric_offsets: [-1]\n\
         mixed:\n  - {{kind: kitti-raw, root: {}, val_split: '', resize: [32, 48], horizons: [0, 1]}}\n",
        d.display(),
        r.display()
    );
    write_config(&cfg, &yaml);
    let out = check(&cfg);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    let expected = [
        (format!("{}_depth.png", dvps_stem(0, 2)), "missing file"),
        (
            format!("{}_gtFine_instanceTrainIds.png", dvps_stem(1, 4)),
            "expected 16-bit grey",
        ),
        (
            "000001_000002_*".to_string(),
            "missing frame 2 of sequence 000001",
        ),
        ("stray.png".to_string(), "file name is not"),
        (
            "velodyne_points/data/0000000005.bin".to_string(),
            "missing LiDAR scan",
        ),
        ("calib_velo_to_cam.txt".to_string(), "missing key T"),
    ];
    for (file, what) in &expected {
        assert!(
            stdout
                .lines()
                .any(|l| l.contains(file.as_str()) && l.contains(what)),
            "no `{what}` for {file} in:\n{stdout}"
        );
    }
    let n = stdout
        .lines()
        .filter(|l| l.starts_with("problem: "))
        .count();
    assert_eq!(n, expected.len(), "{stdout}");
    assert!(stderr.contains(&format!("{n} problem(s)")), "{stderr}");
}

#[test]
fn a_split_without_usable_samples_is_a_problem() {
    let dir = tmp_dir("check_nosample");
    let root = dir.join("k360");
    kitti360(&root);
    let cfg = dir.join("cfg.yaml");
    let yaml = format!(
        "root: {}\nresize: [48, 64]\nsize_multiple: 16\nhorizons: [0, 9]\n",
        root.display()
    );
    write_config(&cfg, &yaml);
    let out = check(&cfg);
    let (stdout, _) = text(&out);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stdout.contains("kitti360 train: no usable sample"),
        "{stdout}"
    );
}

/// KITTI raw frames stored as JPEG are decoded in full too: a truncated one is a problem.
#[test]
fn kitti_raw_jpeg_frames_are_decoded() {
    let dir = tmp_dir("check_jpeg");
    let r = dir.join("kraw");
    kitti_raw(&r);
    let images = r.join(format!("{DRIVE}/image_02/data"));
    let mut jpgs = vec![];
    for e in std::fs::read_dir(&images).unwrap() {
        let p = e.unwrap().path();
        if p.extension().and_then(|x| x.to_str()) == Some("png") {
            let jpg = p.with_extension("jpg");
            image::open(&p).unwrap().to_rgb8().save(&jpg).unwrap();
            std::fs::remove_file(&p).unwrap();
            jpgs.push(jpg);
        }
    }
    jpgs.sort();
    let cfg = dir.join("cfg.yaml");
    let yaml = format!(
        "kind: kitti-raw\nroot: {}\nval_split: ''\nresize: [32, 48]\nsize_multiple: 16\nhorizons: [0, 1]\n",
        r.display()
    );
    write_config(&cfg, &yaml);
    let out = check(&cfg);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "JPEG frames: {stdout}\n{stderr}");
    let bad = &jpgs[1];
    let bytes = std::fs::read(bad).unwrap();
    std::fs::write(bad, &bytes[..bytes.len() / 2]).unwrap();
    let out = check(&cfg);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    let name = bad.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("problem: ") && l.contains(&name)),
        "{name} not reported:\n{stdout}"
    );
}

#[test]
fn cityscapes_corruptions() {
    let dir = tmp_dir("check_cityscapes");
    let root = dir.join("cs");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args([
            "gen-data",
            "cityscapes",
            "--sequences",
            "2",
            "--height",
            "32",
        ])
        .args(["--width", "64", "--threads", "1", "--out"])
        .arg(&root)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = dir.join("cfg.yaml");
    write_config(
        &cfg,
        &format!(
            "kind: cityscapes\nroot: {}\nresize: [32, 64]\nlabel_set: cityscapes19\nframe_stride: 3\n\
             horizons: [0, 1, 3]\nentry_frame: each-target\n",
            root.display()
        ),
    );
    let out = check(&cfg);
    assert!(out.status.success(), "{:?}", text(&out));
    assert!(
        text(&out)
            .0
            .contains("cityscapes val (horizon 3): 1 samples"),
        "{:?}",
        text(&out)
    );
    let seq = root.join("leftImg8bit_sequence/train/frankfurt");
    std::fs::remove_file(seq.join("frankfurt_000000_000007_leftImg8bit.png")).unwrap();
    let gt = root.join("gtFine/val/lindau/lindau_000000_000019_gtFine_instanceIds.png");
    save_gray8(&gt, 64, 32, |_, _| 0);
    write(
        &root.join("camera/val/lindau/lindau_000000_000019_camera.json"),
        "{\"intrinsic\": {\"fx\": 1}}",
    );
    let out = check(&cfg);
    let (stdout, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
    for (file, what) in [
        ("frankfurt_000000_000007_leftImg8bit.png", "missing frame 7"),
        (
            "lindau_000000_000019_gtFine_instanceIds.png",
            "expected 16-bit grey",
        ),
        (
            "lindau_000000_000019_camera.json",
            "missing or non-numeric intrinsic.fy",
        ),
    ] {
        assert!(
            stdout.lines().any(|l| l.contains(file) && l.contains(what)),
            "{file}: {what}\n{stdout}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
