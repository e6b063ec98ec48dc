//! KITTI raw reader with Eigen split files (Monodepth2 @b676244 `datasets/kitti_dataset.py`,
//! `kitti_utils.py`, `splits/`; docs/datasets.md).
//!
//! Layout: `<root>/<date>/<date>_drive_<NNNN>_sync/image_0{2,3}/data/{frame:010}.{png,jpg}`,
//! `…/velodyne_points/data/{frame:010}.bin`, per date `calib_cam_to_cam.txt` and
//! `calib_velo_to_cam.txt`. Split lines `<date>/<drive> <frame> <l|r>`; default files
//! `splits/eigen_zhou/{train,val}_files.txt` and `splits/eigen/test_files.txt` under the root.
//! Each entry is the anchor t (last observed frame), or with `entry_frame: target` the frame at the
//! largest horizon (t = entry − max Δ); entries without all needed frames are dropped.
//! Depth follows `generate_depth_map` (x ≥ 0, round − 1, minimum per pixel, velodyne-x depth for
//! the Eigen GT); there are no panoptic labels.
use anyhow::{anyhow, bail, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::augment::{resize_image, scale_intrinsics};
use super::calib::KittiRawCalib;
use super::io::{frame_path, list_frames, read_rgb8, read_text};
use super::lidar::{PixelRule, Projector};
use super::reader::{Reader, ReaderOptions};
use super::sample::{Clip, IndexStats, NativeGt};
use crate::data::config::DatasetKind;

/// One Eigen split line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EigenEntry {
    /// `<date>/<date>_drive_<NNNN>_sync`
    pub drive: String,
    pub frame: i64,
    /// 2 (`l`) or 3 (`r`)
    pub cam: u8,
}

impl EigenEntry {
    pub fn date(&self) -> &str {
        self.drive.split('/').next().unwrap_or("")
    }
}

pub fn parse_split_line(line: &str) -> Result<EigenEntry> {
    let f: Vec<&str> = line.split_whitespace().collect();
    if f.len() != 3 {
        bail!(
            "expected `<date>/<drive> <frame> <l|r>`, found {} fields",
            f.len()
        );
    }
    let frame = f[1]
        .parse::<i64>()
        .map_err(|_| anyhow!("bad frame number {:?}", f[1]))?;
    let cam = match f[2] {
        "l" => 2,
        "r" => 3,
        s => bail!("side must be l or r, found {s:?}"),
    };
    if f[0].split('/').count() != 2 || f[0].split('/').any(|p| p.is_empty()) {
        bail!("drive {:?} is not <date>/<drive>", f[0]);
    }
    Ok(EigenEntry {
        drive: f[0].to_string(),
        frame,
        cam,
    })
}

/// Default split list of a split name.
pub fn split_file(root: &Path, split: &str, split_file: &str) -> PathBuf {
    if !split_file.is_empty() {
        root.join(split_file)
    } else if split == "test" {
        root.join("splits/eigen/test_files.txt")
    } else {
        root.join("splits/eigen_zhou")
            .join(format!("{split}_files.txt"))
    }
}

pub fn read_split(file: &Path) -> Result<(Vec<EigenEntry>, Vec<String>)> {
    let text = read_text(file)?;
    let (mut entries, mut bad) = (Vec::new(), Vec::new());
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match parse_split_line(line) {
            Ok(e) => entries.push(e),
            Err(e) => bad.push(format!("{} line {}: {e}", file.display(), n + 1)),
        }
    }
    Ok((entries, bad))
}

pub fn image_dir(root: &Path, drive: &str, cam: u8) -> PathBuf {
    root.join(drive).join(format!("image_0{cam}/data"))
}

pub fn velodyne_dir(root: &Path, drive: &str) -> PathBuf {
    root.join(drive).join("velodyne_points/data")
}

/// Frames of a camera folder and their extension (PNG, or JPG as Monodepth2 re-encodes them).
pub fn list_images(dir: &Path) -> Result<(BTreeSet<i64>, &'static str)> {
    let png = list_frames(dir, "png")?;
    if !png.is_empty() {
        return Ok((png, "png"));
    }
    Ok((list_frames(dir, "jpg")?, "jpg"))
}

struct Drive {
    drive: String,
    cam: u8,
    ext: &'static str,
    calib: usize,
}

pub struct KittiRaw {
    root: PathBuf,
    opts: ReaderOptions,
    calibs: Vec<(KittiRawCalib, Projector)>,
    drives: Vec<Drive>,
    samples: Vec<(usize, i64)>,
    stats: IndexStats,
}

impl KittiRaw {
    pub fn open(
        root: &Path,
        split: &str,
        split_file_cfg: &str,
        opts: ReaderOptions,
    ) -> Result<Self> {
        let list = split_file(root, split, split_file_cfg);
        let (entries, bad) = read_split(&list)?;
        if let Some(first) = bad.first() {
            bail!(
                "{first} (and {} more bad lines; run pdcast check-data)",
                bad.len() - 1
            );
        }
        let mut calib_ix: BTreeMap<(String, u8), usize> = BTreeMap::new();
        let mut calibs = Vec::new();
        // (drive, camera) → (drive index, image frames, LiDAR frames)
        type Frames = (usize, BTreeSet<i64>, BTreeSet<i64>);
        let mut drive_ix: BTreeMap<(String, u8), Frames> = BTreeMap::new();
        let mut drives = Vec::new();
        let mut cands: Vec<Vec<i64>> = Vec::new();
        for e in &entries {
            let ck = (e.date().to_string(), e.cam);
            if !calib_ix.contains_key(&ck) {
                let c = KittiRawCalib::load(&root.join(e.date()), e.cam)?;
                let proj = Projector {
                    velo_to_image: c.velo_to_image(),
                    native: c.size,
                    feed: opts.feed,
                    rule: PixelRule::Monodepth2 {
                        velodyne_x_depth: opts.velodyne_x_depth,
                    },
                    max_depth: opts.max_depth,
                };
                calib_ix.insert(ck.clone(), calibs.len());
                calibs.push((c, proj));
            }
            let dk = (e.drive.clone(), e.cam);
            if !drive_ix.contains_key(&dk) {
                let (images, ext) = list_images(&image_dir(root, &e.drive, e.cam))?;
                super::io::warn_gaps(&image_dir(root, &e.drive, e.cam), &images, ext);
                let lidar = list_frames(&velodyne_dir(root, &e.drive), "bin")?;
                drive_ix.insert(dk.clone(), (drives.len(), images, lidar));
                drives.push(Drive {
                    drive: e.drive.clone(),
                    cam: e.cam,
                    ext,
                    calib: calib_ix[&ck],
                });
                cands.push(Vec::new());
            }
            cands[drive_ix[&dk].0].push(e.frame - opts.entry_shift);
        }
        let mut stats = IndexStats::default();
        let mut samples = Vec::new();
        for (di, images, lidar) in drive_ix.values() {
            let anchors = opts.plan.anchors(
                cands[*di].iter().copied(),
                images,
                None,
                Some(lidar),
                &mut stats,
            );
            samples.extend(anchors.into_iter().map(|t| (*di, t)));
        }
        samples.sort_unstable();
        let samples = samples
            .into_iter()
            .step_by(opts.sample_stride.max(1))
            .collect();
        Ok(Self {
            root: root.to_path_buf(),
            opts,
            calibs,
            drives,
            samples,
            stats,
        })
    }
}

impl Reader for KittiRaw {
    fn kind(&self) -> DatasetKind {
        DatasetKind::KittiRaw
    }

    fn len(&self) -> usize {
        self.samples.len()
    }

    fn name(&self, i: usize) -> String {
        let (d, t) = self.samples[i];
        format!(
            "kitti-raw/{}/image_0{}/{t:010}",
            self.drives[d].drive, self.drives[d].cam
        )
    }

    fn stats(&self) -> IndexStats {
        self.stats
    }

    fn load(&self, i: usize) -> Result<Clip> {
        let (di, t) = *self
            .samples
            .get(i)
            .ok_or_else(|| anyhow!("kitti-raw: sample {i} out of range"))?;
        let d = &self.drives[di];
        let (calib, proj) = &self.calibs[d.calib];
        let native = calib.size;
        let dir = image_dir(&self.root, &d.drive, d.cam);
        let mut images = Vec::new();
        for o in &self.opts.plan.offsets {
            let p = frame_path(&dir, t + o, d.ext);
            let img = read_rgb8(&p)?;
            if (img.height, img.width) != native {
                bail!(
                    "{}: image is {}x{} but calib_cam_to_cam.txt S_rect_0{} says {}x{}",
                    p.display(),
                    img.width,
                    img.height,
                    d.cam,
                    native.1,
                    native.0
                );
            }
            images.push(resize_image(&img.data, native, 3, self.opts.feed));
        }
        let vdir = velodyne_dir(&self.root, &d.drive);
        let horizons = &self.opts.plan.horizons;
        let scan = |h: &i64| frame_path(&vdir, t + h, "bin");
        let depth = horizons
            .iter()
            .map(|h| self.opts.cache.depth(&scan(h), proj))
            .collect::<Result<Vec<_>>>()?;
        let mut native_gt = Vec::new();
        if self.opts.native_gt {
            // Monodepth2's `generate_depth_map` at the image's own size: no pooling to the feed
            let at_native = proj.at_native();
            for h in horizons {
                native_gt.push(NativeGt {
                    size: native,
                    labels: None,
                    depth: self.opts.cache.depth(&scan(h), &at_native)?,
                });
            }
        }
        let target_names = horizons
            .iter()
            .map(|h| format!("kitti-raw/{}/image_0{}/{:010}", d.drive, d.cam, t + h))
            .collect();
        Ok(Clip {
            height: self.opts.feed.0,
            width: self.opts.feed.1,
            native,
            images,
            labels: vec![None; self.opts.plan.horizons.len()],
            depth,
            target_names,
            native_gt,
            intrinsics: scale_intrinsics(calib.intrinsics(), native, self.opts.feed),
            cam_to_world: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_lines() {
        let e = parse_split_line("2011_09_26/2011_09_26_drive_0002_sync 69 l").unwrap();
        assert_eq!((e.date(), e.frame, e.cam), ("2011_09_26", 69, 2));
        assert!(parse_split_line("2011_09_26/x 69 m").is_err());
        assert!(parse_split_line("2011_09_26 69 l").is_err());
        assert!(parse_split_line("a/b six l").is_err());
    }
}
