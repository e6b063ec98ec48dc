//! KITTI-360 reader (KITTI-360 documentation page; kitti360Scripts @40ee015, CoDEPS @555c306
//! `datasets/kitti_360.py`; docs/datasets.md).
//!
//! Layout read (root = `KITTI-360/`):
//! - `calibration/perspective.txt` (P_rect_00, R_rect_00, S_rect_00), `calib_cam_to_velo.txt`,
//!   `calib_cam_to_pose.txt`;
//! - `data_2d_semantics/train/2013_05_28_drive_{split}_frames.txt`: `<rgb> <semantic>` per line;
//! - `data_2d_raw/<seq>/image_00/data_rect/{frame:010}.png` (8-bit RGB);
//! - `data_2d_semantics/train/<seq>/image_00/{semantic,instance}/{frame:010}.png` (8-bit label
//!   id; 16-bit `semanticId*1000 + instanceId` on every pixel, instanceId 0 off instances, as
//!   the released PNGs and the official viewer have it (kitti360Scripts issue #5));
//! - `data_3d_raw/<seq>/velodyne_points/data/{frame:010}.bin`; `data_poses/<seq>/poses.txt`.
//!
//! Thing pixels with instanceId 0 (also a plain id < 1000, an older encoding) are crowd
//! (Cityscapes convention; CoDEPS merges them into one instance instead). Split entries are the labelled frames; an anchor t is kept when
//! every t+Δ is labelled and every needed image and target LiDAR scan exists.
use anyhow::{anyhow, bail, Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::augment::{resize_image, scale_intrinsics};
use super::calib::{mat_inv, mat_mul, parse_poses, Kitti360Calib, Mat4};
use super::io::{frame_path, list_frames, read_gray16, read_gray8, read_rgb8, read_text};
use super::lidar::{PixelRule, Projector};
use super::reader::{Reader, ReaderOptions};
use super::sample::{Clip, IndexStats, Labels, NativeGt};
use crate::data::config::DatasetKind;

/// One split line: sequence, frame, rgb and semantic paths (relative to root).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitEntry {
    pub seq: String,
    pub frame: i64,
    pub rgb: PathBuf,
    pub semantic: Option<PathBuf>,
}

impl SplitEntry {
    /// `…/semantic/<f>.png` → `…/instance/<f>.png` (the official eval's rule).
    pub fn instance(&self) -> Option<PathBuf> {
        let sem = self.semantic.as_ref()?;
        Some(
            sem.parent()?
                .parent()?
                .join("instance")
                .join(sem.file_name()?),
        )
    }
}

/// Default split list of a split name.
pub fn split_file(root: &Path, split: &str, split_file: &str) -> PathBuf {
    if split_file.is_empty() {
        root.join("data_2d_semantics/train")
            .join(format!("2013_05_28_drive_{split}_frames.txt"))
    } else {
        root.join(split_file)
    }
}

/// Parse one split line; errors say what is wrong with it.
pub fn parse_split_line(line: &str) -> Result<SplitEntry> {
    let mut parts = line.split_whitespace();
    let rgb = parts.next().ok_or_else(|| anyhow!("empty line"))?;
    let semantic = parts.next().map(PathBuf::from);
    if parts.next().is_some() {
        bail!("expected `<rgb> <semantic>`, found more fields");
    }
    let rgb = PathBuf::from(rgb);
    let comps: Vec<&str> = rgb.iter().filter_map(|c| c.to_str()).collect();
    let ok = comps.len() == 5
        && comps[0] == "data_2d_raw"
        && comps[2] == "image_00"
        && comps[3] == "data_rect";
    let frame = Path::new(comps.last().copied().unwrap_or(""))
        .file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.parse::<i64>().ok());
    match (ok, frame) {
        (true, Some(frame)) => Ok(SplitEntry {
            seq: comps[1].to_string(),
            frame,
            rgb,
            semantic,
        }),
        _ => bail!(
            "rgb path {} is not data_2d_raw/<seq>/image_00/data_rect/<frame>.png",
            rgb.display()
        ),
    }
}

/// Read a split file: entries and the problems of its bad lines (line numbers are 1-based).
pub fn read_split(file: &Path) -> Result<(Vec<SplitEntry>, Vec<String>)> {
    let text = read_text(file).context("KITTI-360 split list")?;
    let mut entries = Vec::new();
    let mut bad = Vec::new();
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

pub fn image_dir(root: &Path, seq: &str) -> PathBuf {
    root.join("data_2d_raw")
        .join(seq)
        .join("image_00/data_rect")
}

pub fn velodyne_dir(root: &Path, seq: &str) -> PathBuf {
    root.join("data_3d_raw")
        .join(seq)
        .join("velodyne_points/data")
}

pub fn poses_file(root: &Path, seq: &str) -> PathBuf {
    root.join("data_poses").join(seq).join("poses.txt")
}

struct Sequence {
    name: String,
    /// frame → (semantic, instance) absolute paths
    labels: BTreeMap<i64, (PathBuf, PathBuf)>,
    poses: Option<BTreeMap<i64, Mat4>>,
}

/// The KITTI-360 reader of one split.
pub struct Kitti360 {
    root: PathBuf,
    opts: ReaderOptions,
    calib: Kitti360Calib,
    native: (usize, usize),
    proj: Projector,
    seqs: Vec<Sequence>,
    samples: Vec<(usize, i64)>,
    stats: IndexStats,
}

impl Kitti360 {
    pub fn open(
        root: &Path,
        split: &str,
        split_file_cfg: &str,
        opts: ReaderOptions,
    ) -> Result<Self> {
        let calib = Kitti360Calib::load(&root.join("calibration"))?;
        let list = split_file(root, split, split_file_cfg);
        let (entries, bad) = read_split(&list)?;
        if let Some(first) = bad.first() {
            bail!(
                "{first} (and {} more bad lines; run pdcast check-data)",
                bad.len() - 1
            );
        }
        let native = match calib.size {
            Some(s) => s,
            None => {
                let first = entries
                    .first()
                    .ok_or_else(|| anyhow!("{}: no entries", list.display()))?;
                let p = root.join(&first.rgb);
                let (w, h) = image::image_dimensions(&p)
                    .with_context(|| format!("{}: cannot read image size", p.display()))?;
                (h as usize, w as usize)
            }
        };
        super::calib::check_intrinsics(calib.intrinsics(), Some(native)).map_err(|e| {
            anyhow!(
                "calibration {}: key P_rect_00: {e}",
                root.join("calibration/perspective.txt").display()
            )
        })?;
        let proj = Projector {
            velo_to_image: calib.velo_to_image(),
            native,
            feed: opts.feed,
            rule: PixelRule::Kitti360,
            max_depth: opts.max_depth,
        };
        let mut by_seq: BTreeMap<String, BTreeMap<i64, (PathBuf, PathBuf)>> = BTreeMap::new();
        for e in &entries {
            if let (Some(sem), Some(inst)) = (&e.semantic, e.instance()) {
                by_seq
                    .entry(e.seq.clone())
                    .or_default()
                    .insert(e.frame, (root.join(sem), root.join(inst)));
            }
        }
        let mut stats = IndexStats::default();
        let (mut seqs, mut samples) = (Vec::new(), Vec::new());
        for (name, labels) in by_seq {
            let images = list_frames(&image_dir(root, &name), "png")?;
            super::io::warn_gaps(&image_dir(root, &name), &images, "png");
            let lidar = list_frames(&velodyne_dir(root, &name), "bin")?;
            let labelled: BTreeSet<i64> = labels.keys().copied().collect();
            let h0 = opts.plan.horizons.iter().copied().min().unwrap_or(0);
            let cands = labelled.iter().map(|f| f - h0);
            let anchors =
                opts.plan
                    .anchors(cands, &images, Some(&labelled), Some(&lidar), &mut stats);
            let pf = poses_file(root, &name);
            let poses = if pf.exists() {
                Some(parse_poses(&pf, &read_text(&pf)?)?)
            } else {
                None
            };
            let si = seqs.len();
            samples.extend(
                anchors
                    .into_iter()
                    .step_by(opts.sample_stride.max(1))
                    .map(|t| (si, t)),
            );
            seqs.push(Sequence {
                name,
                labels,
                poses,
            });
        }
        Ok(Self {
            root: root.to_path_buf(),
            opts,
            calib,
            native,
            proj,
            seqs,
            samples,
            stats,
        })
    }

    fn check_size(&self, p: &Path, h: usize, w: usize) -> Result<()> {
        if (h, w) != self.native {
            bail!(
                "{}: image is {w}x{h} but calibration/perspective.txt S_rect_00 says {}x{}",
                p.display(),
                self.native.1,
                self.native.0
            );
        }
        Ok(())
    }

    fn labels(&self, sem: &Path, inst: &Path) -> Result<Labels> {
        let s = read_gray8(sem)?;
        self.check_size(sem, s.height, s.width)?;
        let i = read_gray16(inst)?;
        self.check_size(inst, i.height, i.width)?;
        crate::data::labels::warn_unknown_raw_ids(sem, &s.data);
        let lut = self.opts.labels.raw_id_table();
        let semantic: Vec<u8> = s.data.iter().map(|&v| lut[v as usize]).collect();
        let instance: Vec<u32> = semantic
            .iter()
            .zip(&i.data)
            .map(|(&t, &v)| {
                if v % 1000 != 0 && v >= 1000 && self.opts.labels.is_thing(t) {
                    v as u32
                } else {
                    0
                }
            })
            .collect();
        Ok(Labels { semantic, instance })
    }

    /// Rectified cam0 → world = pose · cam_to_pose · inv(R_rect) (kitti360Scripts project.py).
    fn cam_to_world(&self, seq: &Sequence, t: i64) -> Option<Vec<Mat4>> {
        let (poses, c2p) = (seq.poses.as_ref()?, self.calib.cam_to_pose.as_ref()?);
        let unrect = mat_inv(&self.calib.r_rect)?;
        self.opts
            .plan
            .offsets
            .iter()
            .map(|o| {
                poses
                    .get(&(t + o))
                    .map(|p| mat_mul(p, &mat_mul(c2p, &unrect)))
            })
            .collect()
    }
}

impl Reader for Kitti360 {
    fn kind(&self) -> DatasetKind {
        DatasetKind::Kitti360
    }

    fn len(&self) -> usize {
        self.samples.len()
    }

    fn name(&self, i: usize) -> String {
        let (s, t) = self.samples[i];
        format!("kitti360/{}/{t:010}", self.seqs[s].name)
    }

    fn stats(&self) -> IndexStats {
        self.stats
    }

    fn load(&self, i: usize) -> Result<Clip> {
        let (si, t) = *self
            .samples
            .get(i)
            .ok_or_else(|| anyhow!("kitti360: sample {i} out of range"))?;
        let seq = &self.seqs[si];
        let plan = &self.opts.plan;
        let dir = image_dir(&self.root, &seq.name);
        let mut images = Vec::with_capacity(plan.offsets.len());
        for o in &plan.offsets {
            let p = frame_path(&dir, t + o, "png");
            let img = read_rgb8(&p)?;
            self.check_size(&p, img.height, img.width)?;
            images.push(resize_image(&img.data, self.native, 3, self.opts.feed));
        }
        let (mut labels, mut depth, mut names, mut native_gt) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let at_native = self.opts.native_gt.then(|| self.proj.at_native());
        for h in &plan.horizons {
            let (sem, inst) = seq.labels.get(&(t + h)).ok_or_else(|| {
                anyhow!("kitti360 {}: frame {} has no label entry", seq.name, t + h)
            })?;
            let l = self.labels(sem, inst)?;
            labels.push(Some(l.resized(self.native, self.opts.feed)));
            let scan = frame_path(&velodyne_dir(&self.root, &seq.name), t + h, "bin");
            depth.push(self.opts.cache.depth(&scan, &self.proj)?);
            names.push(format!("kitti360/{}/{:010}", seq.name, t + h));
            if let Some(p) = &at_native {
                native_gt.push(NativeGt {
                    size: self.native,
                    labels: Some(l),
                    depth: self.opts.cache.depth(&scan, p)?,
                });
            }
        }
        Ok(Clip {
            height: self.opts.feed.0,
            width: self.opts.feed.1,
            native: self.native,
            images,
            labels,
            depth,
            target_names: names,
            native_gt,
            intrinsics: scale_intrinsics(self.calib.intrinsics(), self.native, self.opts.feed),
            cam_to_world: self.cam_to_world(seq, t),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_lines() {
        let e = parse_split_line(
            "data_2d_raw/2013_05_28_drive_0000_sync/image_00/data_rect/0000000250.png data_2d_semantics/train/2013_05_28_drive_0000_sync/image_00/semantic/0000000250.png",
        )
        .unwrap();
        assert_eq!(
            (e.seq.as_str(), e.frame),
            ("2013_05_28_drive_0000_sync", 250)
        );
        assert_eq!(e.instance().unwrap(), PathBuf::from("data_2d_semantics/train/2013_05_28_drive_0000_sync/image_00/instance/0000000250.png"));
        assert!(parse_split_line("data_2d_raw/x/image_00/0000.png").is_err());
        assert!(parse_split_line("data_2d_raw/s/image_00/data_rect/abc.png").is_err());
        assert!(parse_split_line("a b c").is_err());
    }
}
