//! Writing a tree: the temporary-directory-then-rename protocol, PNG / text / velodyne `.bin`
//! encoders, the per-frame thread pool, and the `synthetic_manifest.json` sidecar.
use super::classes::Class;
use super::generate::{GenRequest, GENERATOR_VERSION};
use anyhow::{bail, Context, Result};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Name of the manifest written at the root of every synthetic tree (written last).
pub const MANIFEST: &str = "synthetic_manifest.json";
/// Sidecar folder with the generator's exact depth (16-bit PNG, metres × 256).
pub const EXACT_DEPTH: &str = "synthetic_exact_depth";
/// Sidecar folder with the camera-to-world pose of every written image.
pub const POSES: &str = "synthetic_poses";

/// Runs `build` on a fresh temporary sibling of `out` (`<out>.tmp-<pid>`) and renames it to
/// `out` when it succeeds; on failure the temporary tree is removed, so `out` is either absent
/// (or the empty folder it was) or complete.
pub fn atomic_tree(out: &Path, build: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let name = match out.file_name() {
        Some(n) => n.to_string_lossy().into_owned(),
        None => bail!("--out {}: not a directory name", out.display()),
    };
    if out.exists() {
        let empty = out.is_dir()
            && std::fs::read_dir(out)
                .with_context(|| format!("--out {}: cannot read", out.display()))?
                .next()
                .is_none();
        if !empty {
            bail!(
                "--out {}: already exists and is not an empty directory",
                out.display()
            );
        }
    }
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).with_context(|| {
        format!(
            "--out {}: cannot create {}",
            out.display(),
            parent.display()
        )
    })?;
    let tmp = parent.join(format!("{name}.tmp-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)
            .with_context(|| format!("--out: removing stale {}", tmp.display()))?;
    }
    std::fs::create_dir(&tmp)
        .with_context(|| format!("--out {}: cannot create {}", out.display(), tmp.display()))?;
    let res = build(&tmp).and_then(|()| {
        if out.exists() {
            std::fs::remove_dir(out)
                .with_context(|| format!("--out {}: removing the empty folder", out.display()))?;
        }
        std::fs::rename(&tmp, out).with_context(|| {
            format!(
                "--out {}: renaming {} into place",
                out.display(),
                tmp.display()
            )
        })
    });
    if res.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    res
}

/// Creates `dir` and its parents.
pub fn mkdir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}

fn encode(path: &Path, data: &[u8], w: usize, h: usize, color: ExtendedColorType) -> Result<()> {
    let mut bytes = Vec::with_capacity(data.len() / 2);
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(data, w as u32, h as u32, color)
        .with_context(|| format!("encoding {}", path.display()))?;
    write_bytes(path, &bytes)
}

/// 8-bit RGB PNG.
pub fn png_rgb8(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<()> {
    encode(path, rgb, w, h, ExtendedColorType::Rgb8)
}

/// 8-bit greyscale PNG.
pub fn png_l8(path: &Path, w: usize, h: usize, v: &[u8]) -> Result<()> {
    encode(path, v, w, h, ExtendedColorType::L8)
}

/// 16-bit greyscale PNG.
pub fn png_l16(path: &Path, w: usize, h: usize, v: &[u16]) -> Result<()> {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_ne_bytes()).collect();
    encode(path, &bytes, w, h, ExtendedColorType::L16)
}

/// Depth in metres → the uint16 metres×256 encoding (0 = none; beyond 255.99 m is written as 0).
pub fn depth_u16(d: f64) -> u16 {
    let v = (d * 256.0).round();
    if d > 0.0 && v <= 65535.0 {
        v as u16
    } else {
        0
    }
}

/// Velodyne `.bin`: float32 little-endian x, y, z, reflectance per point.
pub fn velodyne_bin(path: &Path, pts: &[[f32; 4]]) -> Result<()> {
    let bytes: Vec<u8> = pts.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
    write_bytes(path, &bytes)
}

pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_bytes(path, text.as_bytes())
}

/// Runs `job(i)` for i in 0..n on up to `threads` threads (the order of completion does not
/// matter: every job writes its own files). Returns the first error.
pub fn parallel(n: usize, threads: usize, job: impl Fn(usize) -> Result<()> + Sync) -> Result<()> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_err: Mutex<Option<(usize, anyhow::Error)>> = Mutex::new(None);
    std::thread::scope(|sc| {
        for _ in 0..threads.clamp(1, n.max(1)) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n || failed.load(Ordering::Relaxed) {
                    break;
                }
                if let Err(e) = job(i) {
                    failed.store(true, Ordering::Relaxed);
                    let mut g = first_err.lock().unwrap_or_else(|p| p.into_inner());
                    if g.as_ref().is_none_or(|(j, _)| i < *j) {
                        *g = Some((i, e));
                    }
                }
            });
        }
    });
    match first_err.into_inner().unwrap_or_else(|p| p.into_inner()) {
        Some((_, e)) => Err(e),
        None => Ok(()),
    }
}

/// Worker threads: the machine's parallelism (the output does not depend on it).
pub fn default_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(16)
}

/// Timestamp `YYYY-MM-DD hh:mm:ss.nnnnnnnnn` of `date` plus `ns` nanoseconds after midnight.
pub fn timestamp(date: &str, ns: u64) -> String {
    let s = ns / 1_000_000_000;
    format!(
        "{date} {:02}:{:02}:{:02}.{:09}",
        (s / 3600) % 24,
        (s / 60) % 60,
        s % 60,
        ns % 1_000_000_000
    )
}

/// One sequence in the manifest.
#[derive(Debug, Clone, Serialize)]
pub struct ManifestSequence {
    /// folder name as the dataset spells it
    pub name: String,
    /// `train` or `val` (KITTI-360 with one sequence: `train+val`, split by frame)
    pub split: String,
    /// frame numbers written, in order
    pub frames: Vec<u64>,
    /// sidecar file with the exact depth of the first frame (the rest follow the pattern)
    pub exact_depth_first: String,
    /// sidecar pose file (frame number + 16 values of the 4×4 camera→world matrix per line)
    pub poses: String,
    /// intrinsics of the sequence's images (KITTI raw: of its date's calibration)
    pub camera: ManifestCamera,
}

/// Camera intrinsics of the written images (pixels).
#[derive(Debug, Clone, Serialize)]
pub struct ManifestCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// the projected coordinate of pixel index 0 (0, or 1 for KITTI raw's `round(u) − 1`)
    pub pixel_offset: f64,
}

/// The manifest entry of intrinsics `[fx, fy, cx, cy]`.
pub fn camera_of(k: [f64; 4], pixel_offset: f64) -> ManifestCamera {
    ManifestCamera {
        fx: k[0],
        fy: k[1],
        cx: k[2],
        cy: k[3],
        pixel_offset,
    }
}

/// A class of the scenes: raw label id (KITTI-360 / Cityscapes `id`) and Cityscapes trainId
/// (255 = none).
#[derive(Debug, Clone, Serialize)]
pub struct ManifestClass {
    pub name: String,
    pub id: u8,
    pub train_id: u8,
}

impl ManifestClass {
    /// Every class of the scene model.
    pub fn all() -> Vec<ManifestClass> {
        Class::ALL
            .iter()
            .map(|c| ManifestClass {
                name: c.name().into(),
                id: c.label_id(),
                train_id: c.train_id().unwrap_or(255),
            })
            .collect()
    }
}

/// `synthetic_manifest.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest {
    pub generator: String,
    pub generator_version: u32,
    pub dataset: String,
    pub seed: u64,
    pub height: usize,
    pub width: usize,
    /// seconds between consecutive written frames
    pub frame_interval_s: f64,
    pub sequences: Vec<ManifestSequence>,
    /// split name → split file (or folder), relative to the root
    pub split_files: BTreeMap<String, String>,
    /// paths (relative to the root) that are not part of the real dataset's layout
    pub sidecars: Vec<String>,
    /// how the exact depth sidecar is encoded and where it lives
    pub exact_depth: String,
    /// the classes of the scenes and the label values written for them
    pub classes: Vec<ManifestClass>,
    /// layout notes: what is written and what the real dataset has that is not
    pub notes: Vec<String>,
}

impl Manifest {
    /// The fields every writer fills alike (request, size, frame interval, sequences); the
    /// layout-specific ones empty.
    pub fn common(req: &GenRequest, sequences: Vec<ManifestSequence>) -> Self {
        Self {
            generator: "pdcast gen-data".into(),
            generator_version: GENERATOR_VERSION,
            dataset: req.dataset.name().into(),
            seed: req.seed,
            height: req.height,
            width: req.width,
            frame_interval_s: req.dataset.frame_interval(),
            sequences,
            split_files: BTreeMap::new(),
            sidecars: Vec::new(),
            exact_depth: String::new(),
            classes: Vec::new(),
            notes: Vec::new(),
        }
    }

    /// Writes the manifest (the last file of a tree).
    pub fn write(&self, root: &Path) -> Result<PathBuf> {
        let path = root.join(MANIFEST);
        let text = serde_json::to_string_pretty(self).context("serialising the manifest")?;
        write_text(&path, &(text + "\n"))?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_encoding_and_timestamps() {
        assert_eq!(depth_u16(0.0), 0);
        assert_eq!(depth_u16(1.0), 256);
        assert_eq!(depth_u16(300.0), 0);
        assert_eq!(depth_u16(255.99), 65533);
        assert_eq!(
            timestamp("2013-05-28", 3_723_000_000_123),
            "2013-05-28 01:02:03.000000123"
        );
    }

    #[test]
    fn atomic_tree_leaves_nothing_on_failure() {
        let base = std::env::temp_dir().join(format!("pdcast-synth-out-{}", std::process::id()));
        let out = base.join("tree");
        let err = atomic_tree(&out, |tmp| {
            write_text(&tmp.join("a.txt"), "x")?;
            bail!("boom")
        });
        assert!(err.is_err());
        assert!(!out.exists());
        assert_eq!(std::fs::read_dir(&base).unwrap().count(), 0);
        atomic_tree(&out, |tmp| write_text(&tmp.join("a.txt"), "x")).unwrap();
        assert!(out.join("a.txt").exists());
        assert!(atomic_tree(&out, |_| Ok(()))
            .unwrap_err()
            .to_string()
            .contains("--out"));
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn parallel_reports_the_first_failing_job() {
        let r = parallel(
            50,
            4,
            |i| if i % 7 == 3 { bail!("job {i}") } else { Ok(()) },
        );
        assert_eq!(r.unwrap_err().to_string(), "job 3");
        assert!(parallel(10, 3, |_| Ok(())).is_ok());
    }
}
