//! `pdcast gen-data`: the request, its validation, and the driver shared by the three writers
//! (scene per sequence, frames rendered on a thread pool, tree written atomically, manifest last).
use super::math::Affine;
use super::output::{self, Manifest};
use super::render::{self, Camera, Frame};
use super::scene::{self, Scene};
use super::{cityscapes, cityscapes_dvps, kitti360, kitti_raw, lidar};
use crate::progress::Progress;
use anyhow::{bail, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::str::FromStr;

/// Bumped whenever the bytes written for a given request change.
pub const GENERATOR_VERSION: u32 = 2;

/// Which real dataset's layout to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dataset {
    Kitti360,
    CityscapesDvps,
    KittiRaw,
    Cityscapes,
}

impl FromStr for Dataset {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "kitti360" | "kitti-360" => Ok(Dataset::Kitti360),
            "cityscapes-dvps" => Ok(Dataset::CityscapesDvps),
            "kitti-raw" => Ok(Dataset::KittiRaw),
            "cityscapes" => Ok(Dataset::Cityscapes),
            _ => bail!(
                "dataset: unknown dataset '{s}' (expected kitti360, cityscapes, cityscapes-dvps or kitti-raw)"
            ),
        }
    }
}

impl Dataset {
    pub fn name(self) -> &'static str {
        match self {
            Dataset::Kitti360 => "kitti360",
            Dataset::CityscapesDvps => "cityscapes-dvps",
            Dataset::KittiRaw => "kitti-raw",
            Dataset::Cityscapes => "cityscapes",
        }
    }

    /// Default (height, width): KITTI-360 at the paper's 192×704, Cityscapes at 256×512, KITTI
    /// raw at monodepth2's 192×640.
    pub fn default_size(self) -> (usize, usize) {
        match self {
            Dataset::Kitti360 => (192, 704),
            Dataset::CityscapesDvps | Dataset::Cityscapes => (256, 512),
            Dataset::KittiRaw => (192, 640),
        }
    }

    /// Default frames per sequence (Cityscapes-DVPS sequences have 6 labelled frames,
    /// Cityscapes snippets 30 video frames).
    pub fn default_frames(self) -> usize {
        match self {
            Dataset::CityscapesDvps => 6,
            Dataset::Cityscapes => 30,
            _ => 50,
        }
    }

    /// Seconds between written frames: 10 Hz for the KITTI cameras; Cityscapes-DVPS keeps every
    /// 5th frame of the 17 Hz Cityscapes video; Cityscapes snippets keep every frame.
    pub fn frame_interval(self) -> f64 {
        match self {
            Dataset::CityscapesDvps => 5.0 / 17.0,
            Dataset::Cityscapes => 1.0 / 17.0,
            _ => 0.1,
        }
    }
}

/// A validated `gen-data` request.
#[derive(Debug, Clone)]
pub struct GenRequest {
    pub dataset: Dataset,
    pub out: PathBuf,
    pub sequences: usize,
    pub frames: usize,
    pub height: usize,
    pub width: usize,
    pub seed: u64,
    /// worker threads (0 = the machine's parallelism); never changes the output
    pub threads: usize,
    /// colour samples per pixel side: n×n rays averaged (1 = one ray through the centre); the
    /// labels and depth always come from the centre ray
    pub supersample: usize,
    /// show the rendering's progress on stderr (`crate::progress`)
    pub progress: bool,
}

impl GenRequest {
    pub fn validate(&self) -> Result<()> {
        if !(1..=999).contains(&self.sequences) {
            bail!("--sequences {}: must be between 1 and 999", self.sequences);
        }
        if !(1..=100_000).contains(&self.frames) {
            bail!("--frames {}: must be between 1 and 100000", self.frames);
        }
        if !(1..=8).contains(&self.supersample) {
            bail!(
                "--supersample {}: must be between 1 and 8",
                self.supersample
            );
        }
        for (flag, v) in [("--height", self.height), ("--width", self.width)] {
            if !(16..=8192).contains(&v) {
                bail!("{flag} {v}: must be between 16 and 8192 pixels");
            }
        }
        Ok(())
    }
}

/// What a finished run wrote.
#[derive(Debug, Clone)]
pub struct Summary {
    pub out: PathBuf,
    pub sequences: usize,
    pub frames: usize,
    pub manifest: PathBuf,
}

/// Writes the synthetic tree of `req` (see docs/datasets.md, "Synthetic trees").
pub fn generate(req: &GenRequest) -> Result<Summary> {
    req.validate()?;
    atomic_tree_then_manifest(req)?;
    Ok(Summary {
        out: req.out.clone(),
        sequences: req.sequences,
        frames: req.sequences * req.frames,
        manifest: req.out.join(output::MANIFEST),
    })
}

fn atomic_tree_then_manifest(req: &GenRequest) -> Result<()> {
    output::atomic_tree(&req.out, |root| {
        let manifest: Manifest = match req.dataset {
            Dataset::Kitti360 => kitti360::write(root, req)?,
            Dataset::CityscapesDvps => cityscapes_dvps::write(root, req)?,
            Dataset::KittiRaw => kitti_raw::write(root, req)?,
            Dataset::Cityscapes => cityscapes::write(root, req)?,
        };
        // the manifest is the last file written: a tree without it is incomplete
        manifest.write(root).map(|_| ())
    })
}

/// The seeded random stream of sequence `index` (independent of the other sequences).
pub fn scene_rng(seed: u64, dataset: Dataset, index: usize) -> ChaCha8Rng {
    let tag = match dataset {
        Dataset::Kitti360 => 0x4b33_3630u64,
        Dataset::CityscapesDvps => 0x4456_5053,
        Dataset::KittiRaw => 0x4b52_4157,
        Dataset::Cityscapes => 0x4353_3139,
    };
    let mut z = seed ^ tag.rotate_left(17) ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    // splitmix64 finaliser
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ChaCha8Rng::seed_from_u64(z ^ (z >> 31))
}

/// The scene of sequence `index` of `req`.
pub fn build_scene(req: &GenRequest, index: usize) -> Scene {
    let mut rng = scene_rng(req.seed, req.dataset, index);
    scene::build(&mut rng, req.dataset.frame_interval(), req.frames)
}

/// Number of validation sequences: the last max(1, n/5) when there are at least two.
pub fn val_sequences(n: usize) -> usize {
    if n >= 2 {
        (n / 5).max(1)
    } else {
        0
    }
}

/// `train` or `val` for sequence `i` of `n`.
pub fn split_of(i: usize, n: usize) -> &'static str {
    if i >= n - val_sequences(n) {
        "val"
    } else {
        "train"
    }
}

/// Frames of a lone sequence that go to validation (the last fifth, at least one if n ≥ 2).
pub fn lone_val_frames(frames: usize) -> usize {
    if frames >= 2 {
        (frames / 5).max(1)
    } else {
        0
    }
}

/// One sequence ready to render: its scene, the camera of every frame, and (for the LiDAR
/// datasets) the map from camera to Velodyne coordinates.
pub struct SeqSpec {
    pub index: usize,
    pub scene: Scene,
    pub cams: Vec<Camera>,
    pub cam_to_velo: Option<Affine>,
    /// leave column 0 without LiDAR returns (KITTI raw, see lidar.rs)
    pub skip_first_col: bool,
    pub dt: f64,
}

impl SeqSpec {
    /// A sequence without a Velodyne (the Cityscapes layouts).
    pub fn camera_only(index: usize, scene: Scene, cams: Vec<Camera>, dt: f64) -> Self {
        Self {
            index,
            scene,
            cams,
            cam_to_velo: None,
            skip_first_col: false,
            dt,
        }
    }
}

/// Renders every frame of every sequence on `req`'s thread pool and hands each to `write` with
/// its LiDAR scan (empty when the sequence has no Velodyne).
pub fn render_frames(
    specs: &[SeqSpec],
    req: &GenRequest,
    write: impl Fn(&SeqSpec, usize, &Frame, &[[f32; 4]]) -> Result<()> + Sync,
) -> Result<()> {
    let (threads, supersample) = (req.threads, req.supersample);
    let jobs: Vec<(usize, usize)> = specs
        .iter()
        .enumerate()
        .flat_map(|(s, sp)| (0..sp.cams.len()).map(move |f| (s, f)))
        .collect();
    let threads = if threads == 0 {
        output::default_threads()
    } else {
        threads
    };
    let progress = Progress::new("gen-data", "frame", 0, jobs.len() as u64, req.progress);
    output::parallel(jobs.len(), threads, |j| {
        let (s, f) = jobs[j];
        let sp = &specs[s];
        let t = f as f64 * sp.dt;
        let cam = &sp.cams[f];
        let frame = render::render(&sp.scene, t, cam, supersample);
        let pts = match &sp.cam_to_velo {
            Some(c2v) => lidar::scan(&sp.scene, t, cam, &frame, c2v, sp.skip_first_col),
            None => Vec::new(),
        };
        write(sp, f, &frame, &pts)?;
        progress.inc(1);
        Ok(())
    })?;
    progress.finish();
    Ok(())
}

/// A pose line: `frame` then the 16 values of the 4×4 matrix (`%.10f`).
pub fn pose_line(frame: u64, m: &Affine) -> String {
    let (vals, _) = super::math::fmt_f_list(&m.values_4x4(), 10);
    format!("{frame} {vals}\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_names_and_validation() {
        assert_eq!("kitti360".parse::<Dataset>().unwrap(), Dataset::Kitti360);
        assert_eq!("kitti-raw".parse::<Dataset>().unwrap(), Dataset::KittiRaw);
        let e = "cityscape".parse::<Dataset>().unwrap_err().to_string();
        assert!(e.contains("dataset") && e.contains("cityscape"));
        let mut r = GenRequest {
            dataset: Dataset::Kitti360,
            out: "x".into(),
            sequences: 1,
            frames: 1,
            height: 16,
            width: 16,
            seed: 0,
            threads: 1,
            supersample: 1,
            progress: false,
        };
        assert!(r.validate().is_ok());
        r.width = 0;
        assert!(r.validate().unwrap_err().to_string().contains("--width"));
        r.width = 16;
        r.sequences = 0;
        assert!(r
            .validate()
            .unwrap_err()
            .to_string()
            .contains("--sequences"));
    }

    #[test]
    fn split_policy() {
        assert_eq!(split_of(0, 1), "train");
        assert_eq!((split_of(0, 2), split_of(1, 2)), ("train", "val"));
        assert_eq!((0..10).filter(|&i| split_of(i, 10) == "val").count(), 2);
        assert_eq!(lone_val_frames(50), 10);
        assert_eq!(lone_val_frames(1), 0);
    }
}
