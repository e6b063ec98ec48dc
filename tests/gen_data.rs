//! `pdcast gen-data`: layouts, encodings, LiDAR ↔ exact-depth consistency through the written
//! calibration (projection written here, independent of the readers), temporal instance ids,
//! determinism, and argument errors. Small sizes: the whole file runs in a few seconds.
mod common;

use image::{ColorType, DynamicImage};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

fn gen(dataset: &str, out: &Path, extra: &[&str]) {
    let mut args = vec!["gen-data", dataset, "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = common::pdcast(&args);
    assert!(
        o.status.success(),
        "gen-data {dataset} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Arguments of the shared tree of each dataset (generated once per test run, single-threaded).
fn fixture_args(dataset: &str) -> &'static [&'static str] {
    match dataset {
        "kitti360" => &[
            "--sequences",
            "2",
            "--frames",
            "11",
            "--height",
            "96",
            "--width",
            "352",
            "--seed",
            "3",
        ],
        "cityscapes-dvps" | "cityscapes" => &[
            "--sequences",
            "2",
            "--height",
            "64",
            "--width",
            "128",
            "--seed",
            "3",
        ],
        _ => &[
            "--sequences",
            "2",
            "--frames",
            "6",
            "--height",
            "96",
            "--width",
            "320",
            "--seed",
            "3",
        ],
    }
}

/// The shared tree of `dataset` under CARGO_TARGET_TMPDIR (rewritten by every test run).
fn fixture(dataset: &'static str) -> PathBuf {
    static TREES: OnceLock<Mutex<BTreeMap<&'static str, PathBuf>>> = OnceLock::new();
    let mut trees = TREES
        .get_or_init(|| Mutex::new(BTreeMap::new()))
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    trees
        .entry(dataset)
        .or_insert_with(|| {
            let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join("gen_data");
            let root = base.join(dataset);
            let _ = std::fs::remove_dir_all(&root);
            std::fs::create_dir_all(&base).unwrap();
            gen(
                dataset,
                &root,
                &[fixture_args(dataset), &["--threads", "1"]].concat(),
            );
            assert!(!base
                .join(format!("{dataset}.tmp-{}", std::process::id()))
                .exists());
            root
        })
        .clone()
}

fn png(path: &Path) -> DynamicImage {
    image::ImageReader::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .decode()
        .unwrap()
}

fn png16(path: &Path) -> (usize, Vec<u16>) {
    let im = png(path);
    assert_eq!(im.color(), ColorType::L16, "{}", path.display());
    (im.width() as usize, im.into_luma16().into_raw())
}

/// `KEY: values` lines; lines whose values are not all numbers are skipped.
fn calib(path: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .filter_map(|l| {
            let (k, v) = l.split_once(':')?;
            let vals: Result<Vec<f64>, _> = v.split_whitespace().map(str::parse).collect();
            Some((k.trim().to_string(), vals.ok()?))
        })
        .collect()
}

type M4 = [[f64; 4]; 4];

fn m4(v: &[f64]) -> M4 {
    let mut m = [[0.0; 4]; 4];
    for (i, x) in v.iter().enumerate() {
        m[i / 4][i % 4] = *x;
    }
    if v.len() == 12 {
        m[3][3] = 1.0;
    }
    m
}

fn mul(a: &M4, b: &M4) -> M4 {
    let mut r = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            r[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

/// Gauss–Jordan inverse with partial pivoting.
fn inv(m: &M4) -> M4 {
    let mut a = *m;
    let mut r = m4(&[
        1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
    ]);
    for c in 0..4 {
        let p = (c..4)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        r.swap(c, p);
        let d = a[c][c];
        for j in 0..4 {
            a[c][j] /= d;
            r[c][j] /= d;
        }
        for i in (0..4).filter(|&i| i != c) {
            let f = a[i][c];
            for j in 0..4 {
                a[i][j] -= f * a[c][j];
                r[i][j] -= f * r[c][j];
            }
        }
    }
    r
}

fn apply(m: &M4, p: [f64; 3]) -> [f64; 3] {
    let q = |i: usize| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    [q(0), q(1), q(2)]
}

/// `<frame> <values...>` lines of a poses file: the values of each line.
fn pose_rows(path: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let row = |l: &str| {
        l.split_whitespace()
            .skip(1)
            .map(|x| x.parse().unwrap())
            .collect()
    };
    text.lines().map(row).collect()
}

/// [R 0; 0 1] of a row-major 3×3 rotation.
fn rot4(r: &[f64]) -> M4 {
    m4(&[
        r[0], r[1], r[2], 0., r[3], r[4], r[5], 0., r[6], r[7], r[8], 0., 0., 0., 0., 1.,
    ])
}

fn velodyne(path: &Path) -> Vec<[f64; 4]> {
    let b = std::fs::read(path).unwrap();
    assert_eq!(b.len() % 16, 0, "{}", path.display());
    b.chunks_exact(16)
        .map(|c| {
            std::array::from_fn(|i| {
                f32::from_le_bytes(c[4 * i..4 * i + 4].try_into().unwrap()) as f64
            })
        })
        .collect()
}

/// Projects a scan with `velo_to_cam` (4×4) and the 3×4 `p`; compares with the exact depth of
/// the hit pixels. `minus_one`: monodepth2's round(u) − 1. Returns (in-view returns, behind).
fn check_scan(
    scan: &Path,
    exact: &Path,
    velo_to_cam: &M4,
    p: &[f64],
    minus_one: bool,
    vel_depth: bool,
) -> (usize, usize) {
    let (w, ex) = png16(exact);
    let h = ex.len() / w;
    let (mut hits, mut behind, mut seen) = (0, 0, BTreeSet::new());
    for pt in velodyne(scan) {
        let c = apply(velo_to_cam, [pt[0], pt[1], pt[2]]);
        let q: Vec<f64> = (0..3)
            .map(|i| p[4 * i] * c[0] + p[4 * i + 1] * c[1] + p[4 * i + 2] * c[2] + p[4 * i + 3])
            .collect();
        if q[2] <= 0.0 || (minus_one && pt[0] < 0.0) {
            behind += 1;
            continue;
        }
        let off = if minus_one { 1.0 } else { 0.0 };
        let (u, v) = (
            (q[0] / q[2]).round_ties_even() - off,
            (q[1] / q[2]).round_ties_even() - off,
        );
        if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
            continue;
        }
        let (u, v) = (u as usize, v as usize);
        assert!(
            seen.insert((v, u)),
            "{}: two returns on pixel ({v}, {u})",
            scan.display()
        );
        let depth = if vel_depth { pt[0] } else { q[2] };
        let e = ex[v * w + u] as f64 / 256.0;
        assert!(
            e > 0.0,
            "{}: return on a sky pixel ({v}, {u})",
            scan.display()
        );
        assert!(
            (e - depth).abs() <= 0.5 / 256.0 + 1e-4,
            "{}: pixel ({v}, {u}) lidar {depth} exact {e}",
            scan.display()
        );
        hits += 1;
    }
    (hits, behind)
}

const K360_SEQ: &str = "2013_05_28_drive_0000_sync";

#[test]
fn kitti360_layout_encodings_and_lidar() {
    let root = fixture("kitti360");
    for f in [
        "calibration/perspective.txt",
        "calibration/calib_cam_to_velo.txt",
        "calibration/calib_cam_to_pose.txt",
        "synthetic_manifest.json",
    ] {
        assert!(root.join(f).is_file(), "{f}");
    }
    for seq in [K360_SEQ, "2013_05_28_drive_0002_sync"] {
        for f in [
            format!("data_2d_raw/{seq}/image_00/data_rect/0000000009.png"),
            format!("data_2d_raw/{seq}/image_00/timestamps.txt"),
            format!("data_2d_semantics/train/{seq}/image_00/semantic/0000000009.png"),
            format!("data_2d_semantics/train/{seq}/image_00/instance/0000000009.png"),
            format!("data_2d_semantics/train/{seq}/image_00/semantic_rgb/0000000009.png"),
            format!("data_3d_raw/{seq}/velodyne_points/data/0000000009.bin"),
            format!("data_poses/{seq}/poses.txt"),
            format!("data_poses/{seq}/cam0_to_world.txt"),
            format!("synthetic_exact_depth/{seq}/image_00/0000000009.png"),
        ] {
            assert!(root.join(&f).is_file(), "{f}");
        }
        assert_eq!(
            std::fs::read_to_string(root.join(format!("data_poses/{seq}/poses.txt")))
                .unwrap()
                .lines()
                .count(),
            11
        );
    }
    // split files: "<rgb> <semantic>", every path exists; sequence 0 train, sequence 1 val
    for (split, n) in [("train", 11), ("val", 11)] {
        let text = std::fs::read_to_string(root.join(format!(
            "data_2d_semantics/train/2013_05_28_drive_{split}_frames.txt"
        )))
        .unwrap();
        assert_eq!(text.lines().count(), n);
        for line in text.lines() {
            let f: Vec<&str> = line.split(' ').collect();
            assert_eq!(f.len(), 2, "{line}");
            assert!(
                root.join(f[0]).is_file() && root.join(f[1]).is_file(),
                "{line}"
            );
        }
    }
    // encodings
    let sem_dir = root.join(format!("data_2d_semantics/train/{K360_SEQ}/image_00"));
    let rgb = png(&root.join(format!(
        "data_2d_raw/{K360_SEQ}/image_00/data_rect/0000000000.png"
    )));
    assert_eq!(
        (rgb.color(), rgb.width(), rgb.height()),
        (ColorType::Rgb8, 352, 96)
    );
    let sem = png(&sem_dir.join("semantic/0000000000.png"));
    assert_eq!(sem.color(), ColorType::L8);
    let sem = sem.into_luma8().into_raw();
    let (_, inst) = png16(&sem_dir.join("instance/0000000000.png"));
    let ids: BTreeSet<u8> = sem.iter().copied().collect();
    assert!(
        ids.is_subset(&[7, 8, 9, 11, 17, 20, 21, 22, 23, 24, 26].into()),
        "{ids:?}"
    );
    assert!(
        ids.contains(&7) && ids.contains(&23) && ids.contains(&26),
        "{ids:?}"
    );
    for (s, i) in sem.iter().zip(&inst) {
        // semanticId·1000 + instanceId on every pixel, stuff with instance 0 (as released)
        assert_eq!(i / 1000, *s as u16, "instance {i} on semantic {s}");
        if ![11u8, 17, 24, 26].contains(s) {
            assert_eq!(i % 1000, 0, "instance {i} on stuff {s}");
        }
    }
    // LiDAR: X_rect = R_rect_00 · inv(T_cam0→velo) · X_velo, pixel = round(K X / z)
    let persp = calib(&root.join("calibration/perspective.txt"));
    assert_eq!(persp["S_rect_00"], vec![352.0, 96.0]);
    let r_rect = rot4(&persp["R_rect_00"]);
    let c2v_text = std::fs::read_to_string(root.join("calibration/calib_cam_to_velo.txt")).unwrap();
    let c2v: Vec<f64> = c2v_text
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    let velo_to_rect = mul(&r_rect, &inv(&m4(&c2v)));
    let p = &persp["P_rect_00"];
    for f in [0, 10] {
        let scan = root.join(format!(
            "data_3d_raw/{K360_SEQ}/velodyne_points/data/{f:010}.bin"
        ));
        let exact = root.join(format!(
            "synthetic_exact_depth/{K360_SEQ}/image_00/{f:010}.png"
        ));
        let (hits, behind) = check_scan(&scan, &exact, &velo_to_rect, p, false, false);
        assert!(hits > 96 * 352 / 20, "only {hits} returns in view");
        assert!(behind > 100, "no returns behind the camera ({behind})");
    }
    // poses: cam0_to_world == pose · cam_to_pose(image_00) · inv(R_rect_00)
    let c2p = &calib(&root.join("calibration/calib_cam_to_pose.txt"))["image_00"];
    let poses = pose_rows(&root.join(format!("data_poses/{K360_SEQ}/poses.txt")));
    let cam0 = pose_rows(&root.join(format!("data_poses/{K360_SEQ}/cam0_to_world.txt")));
    assert_eq!(poses.len(), cam0.len());
    for (f, (pv, cv)) in poses.iter().zip(&cam0).enumerate() {
        let m = mul(&mul(&m4(pv), &m4(c2p)), &inv(&r_rect));
        for (a, b) in m.iter().flatten().zip(cv) {
            assert!((a - b).abs() < 1e-8, "frame {f}: {pv:?}");
        }
    }
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("synthetic_manifest.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(manifest["dataset"], "kitti360");
    assert_eq!(manifest["sequences"].as_array().unwrap().len(), 2);
    assert!(manifest["sidecars"]
        .as_array()
        .unwrap()
        .iter()
        .any(|s| s == "synthetic_exact_depth"));
}

/// Per instance value: the world centroid of its pixels (back-projected with the exact depth).
fn world_centroids(
    inst: &[u16],
    depth: &[u16],
    w: usize,
    k: &[f64],
    c2w: &M4,
    thing: u16,
) -> BTreeMap<u16, ([f64; 3], usize)> {
    let mut acc: BTreeMap<u16, ([f64; 3], usize)> = BTreeMap::new();
    for (i, (&id, &d)) in inst.iter().zip(depth).enumerate() {
        if id / 1000 != thing || id % 1000 == 0 || d == 0 {
            continue;
        }
        let z = d as f64 / 256.0;
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let p = apply(c2w, [(u - k[2]) / k[0] * z, (v - k[3]) / k[1] * z, z]);
        let e = acc.entry(id).or_insert(([0.0; 3], 0));
        (0..3).for_each(|j| e.0[j] += p[j]);
        e.1 += 1;
    }
    acc.into_iter()
        .map(|(id, (s, n))| (id, ([s[0] / n as f64, s[1] / n as f64, s[2] / n as f64], n)))
        .collect()
}

#[test]
fn kitti360_instances_persist_and_move() {
    let root = fixture("kitti360");
    let persp = calib(&root.join("calibration/perspective.txt"));
    let p = &persp["P_rect_00"];
    let k = [p[0], p[5], p[2], p[6]];
    let c2w: Vec<M4> = pose_rows(&root.join(format!("data_poses/{K360_SEQ}/cam0_to_world.txt")))
        .iter()
        .map(|v| m4(v))
        .collect();
    let frame = |f: usize| {
        let (w, inst) = png16(&root.join(format!(
            "data_2d_semantics/train/{K360_SEQ}/image_00/instance/{f:010}.png"
        )));
        let (_, depth) = png16(&root.join(format!(
            "synthetic_exact_depth/{K360_SEQ}/image_00/{f:010}.png"
        )));
        (
            world_centroids(&inst, &depth, w, &k, &c2w[f], 26),
            world_centroids(&inst, &depth, w, &k, &c2w[f], 24),
        )
    };
    let ((cars0, people0), (cars1, people1)) = (frame(0), frame(10));
    let common_cars: Vec<u16> = cars0
        .keys()
        .filter(|id| cars1.contains_key(id))
        .copied()
        .collect();
    assert!(
        !common_cars.is_empty(),
        "no car seen in frames 0 and 10: {:?} / {:?}",
        cars0.keys(),
        cars1.keys()
    );
    assert!(
        people0.keys().chain(people1.keys()).count() > 0,
        "no pedestrians"
    );
    // objects enter and leave the view
    let ids = |c: &BTreeMap<u16, ([f64; 3], usize)>, p: &BTreeMap<u16, ([f64; 3], usize)>| {
        c.keys().chain(p.keys()).copied().collect::<BTreeSet<u16>>()
    };
    let (seen0, seen1) = (ids(&cars0, &people0), ids(&cars1, &people1));
    assert!(
        seen0.difference(&seen1).count() > 0,
        "nothing left the view"
    );
    assert!(
        seen1.difference(&seen0).count() > 0,
        "nothing entered the view"
    );
    // some car moved ≥ 4 m in the world over 1 s (all lane cars drive at ≥ 6 m/s)
    let moved = |a: [f64; 3], b: [f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let max_move = common_cars
        .iter()
        .map(|id| moved(cars0[id].0, cars1[id].0))
        .fold(0.0, f64::max);
    assert!(max_move > 4.0, "no car moved in the world: {max_move} m");
    // ...and ids are not reused for other objects: the same id stays at about the same height
    for id in &common_cars {
        assert!(
            (cars0[id].0[2] - cars1[id].0[2]).abs() < 1.0,
            "car {id} jumped"
        );
    }
}

#[test]
fn cityscapes_dvps_layout_and_panoptic() {
    let root = fixture("cityscapes-dvps");
    let mut groups: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
    for split in ["train", "val"] {
        for e in std::fs::read_dir(root.join("video_sequence").join(split)).unwrap() {
            let name = e.unwrap().file_name().into_string().unwrap();
            let f: Vec<&str> = name.splitn(6, '_').collect();
            assert_eq!(f.len(), 6, "{name}");
            assert!(
                [
                    "leftImg8bit.png",
                    "gtFine_instanceTrainIds.png",
                    "depth.png"
                ]
                .contains(&f[5]),
                "{name}"
            );
            groups
                .entry((split.into(), f[0].into()))
                .or_default()
                .push(name);
        }
    }
    assert_eq!(groups.len(), 2, "{:?}", groups.keys());
    let mut ids_per_frame = Vec::new();
    for ((split, _), names) in &groups {
        assert_eq!(names.len(), 18, "6 frames × 3 files");
        let mut imgs: Vec<&String> = names
            .iter()
            .filter(|n| n.ends_with("_leftImg8bit.png"))
            .collect();
        imgs.sort();
        for img in imgs {
            let dirp = root.join("video_sequence").join(split);
            let stem = img.trim_end_matches("_leftImg8bit.png");
            assert_eq!(png(&dirp.join(img)).color(), ColorType::Rgb8);
            let (_, pan) = png16(&dirp.join(format!("{stem}_gtFine_instanceTrainIds.png")));
            let (_, depth) = png16(&dirp.join(format!("{stem}_depth.png")));
            let (_, exact) = png16(&root.join(format!(
                "synthetic_exact_depth/video_sequence/{split}/{stem}_depth.png"
            )));
            assert_eq!(depth, exact);
            for (&v, &d) in pan.iter().zip(&depth) {
                let class = v / 1000;
                assert!(
                    v == 32000 || (class <= 18 && (class >= 11 || v % 1000 == 0)),
                    "panoptic value {v}"
                );
                assert_eq!(class == 10, d == 0, "sky ⇔ no depth (value {v}, depth {d})");
            }
            if split == "train" {
                ids_per_frame.push(
                    pan.iter()
                        .filter(|&&v| (11000..19000).contains(&v))
                        .copied()
                        .collect::<BTreeSet<u16>>(),
                );
            }
        }
    }
    // thing ids persist over the 6 frames of a sequence
    let first = &ids_per_frame[0];
    assert!(
        first
            .iter()
            .any(|id| ids_per_frame[1..].iter().all(|s| s.contains(id))),
        "{ids_per_frame:?}"
    );
}

#[test]
fn kitti_raw_layout_splits_and_monodepth2_projection() {
    let root = fixture("kitti-raw");
    let drives = [
        ("2011_09_26", "2011_09_26_drive_0001_sync"),
        ("2011_09_28", "2011_09_28_drive_0001_sync"),
    ];
    for (date, drive) in drives {
        for f in ["calib_cam_to_cam.txt", "calib_velo_to_cam.txt"] {
            assert!(root.join(date).join(f).is_file(), "{date}/{f}");
        }
        assert_eq!(
            png(&root.join(format!("{date}/{drive}/image_02/data/0000000005.png"))).color(),
            ColorType::Rgb8
        );
    }
    for (file, n) in [
        ("splits/eigen_zhou/train_files.txt", 4),
        ("splits/eigen_zhou/val_files.txt", 4),
        ("splits/eigen/test_files.txt", 6),
    ] {
        let text = std::fs::read_to_string(root.join(file)).unwrap();
        assert_eq!(text.lines().count(), n, "{file}");
        for line in text.lines() {
            let f: Vec<&str> = line.split(' ').collect();
            assert_eq!((f.len(), f[2]), (3, "l"), "{line}");
            let img = root.join(format!(
                "{}/image_02/data/{:010}.png",
                f[0],
                f[1].parse::<u32>().unwrap()
            ));
            assert!(img.is_file(), "{line}");
        }
    }
    // monodepth2 generate_depth_map: P_rect_02 · R_rect_00 · velo2cam, round − 1, both depths
    for (date, drive) in drives {
        let cc = calib(&root.join(format!("{date}/calib_cam_to_cam.txt")));
        let vc = calib(&root.join(format!("{date}/calib_velo_to_cam.txt")));
        assert_eq!(cc["S_rect_02"], vec![320.0, 96.0]);
        let (r, t, rr) = (&vc["R"], &vc["T"], &cc["R_rect_00"]);
        let velo2cam = m4(&[
            r[0], r[1], r[2], t[0], r[3], r[4], r[5], t[1], r[6], r[7], r[8], t[2],
        ]);
        let v2r = mul(&rot4(rr), &velo2cam);
        for f in [0, 5] {
            let scan = root.join(format!("{date}/{drive}/velodyne_points/data/{f:010}.bin"));
            let exact = root.join(format!(
                "synthetic_exact_depth/{date}/{drive}/image_02/{f:010}.png"
            ));
            for vel_depth in [false, true] {
                let (hits, behind) =
                    check_scan(&scan, &exact, &v2r, &cc["P_rect_02"], true, vel_depth);
                assert!(
                    hits > 96 * 320 / 20 && behind > 100,
                    "{hits} in view, {behind} behind"
                );
            }
        }
    }
}

fn files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_same_bytes_whatever_the_threads() {
    let dir = common::tmpdir("gen-determinism");
    for ds in ["kitti360", "cityscapes-dvps", "kitti-raw", "cityscapes"] {
        let a = fixture(ds);
        let b = dir.join(ds);
        gen(ds, &b, &[fixture_args(ds), &["--threads", "3"]].concat());
        let fa = files(&a);
        assert_eq!(fa, files(&b));
        for f in &fa {
            assert!(
                std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
                "{ds}: {} differs",
                f.display()
            );
        }
    }
    // another seed, another scene
    let c = dir.join("seed6");
    let args: Vec<&str> = fixture_args("kitti-raw")
        .iter()
        .map(|&a| if a == "3" { "6" } else { a })
        .collect();
    gen("kitti-raw", &c, &args);
    let img = "2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000000.png";
    assert!(
        std::fs::read(fixture("kitti-raw").join(img)).unwrap()
            != std::fs::read(c.join(img)).unwrap(),
        "seed ignored"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_arguments_exit_2_with_an_error_naming_them() {
    let dir = common::tmpdir("gen-errors");
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let out = dir.join("out");
    let nonempty = dir.join("nonempty");
    std::fs::create_dir_all(&nonempty).unwrap();
    std::fs::write(nonempty.join("keep.txt"), "keep").unwrap();
    let o = |s: &Path| s.to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["cityscape".into(), "--out".into(), o(&out)], "dataset"),
        (
            vec![
                "cityscapes".into(),
                "--frames".into(),
                "19".into(),
                "--out".into(),
                o(&out),
            ],
            "--frames",
        ),
        (
            vec![
                "kitti360".into(),
                "--out".into(),
                o(&out),
                "--width".into(),
                "0".into(),
            ],
            "--width",
        ),
        (
            vec![
                "kitti-raw".into(),
                "--out".into(),
                o(&out),
                "--frames".into(),
                "0".into(),
            ],
            "--frames",
        ),
        (
            vec![
                "kitti360".into(),
                "--out".into(),
                o(&file.join("sub")),
                "--frames".into(),
                "1".into(),
            ],
            "--out",
        ),
        (
            vec![
                "kitti360".into(),
                "--out".into(),
                o(&nonempty),
                "--frames".into(),
                "1".into(),
            ],
            "--out",
        ),
    ];
    for (args, needle) in cases {
        let mut full = vec!["gen-data".to_string()];
        full.extend(args);
        let r = common::pdcast(&full.iter().map(String::as_str).collect::<Vec<_>>());
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{full:?}: {err}");
        assert!(
            err.starts_with("error:") && err.contains(needle),
            "{full:?}: {err}"
        );
    }
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_to_string(nonempty.join("keep.txt")).unwrap(),
        "keep"
    );
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        2,
        "leftover temporary trees"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cityscapes_layout_labels_and_cameras() {
    let root = fixture("cityscapes");
    let files = files(&root);
    // two snippets (frankfurt train, lindau val), 30 frames each, one annotated frame (19)
    for (split, city) in [("train", "frankfurt"), ("val", "lindau")] {
        let seq = |f: usize| {
            PathBuf::from(format!(
                "leftImg8bit_sequence/{split}/{city}/{city}_000000_{f:06}_leftImg8bit.png"
            ))
        };
        assert!((0..30).all(|f| files.contains(&seq(f))), "{split}");
        assert!(!files.contains(&seq(30)));
        let a = format!("{city}_000000_000019");
        let ids = png(&root.join(format!("gtFine/{split}/{city}/{a}_gtFine_labelIds.png")));
        assert_eq!(ids.color(), ColorType::L8);
        let ids = ids.into_luma8().into_raw();
        let (_, inst) =
            png16(&root.join(format!("gtFine/{split}/{city}/{a}_gtFine_instanceIds.png")));
        let mut things = 0;
        for (&id, &v) in ids.iter().zip(&inst) {
            // things id·1000 + k (k from 0), every other pixel its plain id
            if id == 24 || id == 26 {
                assert_eq!(v / 1000, id as u16);
                things += 1;
            } else {
                assert_eq!(v, id as u16);
            }
        }
        assert!(things > 0, "{split}: no thing pixel");
        let (_, disp) = png16(&root.join(format!("disparity/{split}/{city}/{a}_disparity.png")));
        let (_, exact) = png16(&root.join(format!(
            "synthetic_exact_depth/{split}/{city}/{a}_depth.png"
        )));
        assert!(disp.iter().zip(&exact).all(|(&d, &e)| (d == 0) == (e == 0)));
        let cam: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(root.join(format!("camera/{split}/{city}/{a}_camera.json")))
                .unwrap(),
        )
        .unwrap();
        assert!(cam["intrinsic"]["fx"].as_f64().unwrap() > 2000.0);
        assert_eq!(cam["extrinsic"]["baseline"].as_f64(), Some(0.209313));
    }
    let u0 = |split: &str, city: &str| {
        let p = root.join(format!(
            "camera/{split}/{city}/{city}_000000_000019_camera.json"
        ));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        v["intrinsic"]["u0"].as_f64().unwrap()
    };
    assert_ne!(
        u0("train", "frankfurt"),
        u0("val", "lindau"),
        "cameras differ per city"
    );
}
