//! KITTI raw layout with Eigen-style split files (nianticlabs/monodepth2 @ b676244
//! `datasets/kitti_dataset.py`, `kitti_utils.py`, `splits/`):
//!
//! ```text
//! <date>/calib_cam_to_cam.txt     KEY: values (%e); S_rect_02, R_rect_00, P_rect_00…03, …
//! <date>/calib_velo_to_cam.txt    R: 9 values, T: 3 values (Velodyne → unrectified cam0)
//! <date>/calib_imu_to_velo.txt    R, T
//! <date>/<date>_drive_<NNNN>_sync/image_02/data/<frame:010>.png        8-bit RGB (left colour)
//! <date>/<date>_drive_<NNNN>_sync/image_02/timestamps.txt
//! <date>/<date>_drive_<NNNN>_sync/velodyne_points/data/<frame:010>.bin float32 x, y, z, refl.
//! <date>/<date>_drive_<NNNN>_sync/velodyne_points/timestamps.txt
//! splits/eigen_zhou/{train,val}_files.txt       "<date>/<drive> <frame> l" (monodepth2 names)
//! splits/eigen/test_files.txt
//! ```
//! Drives alternate between two dates with different calibrations. The calibration is built so
//! that both monodepth2 depths agree with the exact depth: the third row of
//! R_rect_00·[R|T] is (1, 0, 0, 0) (rectified z = Velodyne x, so `vel_depth` and the projected z
//! coincide) and P_rect_02 = [fx 0 cx fx·b; 0 fy cy 0; 0 0 1 0]. Image pixel index i is rendered
//! at projected coordinate i + 1, matching monodepth2's `round(u) − 1`.
use super::generate::{self, GenRequest, SeqSpec};
use super::math::{fmt_e_list, Affine, M3};
use super::output::{self, camera_of, Manifest, ManifestSequence, EXACT_DEPTH, POSES};
use super::render::Camera;
use anyhow::Result;
use std::path::Path;

/// A recording date: name, native (w, h), P_rect_02 fx, cx, cy at the native size, and the
/// z / y / x angles (rad) of its R_rect_00.
type DateCalib = (&'static str, (f64, f64), [f64; 3], [f64; 3]);

const DATES: [DateCalib; 2] = [
    (
        "2011_09_26",
        (1242.0, 375.0),
        [721.5377, 609.5593, 172.854],
        [0.0098, -0.0074, 0.0043],
    ),
    (
        "2011_09_28",
        (1224.0, 370.0),
        [707.0493, 604.0814, 180.5066],
        [0.0061, -0.0032, 0.0071],
    ),
];
/// Camera-2 offset from camera 0 along rectified x (m): P_rect_02[0,3] = fx·B2.
const B2: f64 = 0.06;
/// Velodyne height above the ground (m).
const VELO_HEIGHT: f64 = 1.73;
/// Split files, where monodepth2 keeps them (relative to the root): train, val, test.
pub const SPLIT_FILES: [(&str, &str); 3] = [
    ("train", "splits/eigen_zhou/train_files.txt"),
    ("val", "splits/eigen_zhou/val_files.txt"),
    ("test", "splits/eigen/test_files.txt"),
];

/// (date index, drive folder name) of sequence `i` of `n`.
pub fn drive(i: usize, n: usize) -> (usize, String) {
    let d = if n == 1 { 0 } else { i % 2 };
    let num = if n == 1 { 1 } else { i / 2 + 1 };
    (d, format!("{}_drive_{num:04}_sync", DATES[d].0))
}

/// The written calibration of one date and the parsed-back values the generator uses.
struct Calib {
    cam_to_cam: String,
    velo_to_cam: String,
    imu_to_velo: String,
    /// fx, fy, cx, cy of P_rect_02 as written
    k: [f64; 4],
    /// camera 2 → Velodyne
    cam2_to_velo: Affine,
}

fn calibration(d: usize, w: usize, h: usize) -> Calib {
    let (_, (nw, nh), [f, cxn, cyn], [a, b, c]) = DATES[d];
    let (fx, fy, cx, cy) = (
        f * w as f64 / nw,
        f * h as f64 / nh,
        cxn * w as f64 / nw,
        cyn * h as f64 / nh,
    );
    let r_rect = M3::rot_z(a).mul(&M3::rot_y(b)).mul(&M3::rot_x(c));
    let mut txt = String::from("calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n");
    let offsets = [0.0, -0.537, B2, -0.473];
    let (mut k, mut p02, mut r_rect_p) = ([0.0; 4], 0.0, M3::identity());
    for (cam, &off) in offsets.iter().enumerate() {
        let rr = if cam == 0 {
            r_rect
        } else {
            M3::rot_y(0.001 * cam as f64).mul(&r_rect)
        };
        let p = [fx, 0.0, cx, fx * off, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0];
        let line = |key: &str, v: &[f64]| format!("{key}_0{cam}: {}\n", fmt_e_list(v, 9).0);
        txt += &line("S", &[w as f64, h as f64]);
        txt += &line("K", &[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]);
        txt += &line("D", &[0.0; 5]);
        txt += &line("R", &M3::identity().values());
        txt += &line("T", &[off, 0.0, 0.0]);
        txt += &line("S_rect", &[w as f64, h as f64]);
        let (rs, rv) = fmt_e_list(&rr.values(), 9);
        txt += &format!("R_rect_0{cam}: {rs}\n");
        let (ps, pv) = fmt_e_list(&p, 9);
        txt += &format!("P_rect_0{cam}: {ps}\n");
        if cam == 0 {
            r_rect_p = M3::from_rows(&rv);
        }
        if cam == 2 {
            k = [pv[0], pv[5], pv[2], pv[6]];
            p02 = pv[3];
        }
    }
    // Velodyne (x fwd, y left, z up) → rectified camera (x right, y down, z fwd), a small roll
    // about the optical axis only, so that rectified z = Velodyne x exactly
    let axes = M3([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]);
    let m = M3::rot_z(0.0015 + 0.001 * d as f64).mul(&axes);
    let r_rect_t = r_rect.transpose();
    let velo_to_cam = Affine::new(r_rect_t.mul(&m), r_rect_t.apply([-0.004, -0.076, 0.0]));
    let (rs, rv) = fmt_e_list(&velo_to_cam.r.values(), 9);
    let (ts, tv) = fmt_e_list(&velo_to_cam.t, 9);
    let velo_txt = format!("calib_time: 15-Mar-2012 11:37:16\nR: {rs}\nT: {ts}\ndelta_f: 0.000000000e+00 0.000000000e+00\ndelta_c: 0.000000000e+00 0.000000000e+00\n");
    let velo_to_rect = Affine::new(r_rect_p, [0.0; 3])
        .compose(&Affine::new(M3::from_rows(&rv), [tv[0], tv[1], tv[2]]));
    let imu = Affine::new(
        M3::rot_z(0.0008).mul(&M3::rot_x(-0.0148)),
        [-0.8087, 0.3196, -0.7997],
    );
    let imu_txt = format!(
        "calib_time: 25-May-2012 16:47:16\nR: {}\nT: {}\n",
        fmt_e_list(&imu.r.values(), 9).0,
        fmt_e_list(&imu.t, 9).0
    );
    // camera 2 → rectified camera 0: X_rect = X_cam2 − (P02[0,3]/fx, 0, 0)
    let cam2_to_rect = Affine::new(M3::identity(), [-p02 / k[0], 0.0, 0.0]);
    Calib {
        cam_to_cam: txt,
        velo_to_cam: velo_txt,
        imu_to_velo: imu_txt,
        k,
        cam2_to_velo: velo_to_rect.inverse().compose(&cam2_to_rect),
    }
}

/// Split entries: frames of `range` that have both neighbours inside it (monodepth2 training
/// lists need frame ± 1), or all of them when `all`.
fn entries(out: &mut String, drive: &str, range: std::ops::Range<usize>, all: bool) {
    let inner = !all && range.len() >= 3;
    for f in range.clone() {
        if !inner || (f > range.start && f + 1 < range.end) {
            out.push_str(&format!("{drive} {f} l\n"));
        }
    }
}

/// Writes the KITTI raw tree of `req` under `root`; returns the manifest (not yet written).
pub fn write(root: &Path, req: &GenRequest) -> Result<Manifest> {
    let (w, h, n) = (req.width, req.height, req.frames);
    let cals: Vec<Calib> = (0..DATES.len()).map(|d| calibration(d, w, h)).collect();
    let dt = req.dataset.frame_interval();
    let (mut train, mut val, mut test) = (String::new(), String::new(), String::new());
    let mut specs = Vec::new();
    let mut seqs = Vec::new();
    let mut dates_used = [false; 2];
    for i in 0..req.sequences {
        let (d, name) = drive(i, req.sequences);
        let date = DATES[d].0;
        let cal = &cals[d];
        if !dates_used[d] {
            dates_used[d] = true;
            output::mkdir(&root.join(date))?;
            output::write_text(
                &root.join(format!("{date}/calib_cam_to_cam.txt")),
                &cal.cam_to_cam,
            )?;
            output::write_text(
                &root.join(format!("{date}/calib_velo_to_cam.txt")),
                &cal.velo_to_cam,
            )?;
            output::write_text(
                &root.join(format!("{date}/calib_imu_to_velo.txt")),
                &cal.imu_to_velo,
            )?;
        }
        let base = format!("{date}/{name}");
        for sub in ["image_02/data", "velodyne_points/data"] {
            output::mkdir(&root.join(format!("{base}/{sub}")))?;
        }
        output::mkdir(&root.join(format!("{EXACT_DEPTH}/{base}/image_02")))?;
        output::mkdir(&root.join(format!("{POSES}/{date}")))?;
        let scene = generate::build_scene(req, i);
        let velo_to_cam2 = cal.cam2_to_velo.inverse();
        let (mut poses, mut stamps) = (String::new(), String::new());
        let mut cams = Vec::with_capacity(n);
        for f in 0..n {
            let (p, yaw) = scene.ego.pose(f as f64 * dt);
            let velo_to_world = Affine::new(M3::rot_z(yaw), [p[0], p[1], VELO_HEIGHT]);
            let c2w = velo_to_world.compose(&velo_to_cam2.inverse());
            poses += &generate::pose_line(f as u64, &c2w);
            let ns = (13 * 3600 + 300 * i as u64) * 1_000_000_000 + f as u64 * 100_000_000;
            stamps += &format!("{}\n", output::timestamp(&date.replace('_', "-"), ns));
            let [fx, fy, cx, cy] = cal.k;
            cams.push(Camera {
                width: w,
                height: h,
                fx,
                fy,
                cx,
                cy,
                pix_off: 1.0,
                cam_to_world: c2w,
            });
        }
        output::write_text(
            &root.join(format!("{base}/image_02/timestamps.txt")),
            &stamps,
        )?;
        output::write_text(
            &root.join(format!("{base}/velodyne_points/timestamps.txt")),
            &stamps,
        )?;
        let pose_file = format!("{POSES}/{base}.txt");
        output::write_text(&root.join(&pose_file), &poses)?;
        let split = generate::split_of(i, req.sequences);
        if req.sequences == 1 {
            let nv = generate::lone_val_frames(n);
            entries(&mut train, &base, 0..n - nv, false);
            entries(&mut val, &base, n - nv..n, false);
            entries(&mut test, &base, n - nv..n, true);
        } else if split == "train" {
            entries(&mut train, &base, 0..n, false);
        } else {
            entries(&mut val, &base, 0..n, false);
            entries(&mut test, &base, 0..n, true);
        }
        seqs.push(ManifestSequence {
            name: base.clone(),
            split: if req.sequences == 1 {
                "train+val".into()
            } else {
                split.into()
            },
            frames: (0..n as u64).collect(),
            exact_depth_first: format!("{EXACT_DEPTH}/{base}/image_02/{:010}.png", 0),
            poses: pose_file,
            camera: camera_of(cal.k, 1.0),
        });
        specs.push(SeqSpec {
            index: i,
            scene,
            cams,
            cam_to_velo: Some(cal.cam2_to_velo),
            skip_first_col: true,
            dt,
        });
    }
    output::mkdir(&root.join("splits/eigen_zhou"))?;
    output::mkdir(&root.join("splits/eigen"))?;
    for ((_, file), text) in SPLIT_FILES.iter().zip([&train, &val, &test]) {
        output::write_text(&root.join(file), text)?;
    }
    let nseq = req.sequences;
    generate::render_frames(&specs, req, |sp, f, fr, pts| {
        let (d, name) = drive(sp.index, nseq);
        let base = format!("{}/{name}", DATES[d].0);
        let depth: Vec<u16> = fr.depth.iter().map(|&z| output::depth_u16(z)).collect();
        output::png_rgb8(
            &root.join(format!("{base}/image_02/data/{f:010}.png")),
            w,
            h,
            &fr.rgb,
        )?;
        output::velodyne_bin(
            &root.join(format!("{base}/velodyne_points/data/{f:010}.bin")),
            pts,
        )?;
        output::png_l16(
            &root.join(format!("{EXACT_DEPTH}/{base}/image_02/{f:010}.png")),
            w,
            h,
            &depth,
        )
    })?;
    Ok(Manifest {
        split_files: SPLIT_FILES.iter().map(|(s, f)| (s.to_string(), f.to_string())).collect(),
        sidecars: vec![EXACT_DEPTH.into(), POSES.into(), "splits".into(), output::MANIFEST.into()],
        exact_depth: format!("{EXACT_DEPTH}/<date>/<drive>/image_02/<frame:010>.png: 16-bit PNG, camera-2 z (= Velodyne x) in metres x 256, 0 = sky"),
        classes: Vec::new(),
        notes: vec![
            "each date has its own calibration (read it per date); sequences[].camera is its P_rect_02".into(),
            "pixel index i is projected coordinate i + 1 (monodepth2 round(u) - 1); column 0 gets no LiDAR return (monodepth2 sub2ind quirk)".into(),
            "not written: image_00/01/03, oxts, timestamps_start/end; no labels (KITTI raw has none)".into(),
        ],
        ..Manifest::common(req, seqs)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velodyne_x_is_rectified_z() {
        for d in 0..2 {
            let c = calibration(d, 640, 192);
            let v2c = c.cam2_to_velo.inverse();
            for p in [[10.0, 2.0, -1.0], [40.0, -7.0, 3.0]] {
                let q = v2c.apply(p);
                assert!((q[2] - p[0]).abs() < 1e-6, "{q:?}");
            }
            assert!(c
                .cam_to_cam
                .contains("S_rect_02: 6.400000000e+02 1.920000000e+02"));
        }
    }

    #[test]
    fn split_entries_skip_range_ends() {
        let mut s = String::new();
        entries(&mut s, "2011_09_26/x", 0..4, false);
        assert_eq!(s, "2011_09_26/x 1 l\n2011_09_26/x 2 l\n");
        let mut t = String::new();
        entries(&mut t, "d", 5..7, true);
        assert_eq!(t, "d 5 l\nd 6 l\n");
        assert_eq!(drive(0, 1).1, "2011_09_26_drive_0001_sync");
        assert_eq!(drive(3, 4), (1, "2011_09_28_drive_0002_sync".into()));
    }
}
