//! Tiny dataset trees in the published layouts (KITTI-360, Cityscapes-DVPS, KITTI raw), written
//! by hand so that every value the readers produce is known exactly.
#![allow(dead_code)] // each test binary uses a different part of this module

use image::{ImageBuffer, Luma, Rgb};
use std::path::{Path, PathBuf};

pub const SEQ: &str = "2013_05_28_drive_0000_sync";
/// native KITTI-360 fixture size (H, W) and intrinsics
pub const H: usize = 48;
pub const W: usize = 64;
pub const FX: f64 = 40.0;
pub const CX: f64 = 31.5;
pub const CY: f64 = 23.5;
pub const FRAMES: i64 = 12;

pub fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pdcast_data_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn mkdirs(p: &Path) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
}

pub fn save_rgb(p: &Path, w: usize, h: usize, f: impl Fn(usize, usize) -> [u8; 3]) {
    mkdirs(p);
    ImageBuffer::<Rgb<u8>, _>::from_fn(w as u32, h as u32, |x, y| Rgb(f(x as usize, y as usize)))
        .save(p)
        .unwrap();
}

pub fn save_gray8(p: &Path, w: usize, h: usize, f: impl Fn(usize, usize) -> u8) {
    mkdirs(p);
    ImageBuffer::<Luma<u8>, _>::from_fn(w as u32, h as u32, |x, y| {
        Luma([f(x as usize, y as usize)])
    })
    .save(p)
    .unwrap();
}

pub fn save_gray16(p: &Path, w: usize, h: usize, f: impl Fn(usize, usize) -> u16) {
    mkdirs(p);
    ImageBuffer::<Luma<u16>, _>::from_fn(w as u32, h as u32, |x, y| {
        Luma([f(x as usize, y as usize)])
    })
    .save(p)
    .unwrap();
}

pub fn write(p: &Path, text: &str) {
    mkdirs(p);
    std::fs::write(p, text).unwrap();
}

fn write_bin(p: &Path, pts: &[[f32; 4]]) {
    mkdirs(p);
    std::fs::write(
        p,
        pts.iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
}

/// Car block of frame f: rows 20..30, columns 4+2f .. 4+2f+11 (moves right 2 px per frame).
pub fn car_cols(f: i64) -> std::ops::Range<usize> {
    let x0 = 4 + 2 * f as usize;
    x0..x0 + 11
}

/// KITTI-360 label id at (x, y) of frame f: sky 23 on top, road 7 below, a car 26 (instance 1),
/// a person 24 (instance 3), a crowd car strip, and an unlabelled (id 0) corner.
pub fn k360_semantic(f: i64, x: usize, y: usize) -> u8 {
    if car_cols(f).contains(&x) && (20..30).contains(&y) {
        26
    } else if (50..53).contains(&x) && (30..36).contains(&y) {
        24
    } else if (40..46).contains(&x) && y == 40 {
        26
    } else if x < 2 && y < 2 {
        0
    } else if y < 16 {
        23
    } else {
        7
    }
}

pub fn k360_instance(f: i64, x: usize, y: usize) -> u16 {
    match k360_semantic(f, x, y) {
        26 if y != 40 => 26_001,
        24 => 24_003,
        s => s as u16,
    }
}

/// camera → velodyne of the fixture: x_v = z_c + 0.8, y_v = −x_c + 0.3, z_v = −y_c − 0.2.
pub const CAM_TO_VELO: [f64; 12] = [
    0.0, 0.0, 1.0, 0.8, -1.0, 0.0, 0.0, 0.3, 0.0, -1.0, 0.0, -0.2,
];

/// LiDAR pixels (u, v) and depths of frame f: a point exactly at each pixel centre.
pub fn lidar_pixels(f: i64) -> Vec<(usize, usize, f64)> {
    let mut v = Vec::new();
    for (k, u) in (3..W).step_by(7).enumerate() {
        for r in (18..H).step_by(5) {
            v.push((
                u,
                r,
                2.0 + k as f64 * 0.5 + r as f64 * 0.1 + f as f64 * 0.01,
            ));
        }
    }
    // a point beyond the 80 m cap and a second, farther point on the first pixel
    v.push((10, 10, 95.0));
    v.push((3, 18, 50.0));
    v
}

pub fn cam_to_velo_point(x: f64, y: f64, z: f64) -> [f32; 4] {
    let m = CAM_TO_VELO;
    let row = |r: usize| (m[r * 4] * x + m[r * 4 + 1] * y + m[r * 4 + 2] * z + m[r * 4 + 3]) as f32;
    [row(0), row(1), row(2), 0.5]
}

pub fn kitti360_image_path(root: &Path, f: i64) -> PathBuf {
    root.join(format!("data_2d_raw/{SEQ}/image_00/data_rect/{f:010}.png"))
}

pub fn kitti360_semantic_path(root: &Path, f: i64) -> PathBuf {
    root.join(format!(
        "data_2d_semantics/train/{SEQ}/image_00/semantic/{f:010}.png"
    ))
}

pub fn kitti360_instance_path(root: &Path, f: i64) -> PathBuf {
    root.join(format!(
        "data_2d_semantics/train/{SEQ}/image_00/instance/{f:010}.png"
    ))
}

pub fn kitti360_scan_path(root: &Path, f: i64) -> PathBuf {
    root.join(format!(
        "data_3d_raw/{SEQ}/velodyne_points/data/{f:010}.bin"
    ))
}

/// A KITTI-360 tree: frames 0..12, all labelled; train split = frames 0..10, val = 0..12.
pub fn kitti360(root: &Path) {
    write(
        &root.join("calibration/perspective.txt"),
        &format!("P_rect_00: {FX} 0 {CX} 0 0 {FX} {CY} 0 0 0 1 0\nR_rect_00: 1 0 0 0 1 0 0 0 1\nS_rect_00: {W} {H}\n"),
    );
    let c2v: Vec<String> = CAM_TO_VELO.iter().map(|v| v.to_string()).collect();
    write(
        &root.join("calibration/calib_cam_to_velo.txt"),
        &(c2v.join(" ") + "\n"),
    );
    write(
        &root.join("calibration/calib_cam_to_pose.txt"),
        "image_00: 1 0 0 0 0 1 0 0 0 0 1 0\n",
    );
    let mut poses = String::new();
    for f in 0..FRAMES {
        save_rgb(&kitti360_image_path(root, f), W, H, |x, y| {
            [(x * 4) as u8, (y * 5) as u8, (f * 20) as u8]
        });
        save_gray8(&kitti360_semantic_path(root, f), W, H, |x, y| {
            k360_semantic(f, x, y)
        });
        save_gray16(&kitti360_instance_path(root, f), W, H, |x, y| {
            k360_instance(f, x, y)
        });
        let pts: Vec<[f32; 4]> = lidar_pixels(f)
            .into_iter()
            .map(|(u, v, z)| {
                cam_to_velo_point((u as f64 - CX) * z / FX, (v as f64 - CY) * z / FX, z)
            })
            .collect();
        write_bin(&kitti360_scan_path(root, f), &pts);
        poses.push_str(&format!("{f} 1 0 0 0 0 1 0 0 0 0 1 {}\n", f as f64 * 0.5));
    }
    write(&root.join(format!("data_poses/{SEQ}/poses.txt")), &poses);
    for (split, n) in [("train", 10), ("val", FRAMES)] {
        let lines: Vec<String> = (0..n)
            .map(|f| {
                format!(
                    "data_2d_raw/{SEQ}/image_00/data_rect/{f:010}.png \
                     data_2d_semantics/train/{SEQ}/image_00/semantic/{f:010}.png"
                )
            })
            .collect();
        let list = root.join(format!(
            "data_2d_semantics/train/2013_05_28_drive_{split}_frames.txt"
        ));
        write(&list, &(lines.join("\n") + "\n"));
    }
}

/// Cityscapes-DVPS fixture size.
pub const DH: usize = 32;
pub const DW: usize = 64;

/// cityscapes19 panoptic value at (x, y) of frame f: car instance 0 (13000) moving, car
/// instance 1 (13001), void 32000 on the top rows, road 0 elsewhere.
pub fn dvps_panoptic(f: i64, x: usize, y: usize) -> u16 {
    let x0 = 2 + 3 * f as usize;
    if y < 4 {
        32_000
    } else if (x0..x0 + 8).contains(&x) && (10..20).contains(&y) {
        13_000
    } else if (40..48).contains(&x) && (20..28).contains(&y) {
        13_001
    } else {
        0
    }
}

pub fn dvps_stem(s: u64, f: i64) -> String {
    format!("{s:06}_{f:06}_munster_{:06}_{:06}", 100 + s, 4 + 5 * f)
}

/// Two 6-frame sequences in `video_sequence/train`.
pub fn cityscapes_dvps(root: &Path) {
    let dir = root.join("video_sequence/train");
    for s in 0..2u64 {
        for f in 0..6i64 {
            let stem = dvps_stem(s, f);
            let blue = (f * 30 + s as i64 * 5) as u8;
            save_rgb(
                &dir.join(format!("{stem}_leftImg8bit.png")),
                DW,
                DH,
                |x, y| [(x * 3) as u8, (y * 7) as u8, blue],
            );
            save_gray16(
                &dir.join(format!("{stem}_gtFine_instanceTrainIds.png")),
                DW,
                DH,
                |x, y| dvps_panoptic(f, x, y),
            );
            let depth = |x: usize, y: usize| {
                if y < 4 {
                    0
                } else if (x, y) == (DW - 1, DH - 1) {
                    200 * 256 // beyond 80 m: ViP-DeepLab keeps every depth > 0
                } else {
                    (256 * (10 + x) + y) as u16
                }
            };
            save_gray16(&dir.join(format!("{stem}_depth.png")), DW, DH, depth);
        }
    }
}

pub const DRIVE: &str = "2011_09_26/2011_09_26_drive_0001_sync";
pub const KH: usize = 32;
pub const KW: usize = 48;

/// velodyne → camera of the KITTI raw fixture (R rows, T): camera x = −y_v, y = −z_v, z = x_v.
pub const VELO_TO_CAM_R: [f64; 9] = [0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0];
pub const VELO_TO_CAM_T: [f64; 3] = [0.1, -0.2, 0.3];
pub const KFX: f64 = 30.0;
pub const KCX: f64 = 23.0;
pub const KCY: f64 = 15.0;

/// Velodyne points of KITTI raw frame f (the last one lies behind the car).
pub fn kitti_raw_points(f: i64) -> Vec<[f32; 4]> {
    let mut pts: Vec<[f32; 4]> = (0..20)
        .map(|i| {
            [
                5.0 + i as f32 + f as f32 * 0.1,
                1.0 - i as f32 * 0.1,
                -0.5 + i as f32 * 0.05,
                0.3,
            ]
        })
        .collect();
    pts.push([-3.0, 0.0, 0.0, 0.1]);
    pts
}

/// A KITTI raw drive with 10 frames, calibration and the eigen_zhou train list (frames 3..6).
pub fn kitti_raw(root: &Path) {
    let j = |v: &[f64]| {
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    };
    write(
        &root.join("2011_09_26/calib_cam_to_cam.txt"),
        &format!(
            "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: {KW} {KH}\nR_rect_00: 1 0 0 0 1 0 0 0 1\n\
             P_rect_02: {KFX} 0 {KCX} 4.5 0 {KFX} {KCY} 0.2 0 0 1 0.003\n"
        ),
    );
    let v2c = format!(
        "calib_time: x\nR: {}\nT: {}\n",
        j(&VELO_TO_CAM_R),
        j(&VELO_TO_CAM_T)
    );
    write(&root.join("2011_09_26/calib_velo_to_cam.txt"), &v2c);
    for f in 0..10i64 {
        let img = root.join(format!("{DRIVE}/image_02/data/{f:010}.png"));
        save_rgb(&img, KW, KH, |x, y| {
            [(x * 5) as u8, (y * 7) as u8, (f * 25) as u8]
        });
        write_bin(
            &root.join(format!("{DRIVE}/velodyne_points/data/{f:010}.bin")),
            &kitti_raw_points(f),
        );
    }
    let lines: Vec<String> = (3..7).map(|f| format!("{DRIVE} {f} l")).collect();
    write(
        &root.join("splits/eigen_zhou/train_files.txt"),
        &(lines.join("\n") + "\n"),
    );
}

/// A `data:`-only run config for the binary.
pub fn write_config(path: &Path, data_yaml: &str) {
    write(
        path,
        &format!(
            "data:\n{}",
            data_yaml
                .lines()
                .map(|l| format!("  {l}\n"))
                .collect::<String>()
        ),
    );
}
