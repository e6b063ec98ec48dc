//! The exact geometry of a synthetic KITTI-360 tree as pdcast's batch pipeline (training role,
//! with and without crops / zoom / flips / jitter) hands it to the photometric loss: each
//! horizon target's depth from the generator's `synthetic_exact_depth/` sidecar (cut, zoomed and
//! flipped as the sample was) and T_{target→source} = inv(C_s)·C_t from the batch's
//! `cam_to_world`, checked independently of pdcast's loss code (plain f64 loops here and in
//! `photometric/mod.rs`):
//! - the calibration: `S_rect_00` is the rendered size, the manifest's camera equals
//!   `P_rect_00`, which is the real KITTI-360 camera scaled to it;
//! - the intrinsics (per sample, and the batch's `intrinsics` / K / inv_K) equal `P_rect_00`
//!   after the sample's resize / crop / zoom / flip;
//! - `cam_to_world` equals the tree's `data_poses/<seq>/cam0_to_world.txt` (·diag(−1,1,1,1) when
//!   flipped), and each horizon's sources are its t+Δ−1 and t+Δ+1;
//! - the reconstructed exact depth equals the batch's LiDAR depth at every LiDAR pixel (so the
//!   crop / zoom / flip of the sidecar is the one the pipeline applied);
//! - geometric consistency: target pixels lifted with exact depth and moved with the exact pose
//!   land on source pixels whose exact depth equals the moved point's z;
//! - `BackprojectDepth` → `Project3D` gives the sampling grid computed here, and `warp` equals a
//!   plain bilinear (border, align_corners) resampling.
//!
//! The photometric consequences are in `photometric_wrong_geometry` (exact vs wrong poses / K)
//! and `photometric_training_path` (`ForecastTask`'s loss). Trees: rendered at 64×192; rendered
//! at 256×768 and resized to 64×192 by the reader (antialiased); 192×704 with
//! `PDCAST_PHOTO_FULL=1`.
//! Run: `make test-one T=photometric_geometry F=--nocapture` (about 7 s on 2 cores;
//! 3 s more with `PDCAST_PHOTO_FULL=1`).
// index loops over (sample, source, row, column) read more plainly than iterator chains here
#![allow(clippy::needless_range_loop)]
mod common;
mod photometric;

use pdcast::data::calib::Kitti360Calib;
use pdcast::loss::photometric::{warp, BackprojectDepth, Project3D};
use pdcast::model::depth_decoder::disp_to_depth;
use photometric::*;
use std::collections::BTreeMap;
use std::path::Path;
use tch::Device;

/// What one case counted, and the largest differences it measured.
#[derive(Default)]
struct Counts {
    samples: usize,
    flipped: usize,
    cropped: usize,
    jittered: usize,
    /// LiDAR pixels whose depth equals the cut exact depth, of all LiDAR pixels
    lidar_close: usize,
    lidar_all: usize,
    /// pdcast's grid vs plain f64 (pixels), pdcast's warp vs plain bilinear
    grid_err: f64,
    warp_err: f64,
    geo: Geo,
}

/// `S_rect_00`, the manifest's camera and `P_rect_00`; returns the native intrinsics
/// [fx, fy, cx, cy].
fn check_calibration(case: &Case) -> [f64; 4] {
    let calib = Kitti360Calib::load(&case.root.join("calibration")).unwrap();
    let native_k = calib.intrinsics();
    assert_eq!(
        calib.size,
        Some(case.native),
        "S_rect_00 is the rendered size"
    );
    let manifest = manifest(case.root);
    let cam = &manifest["sequences"][0]["camera"];
    let man_k = ["fx", "fy", "cx", "cy"].map(|c| cam[c].as_f64().unwrap());
    for i in 0..4 {
        assert!(
            (man_k[i] - native_k[i]).abs() < 1e-5,
            "manifest {man_k:?} vs calib {native_k:?}"
        );
    }
    let (nh, nw) = case.native;
    let expect_k = [
        552.554261 * nw as f64 / 1408.0,
        552.554261 * nh as f64 / 376.0,
        682.049453 * nw as f64 / 1408.0,
        238.769549 * nh as f64 / 376.0,
    ];
    for i in 0..4 {
        assert!(
            (expect_k[i] - native_k[i]).abs() < 1e-4 * expect_k[i].abs().max(1.0),
            "P_rect_00 {native_k:?} is not the real camera scaled: {expect_k:?}"
        );
    }
    native_k
}

fn manifest(root: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(root.join("synthetic_manifest.json")).unwrap())
        .unwrap()
}

/// The poses as written by the generator (rectified cam0 → world), by (sequence, frame).
fn written_poses(root: &Path) -> BTreeMap<(String, i64), M4> {
    let mut c2w_file = BTreeMap::new();
    for seq in manifest(root)["sequences"].as_array().unwrap() {
        let name = seq["name"].as_str().unwrap().to_string();
        let text =
            std::fs::read_to_string(root.join(format!("data_poses/{name}/cam0_to_world.txt")))
                .unwrap();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            c2w_file.insert((name.clone(), v[0] as i64), m4(&v[1..17]));
        }
    }
    c2w_file
}

/// Sample `j`'s intrinsics (and the batch's `intrinsics`, K and inv_K) are P_rect_00 after the
/// sample's resize / crop / zoom / flip, computed here.
fn check_intrinsics(case: &Case, step: &Step, j: usize, native_k: [f64; 4]) {
    let (s, (fh, fw), (nh, nw)) = (&step.samples[j], case.feed, case.native);
    // reader: resize native -> feed with the pixel-centre rule f' = f·s, c' = (c + ½)·s − ½
    let (rx, ry) = (fw as f64 / nw as f64, fh as f64 / nh as f64);
    let fk = [
        native_k[0] * rx,
        native_k[1] * ry,
        (native_k[2] + 0.5) * rx - 0.5,
        (native_k[3] + 0.5) * ry - 0.5,
    ];
    let mut e = [
        fk[0],
        fk[1],
        fk[2] - s.crop.x0 as f64,
        fk[3] - s.crop.y0 as f64,
    ];
    if case.zoomed(s) {
        let (sx, sy) = (fw as f64 / s.crop.w as f64, fh as f64 / s.crop.h as f64);
        e = [
            e[0] * sx,
            e[1] * sy,
            (e[2] + 0.5) * sx - 0.5,
            (e[3] + 0.5) * sy - 0.5,
        ];
    }
    if s.flipped {
        e[2] = (step.w - 1) as f64 - e[2];
    }
    let kv = to_vec(&step.batch.intrinsics);
    for i in 0..4 {
        assert!(
            (e[i] - s.intrinsics[i]).abs() < 1e-6,
            "{}: intrinsics {:?} vs expected {e:?}",
            s.name,
            s.intrinsics
        );
        assert!((kv[j * 4 + i] as f64 - e[i]).abs() < 1e-3);
    }
    let kb = &to_vec(&step.batch.k)[j * 16..j * 16 + 16];
    let ib = &to_vec(&step.batch.inv_k)[j * 16..j * 16 + 16];
    assert!((kb[0] as f64 - e[0]).abs() < 1e-3 && (kb[2] as f64 - e[2]).abs() < 1e-3);
    assert!((kb[5] as f64 - e[1]).abs() < 1e-3 && (kb[6] as f64 - e[3]).abs() < 1e-3);
    assert!((ib[0] as f64 * e[0] - 1.0).abs() < 1e-5 && (ib[2] as f64 + e[2] / e[0]).abs() < 1e-4);
}

/// Sample `j`'s `cam_to_world` (and the batch's) is the written rectified cam0 → world of each
/// of its frames, mirrored when the sample is flipped.
fn check_cam_to_world(step: &Step, j: usize, c2w_file: &BTreeMap<(String, i64), M4>) {
    let s = &step.samples[j];
    let c2w_b = to_vec(
        step.batch
            .cam_to_world
            .as_ref()
            .expect("cam_to_world in the batch"),
    );
    let (seq, anchor) = seq_anchor(&s.name);
    for fi in 0..step.f {
        let frame = anchor + step.batch.frame_offsets[fi];
        let mut want = c2w_file[&(seq.clone(), frame)];
        if s.flipped {
            want = mul(&want, &MIRROR);
        }
        let got = c2w(s, fi);
        let gb = &c2w_b[(j * step.f + fi) * 16..(j * step.f + fi + 1) * 16];
        for r in 0..4 {
            for c in 0..4 {
                assert!(
                    (got[r][c] - want[r][c]).abs() < 1e-6,
                    "{}: cam_to_world of frame {frame}",
                    s.name
                );
                assert!(
                    (gb[r * 4 + c] as f64 - want[r][c]).abs() < 1e-3 * want[r][c].abs().max(1.0)
                );
            }
        }
    }
}

/// The pipeline's LiDAR depth of each sample's target equals the cut exact depth wherever there
/// is a return (at the rendered size; most returns after a downscale).
fn check_lidar(case: &Case, step: &Step, hz: &Horizon, n: &mut Counts) {
    for (s, d) in step.samples.iter().zip(&hz.depth) {
        let lidar = &s.targets[hz.k].depth;
        for (l, e) in lidar.iter().zip(d) {
            if *l > 0.0 {
                n.lidar_all += 1;
                let close = (l - e).abs() <= 0.5 / 256.0 + 1e-4 * l;
                // at the rendered size every return is the pixel's exact depth; after a
                // downscale the nearest LiDAR return of a block wins, not its centre
                // pixel, so only most agree
                assert!(
                    close || case.native != case.feed,
                    "{}: LiDAR {l} vs exact {e} (crop/flip of the sidecar)",
                    s.name
                );
                n.lidar_close += close as usize;
            }
        }
    }
}

/// pdcast's sampling grid and warped image with exact depth + pose vs the plain f64 projection
/// and bilinear sampling (every third pixel); the largest differences go to `n`.
fn check_grid_and_warp(step: &Step, hz: &Horizon, n: &mut Counts) {
    let (batch, (b, h, w)) = (&step.batch, (step.b, step.h, step.w));
    let (_, depth) = disp_to_depth(&hz.disp, MIN_DEPTH, MAX_DEPTH);
    let cam = BackprojectDepth::new(h as i64, w as i64, Device::Cpu).forward(&depth, &batch.inv_k);
    let sources = batch.source_images(hz.k).unbind(1);
    for (si, src) in sources.iter().enumerate() {
        let grid =
            Project3D::new(h as i64, w as i64).forward(&cam, &batch.k, &mats_tensor(&hz.exact[si]));
        let warped = to_vec(&warp(src, &grid, true));
        let g = to_vec(&grid);
        let srcv = to_vec(src);
        for j in 0..b {
            let kj = step.samples[j].intrinsics;
            let t = &hz.exact[si][j];
            for y in (0..h).step_by(3) {
                for x in (0..w).step_by(3) {
                    let dd = disp_depth(hz.disp_v[(j * h + y) * w + x] as f64);
                    let p = [
                        dd * (x as f64 - kj[2]) / kj[0],
                        dd * (y as f64 - kj[3]) / kj[1],
                        dd,
                    ];
                    let q = apply(t, p);
                    let (u, v) = (
                        kj[0] * q[0] / (q[2] + 1e-7) + kj[2],
                        kj[1] * q[1] / (q[2] + 1e-7) + kj[3],
                    );
                    let gi = ((j * h + y) * w + x) * 2;
                    let (gu, gv) = (
                        (g[gi] as f64 / 2.0 + 0.5) * (w - 1) as f64,
                        (g[gi + 1] as f64 / 2.0 + 0.5) * (h - 1) as f64,
                    );
                    if q[2] > 0.1 && u.abs() < 4.0 * w as f64 && v.abs() < 4.0 * h as f64 {
                        n.grid_err = n.grid_err.max((gu - u).abs().max((gv - v).abs()));
                        let img = &srcv[j * 3 * h * w..(j + 1) * 3 * h * w];
                        for c in 0..3 {
                            let mine = bilinear(img, h, w, c, u, v);
                            let theirs = warped[((j * 3 + c) * h + y) * w + x] as f64;
                            n.warp_err = n.warp_err.max((mine - theirs).abs());
                        }
                    }
                }
            }
        }
    }
}

/// Every check of one tree read with one augmentation variant.
fn geometry_case(case: &Case) {
    let native_k = check_calibration(case);
    let c2w_file = written_poses(case.root);
    let mut n = Counts::default();
    case.for_each_batch(|step| {
        for (j, s) in step.samples.iter().enumerate() {
            n.samples += 1;
            n.flipped += s.flipped as usize;
            n.jittered += s.jitter.is_some() as usize;
            n.cropped += !case.is_full(s) as usize;
            check_intrinsics(case, step, j, native_k);
            check_cam_to_world(step, j, &c2w_file);
        }
        for (k, tg) in step.batch.targets.iter().enumerate() {
            let hz = case.horizon(step, k);
            // which frames are sources: t+Δ−1 and t+Δ+1
            assert_eq!(hz.to, tg.horizon);
            assert_eq!(hz.so, vec![hz.to - 1, hz.to + 1], "sources of t+{}", hz.to);
            check_lidar(case, step, &hz, &mut n);
            check_grid_and_warp(step, &hz, &mut n);
            geo_horizon(step, &hz, &hz.exact, &mut n.geo);
        }
    });
    println!(
        "\n=== {} ===\n{} samples ({} flipped, {} cropped, {} jittered); LiDAR pixels matching the cut exact depth: {} of {}; pdcast grid vs plain f64: max {:.2e} px; warp vs plain bilinear: max {:.2e}",
        case.title(),
        n.samples,
        n.flipped,
        n.cropped,
        n.jittered,
        n.lidar_close,
        n.lidar_all,
        n.grid_err,
        n.warp_err
    );
    n.geo.print("exact depth + exact pose");
    assert!(
        n.lidar_close > 100,
        "too few LiDAR pixels to check the cut of the sidecar"
    );
    // after a downscale the LiDAR map keeps the nearest return of each block: no exact check
    assert!(case.native != case.feed || n.lidar_close == n.lidar_all);
    assert!(
        n.grid_err < 0.05,
        "pdcast's grid is {} px from the plain projection",
        n.grid_err
    );
    assert!(
        n.warp_err < 1e-3,
        "pdcast's warp is {} from plain bilinear sampling",
        n.warp_err
    );
    // verified geometry: lifting with exact depth and moving with the exact pose lands on the
    // same surface in the source for most non-sky pixels
    assert!(
        n.geo.consistent_share() > 0.85,
        "{}: exact geometry is consistent for only {:.1} % of the pixels in view",
        case.aug.name,
        100.0 * n.geo.consistent_share()
    );
}

fn geometry(spec: &'static TreeSpec) {
    let tree = spec.generate();
    for case in tree.cases() {
        geometry_case(&case);
    }
    tree.remove();
}

#[test]
fn exact_geometry_64x192() {
    geometry(&RENDERED_64X192);
}

/// Rendered at 4× and resized to 64×192 by the reader: the intrinsics through the pixel-centre
/// rule, the LiDAR map keeping the nearest return of each block.
#[test]
fn exact_geometry_64x192_from_4x_render() {
    geometry(&FROM_4X_256X768);
}

#[test]
fn exact_geometry_192x704() {
    if full_requested() {
        geometry(&FULL_192X704);
    }
}
