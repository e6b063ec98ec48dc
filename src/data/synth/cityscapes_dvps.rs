//! Cityscapes-DVPS layout, as produced by the ViP-DeepLab scripts (joe-siyuan-qiao/ViP-DeepLab
//! `cityscapes-dvps/`):
//!
//! ```text
//! video_sequence/{train,val}/<S:06>_<F:06>_<city>_<cityseq:06>_<cityframe:06>_leftImg8bit.png
//!     8-bit RGB
//! video_sequence/{train,val}/<…>_gtFine_instanceTrainIds.png
//!     16-bit trainId·1000 + instance (things: instance ≥ 1; stuff: trainId·1000; void 32000)
//! video_sequence/{train,val}/<…>_depth.png
//!     16-bit metres·256, 0 = invalid (sky)
//! ```
//! S counts sequences and F frames, both from 0 within each split folder (F runs on across the
//! sequences of a split, so the next frame of a sequence is F+1 with the same S, as deeplab2
//! looks it up). A sequence has 6 labelled frames 5 video frames apart (Cityscapes frames
//! 4, 9, …, 29 of a snippet, 17 Hz), so consecutive files are 5/17 s apart. The layout has no
//! calibration file; the camera is the city's (synthetic per-city intrinsics of
//! [`super::cityscapes::city_camera`], scaled to the size written), and the tree carries the
//! matching Cityscapes `camera/{split}/<city>/<city>_<cityseq>_<cityframe 19>_camera.json` files
//! (camera_trainvaltest's layout) for the reader's `camera_dir`.
use super::cityscapes::{camera_json, cameras, scaled, CITIES};
use super::classes::{Class, DVPS_VOID, LABEL_DIVISOR};
use super::generate::{self, GenRequest, SeqSpec};
use super::output::{
    self, camera_of, Manifest, ManifestClass, ManifestSequence, EXACT_DEPTH, POSES,
};
use anyhow::Result;
use std::path::Path;

/// Name stem `<S>_<F>_<city>_<cityseq>_<cityframe>` of frame `f` of sequence `seq` (overall
/// index), where `s_in_split` and `f_in_split` are the split-local S and F counters.
fn stem(s_in_split: usize, f_in_split: usize, seq: usize, f: usize) -> String {
    let city = CITIES[seq % CITIES.len()];
    format!(
        "{s_in_split:06}_{f_in_split:06}_{city}_{:06}_{:06}",
        cityseq(seq),
        4 + 5 * f
    )
}

/// The Cityscapes sequence number written for sequence `seq`.
fn cityseq(seq: usize) -> usize {
    100 + 7 * seq
}

/// The panoptic value of a pixel: trainId·1000 + instance, void 32000.
pub fn panoptic(class: Class, inst: u16) -> u16 {
    match class.train_id() {
        None => DVPS_VOID,
        Some(t) if class.is_thing() && inst > 0 => t as u16 * LABEL_DIVISOR + inst,
        Some(t) => t as u16 * LABEL_DIVISOR,
    }
}

/// Writes the Cityscapes-DVPS tree of `req` under `root`; returns the manifest (not yet written).
pub fn write(root: &Path, req: &GenRequest) -> Result<Manifest> {
    let (w, h) = (req.width, req.height);
    let dt = req.dataset.frame_interval();
    for split in ["train", "val"] {
        output::mkdir(&root.join(format!("video_sequence/{split}")))?;
        output::mkdir(&root.join(format!("{EXACT_DEPTH}/video_sequence/{split}")))?;
        output::mkdir(&root.join(format!("{POSES}/{split}")))?;
    }
    let mut counters = [(0usize, 0usize); 2];
    let mut specs = Vec::new();
    let mut stems: Vec<Vec<(String, String)>> = Vec::new();
    let mut seqs = Vec::new();
    for i in 0..req.sequences {
        let split = generate::split_of(i, req.sequences);
        let c = &mut counters[usize::from(split == "val")];
        let (s_in_split, f0) = *c;
        *c = (s_in_split + 1, f0 + req.frames);
        let scene = generate::build_scene(req, i);
        let intr = scaled(i, w, h);
        let cams = cameras(&scene, req, intr, dt);
        let mut poses = String::new();
        let mut names = Vec::new();
        for (f, cam) in cams.iter().enumerate() {
            poses += &generate::pose_line((f0 + f) as u64, &cam.cam_to_world);
            names.push((split.to_string(), stem(s_in_split, f0 + f, i, f)));
        }
        let city = CITIES[i % CITIES.len()];
        let cam_dir = root.join(format!("camera/{split}/{city}"));
        output::mkdir(&cam_dir)?;
        output::write_text(
            &cam_dir.join(format!("{city}_{:06}_000019_camera.json", cityseq(i))),
            &camera_json(i),
        )?;
        let pose_file = format!("{POSES}/{split}/{s_in_split:06}.txt");
        output::write_text(&root.join(&pose_file), &poses)?;
        seqs.push(ManifestSequence {
            name: format!("{s_in_split:06}"),
            split: split.into(),
            frames: (f0 as u64..(f0 + req.frames) as u64).collect(),
            exact_depth_first: format!(
                "{EXACT_DEPTH}/video_sequence/{split}/{}_depth.png",
                names[0].1
            ),
            poses: pose_file,
            camera: camera_of(intr, 0.0),
        });
        stems.push(names);
        specs.push(SeqSpec::camera_only(i, scene, cams, dt));
    }
    generate::render_frames(&specs, req, |sp, f, fr, _| {
        let (split, stem) = &stems[sp.index][f];
        let dir = root.join(format!("video_sequence/{split}"));
        let pan: Vec<u16> = fr
            .class
            .iter()
            .zip(&fr.inst)
            .map(|(&c, &k)| panoptic(c, k))
            .collect();
        let depth: Vec<u16> = fr.depth.iter().map(|&d| output::depth_u16(d)).collect();
        output::png_rgb8(&dir.join(format!("{stem}_leftImg8bit.png")), w, h, &fr.rgb)?;
        output::png_l16(
            &dir.join(format!("{stem}_gtFine_instanceTrainIds.png")),
            w,
            h,
            &pan,
        )?;
        output::png_l16(&dir.join(format!("{stem}_depth.png")), w, h, &depth)?;
        output::png_l16(
            &root.join(format!(
                "{EXACT_DEPTH}/video_sequence/{split}/{stem}_depth.png"
            )),
            w,
            h,
            &depth,
        )
    })?;
    Ok(Manifest {
        split_files: ["train", "val"].iter().map(|s| (s.to_string(), format!("video_sequence/{s}"))).collect(),
        sidecars: vec![EXACT_DEPTH.into(), POSES.into(), "camera".into(), output::MANIFEST.into()],
        exact_depth: format!("{EXACT_DEPTH}/video_sequence/<split>/<stem>_depth.png: 16-bit PNG, camera z in metres x 256, 0 = sky (identical to the layout's own *_depth.png)"),
        classes: ManifestClass::all(),
        notes: vec![
            "panoptic: things (person 11, car 13) are trainId*1000+inst with inst >= 1, constant over a sequence; stuff is trainId*1000; parking (no trainId) is void 32000".into(),
            "with one sequence the val folder is empty; otherwise the last max(1, n/5) sequences are val".into(),
            "camera/: Cityscapes camera JSON per sequence (its city, cityseq, frame 19) with synthetic per-city intrinsics (frankfurt, lindau, munster differ); set data.camera_dir to it".into(),
        ],
        ..Manifest::common(req, seqs)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_panoptic_values() {
        assert_eq!(stem(0, 0, 0, 0), "000000_000000_frankfurt_000100_000004");
        assert_eq!(stem(1, 11, 4, 5), "000001_000011_lindau_000128_000029");
        assert_eq!(panoptic(Class::Car, 3), 13003);
        assert_eq!(panoptic(Class::Road, 0), 0);
        assert_eq!(panoptic(Class::Sky, 0), 10000);
        assert_eq!(panoptic(Class::Parking, 0), 32000);
        assert_eq!(panoptic(Class::Building, 5), 2000);
    }
}
