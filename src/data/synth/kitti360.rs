//! KITTI-360 layout (KITTI-360 documentation page and kitti360Scripts, CoDEPS's loader
//! `datasets/kitti_360.py`):
//!
//! ```text
//! calibration/perspective.txt            KEY: values (%e); S_rect_00, R_rect_00, P_rect_00, …_01
//! calibration/calib_cam_to_pose.txt      image_0X: 12 values (3×4 camera → GPS/IMU pose)
//! calibration/calib_cam_to_velo.txt      12 values (3×4 unrectified cam0 → Velodyne)
//! data_2d_raw/<seq>/image_00/data_rect/<frame:010>.png        8-bit RGB
//! data_2d_raw/<seq>/image_00/timestamps.txt
//! data_2d_semantics/train/<seq>/image_00/semantic/<frame>.png      8-bit label ids
//! data_2d_semantics/train/<seq>/image_00/instance/<frame>.png      16-bit id·1000+inst (inst 0: stuff)
//! data_2d_semantics/train/<seq>/image_00/semantic_rgb/<frame>.png  8-bit RGB palette
//! data_2d_semantics/train/2013_05_28_drive_{train,val}_frames.txt  "<rgb path> <semantic path>"
//! data_3d_raw/<seq>/velodyne_points/data/<frame>.bin           float32 x, y, z, reflectance
//! data_3d_raw/<seq>/velodyne_points/timestamps.txt
//! data_poses/<seq>/poses.txt             frame + 12 values (3×4 pose → world)
//! data_poses/<seq>/cam0_to_world.txt     frame + 16 values (4×4 rectified cam0 → world)
//! ```
//! with `<seq>` = `2013_05_28_drive_<id:04>_sync`. LiDAR → image: X_rect = R_rect_00 ·
//! inv(T_cam0→velo) · X_velo, pixel = round(K · X_rect / z), depth = z.
use super::generate::{self, GenRequest, SeqSpec};
use super::math::{fmt_e_list, fmt_f_list, Affine, M3};
use super::output::{
    self, camera_of, Manifest, ManifestClass, ManifestSequence, EXACT_DEPTH, POSES,
};
use super::render::Camera;
use anyhow::Result;
use std::fmt::Write as _;
use std::path::Path;

/// Native size and `P_rect_00` intrinsics of the real perspective camera (public loaders' values).
const NATIVE: (f64, f64) = (1408.0, 376.0);
const K_NATIVE: [f64; 4] = [552.554261, 552.554261, 682.049453, 238.769549];
/// Stereo baseline (m) of image_01.
const BASELINE: f64 = 0.5915;
/// Height of the GPS/IMU pose frame above the ground (m); cam0 sits 0.65 m below it.
const POSE_HEIGHT: f64 = 2.2;
/// Sequences with 2D labels in the real dataset, used in this order.
const DRIVES: [u32; 9] = [0, 2, 3, 4, 5, 6, 7, 9, 10];

/// `2013_05_28_drive_<id:04>_sync` of sequence `i`.
pub fn drive_name(i: usize) -> String {
    let id = if i < DRIVES.len() {
        DRIVES[i]
    } else {
        11 + (i - DRIVES.len()) as u32
    };
    format!("2013_05_28_drive_{id:04}_sync")
}

/// The written calibration and the parsed-back values the generator computes with.
struct Calib {
    perspective: String,
    cam_to_pose: String,
    cam_to_velo: String,
    /// fx, fy, cx, cy of P_rect_00 as written
    k: [f64; 4],
    /// rectified cam0 → unrectified cam0 (inverse of R_rect_00)
    unrect: Affine,
    cam_to_pose_00: Affine,
    cam0_to_velo: Affine,
}

fn calibration(w: usize, h: usize) -> Calib {
    let (sx, sy) = (w as f64 / NATIVE.0, h as f64 / NATIVE.1);
    let [fx, fy, cx, cy] = [
        K_NATIVE[0] * sx,
        K_NATIVE[1] * sy,
        K_NATIVE[2] * sx,
        K_NATIVE[3] * sy,
    ];
    let mut txt = String::from("calib_time: 09-Jan-2013 12:00:00\ncorner_dist: 9.950000e-02\n");
    let r_rect = [
        M3::rot_z(0.000_757)
            .mul(&M3::rot_y(0.002_156))
            .mul(&M3::rot_x(-0.001_091)),
        M3::rot_z(-0.001_212)
            .mul(&M3::rot_y(0.001_804))
            .mul(&M3::rot_x(0.000_533)),
    ];
    let mut k = [0.0; 4];
    let mut r_rect_00 = M3::identity();
    for (cam, rect) in r_rect.iter().enumerate() {
        let kk = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0];
        let tx = if cam == 0 { 0.0 } else { -BASELINE };
        let p = [fx, 0.0, cx, fx * tx, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0];
        let line = |key: &str, v: &[f64]| format!("{key}_0{cam}: {}\n", fmt_e_list(v, 6).0);
        txt += &line("S", &[w as f64, h as f64]);
        txt += &line("K", &kk);
        txt += &line("D", &[0.0; 5]);
        txt += &line("R", &M3::identity().values());
        txt += &line("T", &[tx, 0.0, 0.0]);
        txt += &format!(
            "S_rect_0{cam}: {}\n",
            fmt_e_list(&[w as f64, h as f64], 6).0
        );
        let (rs, rv) = fmt_e_list(&rect.values(), 6);
        txt += &format!("R_rect_0{cam}: {rs}\n");
        let (ps, pv) = fmt_e_list(&p, 6);
        txt += &format!("P_rect_0{cam}: {ps}\n");
        if cam == 0 {
            k = [pv[0], pv[5], pv[2], pv[6]];
            r_rect_00 = M3::from_rows(&rv);
        }
    }
    // cam0 → pose: optical axis forward (pose x), pitched down ~5.7°, slightly yawed
    let axes = M3([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]);
    let c2p_00 = Affine::new(
        axes.mul(&M3::rot_x(-0.0988)).mul(&M3::rot_y(0.0031)),
        [1.55, 0.01, -0.65],
    );
    let shifted = |t: [f64; 3]| c2p_00.compose(&Affine::new(M3::identity(), t));
    let c2p = [
        c2p_00,
        shifted([BASELINE, 0.0, 0.0]),
        Affine::new(
            c2p_00.r.mul(&M3::rot_y(-std::f64::consts::FRAC_PI_2)),
            [0.75, 0.8, -0.3],
        ),
        Affine::new(
            c2p_00.r.mul(&M3::rot_y(std::f64::consts::FRAC_PI_2)),
            [0.75, -0.8, -0.3],
        ),
    ];
    let mut cam_to_pose = String::new();
    let mut c2p_parsed = c2p_00;
    for (i, a) in c2p.iter().enumerate() {
        let (s, v) = fmt_f_list(&a.values_3x4(), 10);
        let _ = writeln!(cam_to_pose, "image_0{i}: {s}");
        if i == 0 {
            c2p_parsed = Affine::from_3x4(&v);
        }
    }
    // Velodyne in the pose frame: 0.18 m above cam0, slightly yawed
    let velo_to_pose = Affine::new(M3::rot_z(0.0052), [0.77, -0.28, -0.47]);
    let (cv, cvv) = fmt_f_list(
        &velo_to_pose.inverse().compose(&c2p_parsed).values_3x4(),
        10,
    );
    let unrect = Affine::new(r_rect_00.inverse(), [0.0; 3]);
    Calib {
        perspective: txt,
        cam_to_pose,
        cam_to_velo: cv + "\n",
        k,
        unrect,
        cam_to_pose_00: c2p_parsed,
        cam0_to_velo: Affine::from_3x4(&cvv),
    }
}

/// Writes the KITTI-360 tree of `req` under `root`; returns the manifest (not yet written).
pub fn write(root: &Path, req: &GenRequest) -> Result<Manifest> {
    let (w, h) = (req.width, req.height);
    let cal = calibration(w, h);
    let calib_dir = root.join("calibration");
    output::mkdir(&calib_dir)?;
    output::write_text(&calib_dir.join("perspective.txt"), &cal.perspective)?;
    output::write_text(&calib_dir.join("calib_cam_to_pose.txt"), &cal.cam_to_pose)?;
    output::write_text(&calib_dir.join("calib_cam_to_velo.txt"), &cal.cam_to_velo)?;
    let sem_root = "data_2d_semantics/train";
    let (mut train_list, mut val_list) = (String::new(), String::new());
    let mut specs = Vec::new();
    let mut seqs = Vec::new();
    let dt = req.dataset.frame_interval();
    for i in 0..req.sequences {
        let seq = drive_name(i);
        for d in [
            "image_00/data_rect",
            "image_00/semantic",
            "image_00/instance",
            "image_00/semantic_rgb",
        ] {
            let base = if d.ends_with("data_rect") {
                "data_2d_raw"
            } else {
                sem_root
            };
            output::mkdir(&root.join(format!("{base}/{seq}/{d}")))?;
        }
        for d in [
            format!("data_3d_raw/{seq}/velodyne_points/data"),
            format!("data_poses/{seq}"),
            format!("{EXACT_DEPTH}/{seq}/image_00"),
            POSES.to_string(),
        ] {
            output::mkdir(&root.join(d))?;
        }
        let scene = generate::build_scene(req, i);
        let (mut poses, mut cam0, mut stamps) = (String::new(), String::new(), String::new());
        let mut cams = Vec::with_capacity(req.frames);
        for f in 0..req.frames {
            let (p, yaw) = scene.ego.pose(f as f64 * dt);
            let pose = Affine::new(M3::rot_z(yaw), [p[0], p[1], POSE_HEIGHT]);
            let (ps, pv) = fmt_f_list(&pose.values_3x4(), 10);
            let _ = writeln!(poses, "{f} {ps}");
            let rect_to_world = Affine::from_3x4(&pv)
                .compose(&cal.cam_to_pose_00)
                .compose(&cal.unrect);
            cam0 += &generate::pose_line(f as u64, &rect_to_world);
            let ns = (8 * 3600 + 600 * i as u64) * 1_000_000_000 + f as u64 * 100_000_000;
            stamps += &format!("{}\n", output::timestamp("2013-05-28", ns));
            let [fx, fy, cx, cy] = cal.k;
            cams.push(Camera {
                width: w,
                height: h,
                fx,
                fy,
                cx,
                cy,
                pix_off: 0.0,
                cam_to_world: rect_to_world,
            });
            let split = generate::split_of(i, req.sequences);
            let is_val = split == "val"
                || (req.sequences == 1 && f >= req.frames - generate::lone_val_frames(req.frames));
            let entry = format!("data_2d_raw/{seq}/image_00/data_rect/{f:010}.png {sem_root}/{seq}/image_00/semantic/{f:010}.png\n");
            if is_val {
                val_list += &entry;
            } else {
                train_list += &entry;
            }
        }
        output::write_text(&root.join(format!("data_poses/{seq}/poses.txt")), &poses)?;
        output::write_text(
            &root.join(format!("data_poses/{seq}/cam0_to_world.txt")),
            &cam0,
        )?;
        output::write_text(&root.join(format!("{POSES}/{seq}.txt")), &cam0)?;
        output::write_text(
            &root.join(format!("data_2d_raw/{seq}/image_00/timestamps.txt")),
            &stamps,
        )?;
        output::write_text(
            &root.join(format!("data_3d_raw/{seq}/velodyne_points/timestamps.txt")),
            &stamps,
        )?;
        let split = if req.sequences == 1 {
            "train+val"
        } else {
            generate::split_of(i, req.sequences)
        };
        seqs.push(ManifestSequence {
            name: seq.clone(),
            split: split.to_string(),
            frames: (0..req.frames as u64).collect(),
            exact_depth_first: format!("{EXACT_DEPTH}/{seq}/image_00/{:010}.png", 0),
            poses: format!("{POSES}/{seq}.txt"),
            camera: camera_of(cal.k, 0.0),
        });
        let cam_to_velo = cal.cam0_to_velo.compose(&cal.unrect);
        specs.push(SeqSpec {
            index: i,
            scene,
            cams,
            cam_to_velo: Some(cam_to_velo),
            skip_first_col: false,
            dt,
        });
    }
    output::write_text(
        &root.join(format!("{sem_root}/2013_05_28_drive_train_frames.txt")),
        &train_list,
    )?;
    output::write_text(
        &root.join(format!("{sem_root}/2013_05_28_drive_val_frames.txt")),
        &val_list,
    )?;
    generate::render_frames(&specs, req, |sp, f, fr, pts| {
        let seq = drive_name(sp.index);
        let n = fr.width * fr.height;
        let sem: Vec<u8> = fr.class.iter().map(|c| c.label_id()).collect();
        let inst: Vec<u16> = (0..n)
            .map(|k| {
                let (c, id) = (fr.class[k], fr.inst[k]);
                // every pixel semanticId·1000 + instanceId, stuff with instanceId 0 (as released)
                let inst = if c.kitti360_has_instances() { id } else { 0 };
                c.label_id() as u16 * 1000 + inst
            })
            .collect();
        let rgb: Vec<u8> = fr.class.iter().flat_map(|c| c.color()).collect();
        let depth: Vec<u16> = fr.depth.iter().map(|&d| output::depth_u16(d)).collect();
        let name = format!("{f:010}");
        output::png_rgb8(
            &root.join(format!("data_2d_raw/{seq}/image_00/data_rect/{name}.png")),
            w,
            h,
            &fr.rgb,
        )?;
        let sem_dir = root.join(format!("{sem_root}/{seq}/image_00"));
        output::png_l8(&sem_dir.join(format!("semantic/{name}.png")), w, h, &sem)?;
        output::png_l16(&sem_dir.join(format!("instance/{name}.png")), w, h, &inst)?;
        output::png_rgb8(
            &sem_dir.join(format!("semantic_rgb/{name}.png")),
            w,
            h,
            &rgb,
        )?;
        output::png_l16(
            &root.join(format!("{EXACT_DEPTH}/{seq}/image_00/{name}.png")),
            w,
            h,
            &depth,
        )?;
        output::velodyne_bin(
            &root.join(format!("data_3d_raw/{seq}/velodyne_points/data/{name}.bin")),
            pts,
        )
    })?;
    Ok(Manifest {
        split_files: ["train", "val"]
            .iter()
            .map(|s| (s.to_string(), format!("{sem_root}/2013_05_28_drive_{s}_frames.txt")))
            .collect(),
        sidecars: vec![EXACT_DEPTH.into(), POSES.into(), output::MANIFEST.into()],
        exact_depth: format!("{EXACT_DEPTH}/<seq>/image_00/<frame:010>.png: 16-bit PNG, rectified-camera z in metres x 256, 0 = sky"),
        classes: ManifestClass::all(),
        notes: vec![
            "instance/*.png: things (person 24, car 26) and the KITTI-360 hasInstances stuff (building 11, pole 17) are id*1000+inst (inst 1..999, constant over a sequence); every other pixel is id*1000 (instance 0), as the released PNGs".into(),
            "not written: image_01 / fisheye images, confidence/, instanceDict.json, sick_points, oxts, data_3d_semantics".into(),
            "LiDAR in view = one return per pixel centre on the beam rows; projecting with R_rect_00 * inv(cam_to_velo) and K = P_rect_00[:3,:3] gives the sidecar depth at those pixels".into(),
        ],
        ..Manifest::common(req, seqs)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_text_has_the_real_keys_and_is_consistent() {
        let c = calibration(704, 192);
        for key in [
            "S_rect_00:",
            "R_rect_00:",
            "P_rect_00:",
            "P_rect_01:",
            "K_00:",
        ] {
            assert!(c.perspective.contains(key), "{key}");
        }
        assert_eq!(c.cam_to_pose.lines().count(), 4);
        assert_eq!(c.cam_to_velo.split_whitespace().count(), 12);
        assert!((c.k[0] - 552.554261 * 0.5).abs() < 1e-3);
        // a point in front of the rectified camera is in front of the Velodyne (x forward)
        let p = c.cam0_to_velo.compose(&c.unrect).apply([0.0, 0.0, 20.0]);
        assert!(p[0] > 19.0 && p[0] < 21.5 && p[1].abs() < 1.0);
    }

    #[test]
    fn drive_names() {
        assert_eq!(drive_name(0), "2013_05_28_drive_0000_sync");
        assert_eq!(drive_name(1), "2013_05_28_drive_0002_sync");
        assert_eq!(drive_name(9), "2013_05_28_drive_0011_sync");
    }
}
