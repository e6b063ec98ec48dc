//! Cityscapes layout for panoptic forecasting (cityscapesScripts; docs/datasets.md):
//!
//! ```text
//! leftImg8bit_sequence/{train,val}/<city>/<city>_<seq:06>_<frame:06>_leftImg8bit.png  8-bit RGB, 17 Hz
//! gtFine/{train,val}/<city>/<city>_<seq>_<a:06>_gtFine_labelIds.png      8-bit label id
//! gtFine/{train,val}/<city>/<city>_<seq>_<a>_gtFine_instanceIds.png      16-bit id·1000+k (k from 0) on things, id elsewhere
//! camera/{train,val}/<city>/<city>_<seq>_<a>_camera.json                  intrinsics at 2048×1024, baseline
//! disparity/{train,val}/<city>/<city>_<seq>_<a>_disparity.png            16-bit, p = 256·d + 1, 0 = invalid
//! ```
//! Each sequence is one 30-frame snippet numbered 0..frames−1 whose annotated frame a is index
//! 19. The camera is each city's (the shared [`city_camera`] table, also used by the
//! Cityscapes-DVPS writer): the synthetic cameras differ per city, as the real ones do, so that
//! a reader that ignores the camera files is caught.
use super::classes::Class;
use super::generate::{self, GenRequest, SeqSpec};
use super::math::{Affine, M3};
use super::output::{
    self, camera_of, Manifest, ManifestClass, ManifestSequence, EXACT_DEPTH, POSES,
};
use super::render::Camera;
use anyhow::{bail, Result};
use std::path::Path;

/// Native size the camera files refer to (W, H).
pub const NATIVE: (f64, f64) = (2048.0, 1024.0);
/// Stereo baseline in metres (Cityscapes camera files).
pub const BASELINE: f64 = 0.209313;
pub const CITIES: [&str; 3] = ["frankfurt", "lindau", "munster"];
/// Camera mount on the vehicle (m, vehicle frame x forward / y left / z up) and its pitch (rad).
const MOUNT: [f64; 3] = [1.7, 0.1, 1.22];
const PITCH: f64 = 0.04;
/// Snippet index of the annotated frame.
pub const ANNOTATED: usize = 19;

/// Synthetic per-city intrinsics [fx, fy, u0, v0] at 2048×1024. lindau has the typical
/// Cityscapes values (pdcast's default `intrinsics`); the others differ by what the real cities
/// do (frankfurt: u0 48 px lower, fy 1.8 % lower). Synthetic, not the real files' values.
pub fn city_camera(city: usize) -> [f64; 4] {
    let base = [2_262.52, 2_265.301_790_598_855_4, 1_096.98, 513.137];
    match city % CITIES.len() {
        0 => [base[0], base[1] * 0.982, base[2] - 48.0, base[3]],
        1 => base,
        _ => [
            base[0] * 1.01,
            base[1] * 1.01,
            base[2] + 20.0,
            base[3] - 10.0,
        ],
    }
}

/// The camera of `city` at the written size (plain ratio), as [fx, fy, cx, cy].
pub fn scaled(city: usize, w: usize, h: usize) -> [f64; 4] {
    let k = city_camera(city);
    let (sx, sy) = (w as f64 / NATIVE.0, h as f64 / NATIVE.1);
    [k[0] * sx, k[1] * sy, k[2] * sx, k[3] * sy]
}

/// The camera → vehicle transform of the Cityscapes mount.
pub fn cam_to_vehicle() -> Affine {
    let axes = M3([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]);
    Affine::new(axes.mul(&M3::rot_x(-PITCH)), MOUNT)
}

/// A `*_camera.json` in cityscapesScripts' format for `city`.
pub fn camera_json(city: usize) -> String {
    let k = city_camera(city);
    let v = serde_json::json!({
        "extrinsic": {"baseline": BASELINE, "pitch": PITCH, "roll": 0.0,
                      "x": MOUNT[0], "y": MOUNT[1], "yaw": 0.0, "z": MOUNT[2]},
        "intrinsic": {"fx": k[0], "fy": k[1], "u0": k[2], "v0": k[3]}
    });
    serde_json::to_string_pretty(&v).unwrap_or_default() + "\n"
}

/// The ego camera of every frame of sequence `i` (its scene's path, `intr` at the written size).
pub fn cameras(
    scene: &super::scene::Scene,
    req: &GenRequest,
    intr: [f64; 4],
    dt: f64,
) -> Vec<Camera> {
    let c2v = cam_to_vehicle();
    (0..req.frames)
        .map(|f| {
            let (p, yaw) = scene.ego.pose(f as f64 * dt);
            Camera {
                width: req.width,
                height: req.height,
                fx: intr[0],
                fy: intr[1],
                cx: intr[2],
                cy: intr[3],
                pix_off: 0.0,
                cam_to_world: Affine::new(M3::rot_z(yaw), p).compose(&c2v),
            }
        })
        .collect()
}

/// instanceIds value: things with an instance id·1000 + (inst − 1), everything else its id.
pub fn instance_id(class: Class, inst: u16) -> u16 {
    let id = class.label_id() as u16;
    if class.is_thing() && inst > 0 {
        id * 1000 + inst - 1
    } else {
        id
    }
}

/// Disparity PNG value of camera depth z (metres) for focal `fx` px: 256·(B·fx/z) + 1.
pub fn disparity_u16(z: f64, fx: f64) -> u16 {
    if z <= 0.0 {
        return 0;
    }
    let v = (256.0 * BASELINE * fx / z).round() + 1.0;
    if v <= 65535.0 {
        v as u16
    } else {
        0
    }
}

/// Writes the Cityscapes tree of `req` under `root`; returns the manifest (not yet written).
pub fn write(root: &Path, req: &GenRequest) -> Result<Manifest> {
    if req.frames <= ANNOTATED {
        bail!(
            "--frames {}: a Cityscapes snippet needs at least {} frames (the annotated one is the 20th)",
            req.frames,
            ANNOTATED + 1
        );
    }
    let (w, h) = (req.width, req.height);
    let dt = req.dataset.frame_interval();
    let mut specs = Vec::new();
    let mut seqs = Vec::new();
    let mut names = Vec::new();
    for i in 0..req.sequences {
        let split = generate::split_of(i, req.sequences);
        let (city, seq) = (CITIES[i % CITIES.len()], format!("{:06}", i / CITIES.len()));
        for top in ["leftImg8bit_sequence", "gtFine", "camera", "disparity"] {
            output::mkdir(&root.join(format!("{top}/{split}/{city}")))?;
        }
        output::mkdir(&root.join(format!("{EXACT_DEPTH}/{split}/{city}")))?;
        output::mkdir(&root.join(format!("{POSES}/{split}")))?;
        let scene = generate::build_scene(req, i);
        let intr = scaled(i, w, h);
        let cams = cameras(&scene, req, intr, dt);
        let poses: String = cams
            .iter()
            .enumerate()
            .map(|(f, c)| generate::pose_line(f as u64, &c.cam_to_world))
            .collect();
        let pose_file = format!("{POSES}/{split}/{city}_{seq}.txt");
        output::write_text(&root.join(&pose_file), &poses)?;
        let a = format!("{city}_{seq}_{ANNOTATED:06}");
        output::write_text(
            &root.join(format!("camera/{split}/{city}/{a}_camera.json")),
            &camera_json(i),
        )?;
        seqs.push(ManifestSequence {
            name: format!("{city}_{seq}"),
            split: split.into(),
            frames: (0..req.frames as u64).collect(),
            exact_depth_first: format!("{EXACT_DEPTH}/{split}/{city}/{a}_depth.png"),
            poses: pose_file,
            camera: camera_of(intr, 0.0),
        });
        names.push((split, city, seq));
        specs.push(SeqSpec::camera_only(i, scene, cams, dt));
    }
    generate::render_frames(&specs, req, |sp, f, fr, _| {
        let (split, city, seq) = &names[sp.index];
        let st = format!("{city}_{seq}_{f:06}");
        let img = root.join(format!(
            "leftImg8bit_sequence/{split}/{city}/{st}_leftImg8bit.png"
        ));
        output::png_rgb8(&img, w, h, &fr.rgb)?;
        if f != ANNOTATED {
            return Ok(());
        }
        let gt = root.join(format!("gtFine/{split}/{city}"));
        let ids: Vec<u8> = fr.class.iter().map(|c| c.label_id()).collect();
        let inst: Vec<u16> = fr
            .class
            .iter()
            .zip(&fr.inst)
            .map(|(&c, &k)| instance_id(c, k))
            .collect();
        output::png_l8(&gt.join(format!("{st}_gtFine_labelIds.png")), w, h, &ids)?;
        output::png_l16(
            &gt.join(format!("{st}_gtFine_instanceIds.png")),
            w,
            h,
            &inst,
        )?;
        let fx = sp.cams[f].fx;
        let disp: Vec<u16> = fr.depth.iter().map(|&z| disparity_u16(z, fx)).collect();
        output::png_l16(
            &root.join(format!("disparity/{split}/{city}/{st}_disparity.png")),
            w,
            h,
            &disp,
        )?;
        let depth: Vec<u16> = fr.depth.iter().map(|&d| output::depth_u16(d)).collect();
        output::png_l16(
            &root.join(format!("{EXACT_DEPTH}/{split}/{city}/{st}_depth.png")),
            w,
            h,
            &depth,
        )
    })?;
    Ok(Manifest {
        split_files: ["train", "val"].iter().map(|s| (s.to_string(), format!("gtFine/{s}"))).collect(),
        sidecars: vec![EXACT_DEPTH.into(), POSES.into(), output::MANIFEST.into()],
        exact_depth: format!("{EXACT_DEPTH}/<split>/<city>/<city>_<seq>_000019_depth.png: 16-bit PNG, camera z in metres x 256 of the annotated frame, 0 = sky"),
        classes: ManifestClass::all(),
        notes: vec![
            "one 30-frame snippet per sequence (frames 0..n-1, 17 Hz), annotated frame 19 with gtFine labelIds / instanceIds, camera JSON and disparity".into(),
            "instanceIds: person (24) and car (26) pixels are id*1000+k with k = instance-1 (from 0, as Cityscapes numbers them); every other pixel is its label id".into(),
            "camera: synthetic per-city intrinsics (frankfurt, lindau, munster differ), baseline 0.209313 m; not the real cities' values".into(),
            "not written: gtFine color/polygons, leftImg8bit/ (the annotated frames are inside leftImg8bit_sequence), rightImg8bit, vehicle/".into(),
        ],
        ..Manifest::common(req, seqs)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_values_and_disparity() {
        assert_eq!(instance_id(Class::Car, 1), 26000);
        assert_eq!(instance_id(Class::Person, 4), 24003);
        assert_eq!(instance_id(Class::Road, 0), 7);
        assert_eq!(instance_id(Class::Building, 3), 11);
        assert_eq!(disparity_u16(0.0, 500.0), 0);
        let p = disparity_u16(10.0, 500.0);
        let z = BASELINE * 500.0 / ((p as f64 - 1.0) / 256.0);
        assert!((z - 10.0).abs() < 0.01, "{z}");
        assert_ne!(city_camera(0), city_camera(1));
        assert!(camera_json(2).contains("\"u0\""));
    }
}
