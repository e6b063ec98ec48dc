//! Cityscapes-DVPS reader (ViP-DeepLab `cityscapes-dvps/`, deeplab2 `data/build_dvps_data.py`;
//! docs/datasets.md).
//!
//! Layout: `video_sequence/{split}/{S:06}_{F:06}_{city}_{seq:06}_{frame:06}_{suffix}.png` with
//! suffix `leftImg8bit` (8-bit RGB), `gtFine_instanceTrainIds` (16-bit, cityscapes19
//! trainId·1000 plus instance, void 32000, instance numbers from 0) and `depth` (16-bit,
//! metres·256, 0 invalid).
//! Frames are grouped by S and ordered by F; F is the frame index within the 6-frame sequence,
//! so horizons count DVPS frames (5 Cityscapes frames each). No calibration ships with the
//! layout: with `camera_dir` (Cityscapes' `camera/` folder) each sequence takes the intrinsics
//! of its snippet's `{city}_{cityseq}_*_camera.json` (else of any file of its city), otherwise
//! `intrinsics` (config) serve every city. Both are given for 1024×2048 and scaled to the tree's
//! native size by the plain size ratio (as `pdcast gen-data` renders downscaled trees; 1 for
//! real trees).
use anyhow::{anyhow, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::augment::{resize_image, resize_nearest, scale_intrinsics};
use super::cityscapes as cs;
use super::io::{check_size, read_gray16, read_rgb8};
use super::labels::{LABEL_DIVISOR, VOID_PANOPTIC};
use super::reader::{Reader, ReaderOptions};
use super::sample::{Clip, IndexStats, Labels, NativeGt};
use crate::data::config::DatasetKind;

/// The native size the configured intrinsics refer to (Cityscapes full resolution).
pub const CITYSCAPES_SIZE: (usize, usize) = (1024, 2048);

pub const SUFFIX_IMAGE: &str = "_leftImg8bit.png";
pub const SUFFIX_PANOPTIC: &str = "_gtFine_instanceTrainIds.png";
pub const SUFFIX_DEPTH: &str = "_depth.png";

/// Files of one DVPS frame: the shared stem `{S}_{F}_{city}_{seq}_{frame}` and which exist.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DvpsFrame {
    pub stem: String,
    pub image: bool,
    pub panoptic: bool,
    pub depth: bool,
}

/// Sequence number S → frame number F → files.
pub type DvpsTree = BTreeMap<u64, BTreeMap<i64, DvpsFrame>>;

/// Sequences (by S) → frames (by F) of a split folder, and names that fit no pattern.
pub fn scan_split(dir: &Path) -> Result<(DvpsTree, Vec<String>)> {
    let rd = std::fs::read_dir(dir).map_err(|e| {
        anyhow!(
            "{}: cannot list Cityscapes-DVPS split folder: {e}",
            dir.display()
        )
    })?;
    let mut seqs: BTreeMap<u64, BTreeMap<i64, DvpsFrame>> = BTreeMap::new();
    let mut odd = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| anyhow!("{}: cannot list: {e}", dir.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some((stem, which)) = [SUFFIX_IMAGE, SUFFIX_PANOPTIC, SUFFIX_DEPTH]
            .iter()
            .enumerate()
            .find_map(|(k, s)| name.strip_suffix(s).map(|st| (st, k)))
        else {
            if name.ends_with(".png") {
                odd.push(name);
            }
            continue;
        };
        let mut f = stem.splitn(3, '_');
        let (s, fr) = (
            f.next().and_then(|v| v.parse::<u64>().ok()),
            f.next().and_then(|v| v.parse::<i64>().ok()),
        );
        let (Some(s), Some(fr), Some(_)) = (s, fr, f.next()) else {
            odd.push(name);
            continue;
        };
        let fe = seqs
            .entry(s)
            .or_default()
            .entry(fr)
            .or_insert_with(|| DvpsFrame {
                stem: stem.to_string(),
                ..Default::default()
            });
        match which {
            0 => fe.image = true,
            1 => fe.panoptic = true,
            _ => fe.depth = true,
        }
    }
    Ok((seqs, odd))
}

/// Split folder of a split name (`split_file` overrides it with a folder relative to root).
pub fn split_dir(root: &Path, split: &str, split_file: &str) -> PathBuf {
    if split_file.is_empty() {
        root.join("video_sequence").join(split)
    } else {
        root.join(split_file)
    }
}

/// Camera files under a Cityscapes `camera/` folder: by (city, seq) and by city, first by name.
struct CameraIndex {
    by_seq: BTreeMap<(String, String), PathBuf>,
    by_city: BTreeMap<String, PathBuf>,
}

impl CameraIndex {
    fn scan(dir: &Path) -> Result<Self> {
        let (mut by_seq, mut by_city) = (BTreeMap::new(), BTreeMap::new());
        let rd = std::fs::read_dir(dir).map_err(|e| {
            anyhow!(
                "{}: cannot list camera folder (data.camera_dir): {e}",
                dir.display()
            )
        })?;
        let mut splits: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        splits.sort();
        for split in splits.into_iter().filter(|p| p.is_dir()) {
            let (found, _) = cs::scan(&split, "_camera.json")?;
            for e in found {
                let p = split.join(&e.city).join(format!(
                    "{}_camera.json",
                    cs::stem(&e.city, &e.seq, e.frame)
                ));
                by_city.entry(e.city.clone()).or_insert_with(|| p.clone());
                by_seq.entry((e.city, e.seq)).or_insert(p);
            }
        }
        Ok(Self { by_seq, by_city })
    }

    /// Intrinsics at 1024×2048 of the snippet `city`/`seq`.
    fn intrinsics(&self, dir: &Path, city: &str, seq: &str) -> Result<[f64; 4]> {
        let p = self
            .by_seq
            .get(&(city.to_string(), seq.to_string()))
            .or_else(|| self.by_city.get(city))
            .ok_or_else(|| {
                anyhow!(
                    "{}: no camera file for {city}_{seq} nor any of city {city} (data.camera_dir)",
                    dir.display()
                )
            })?;
        Ok(cs::read_camera(p)?.intrinsics)
    }
}

/// (city, cityseq) of a stem `{S}_{F}_{city}_{seq}_{frame}`.
fn city_seq(stem: &str) -> Option<(String, String)> {
    let rest = stem.splitn(3, '_').nth(2)?;
    let e = cs::parse_stem(rest)?;
    Some((e.city, e.seq))
}

pub struct CityscapesDvps {
    dir: PathBuf,
    opts: ReaderOptions,
    native: (usize, usize),
    /// per sequence: native intrinsics
    intrinsics: Vec<[f64; 4]>,
    /// per sequence: (S, F → stem)
    seqs: Vec<(u64, BTreeMap<i64, String>)>,
    samples: Vec<(usize, i64)>,
    stats: IndexStats,
}

impl CityscapesDvps {
    pub fn open(
        root: &Path,
        split: &str,
        split_file: &str,
        intrinsics: [f64; 4],
        opts: ReaderOptions,
    ) -> Result<Self> {
        let dir = split_dir(root, split, split_file);
        let (all, _) = scan_split(&dir)?;
        let first = all
            .values()
            .flat_map(|s| s.values())
            .find(|f| f.image)
            .ok_or_else(|| anyhow!("{}: no *{SUFFIX_IMAGE} files", dir.display()))?;
        let p = dir.join(format!("{}{SUFFIX_IMAGE}", first.stem));
        let (w, h) = image::image_dimensions(&p)
            .map_err(|e| anyhow!("{}: cannot read image size: {e}", p.display()))?;
        let native = (h as usize, w as usize);
        let cameras = if opts.camera_dir.is_empty() {
            None
        } else {
            let d = root.join(&opts.camera_dir);
            Some((CameraIndex::scan(&d)?, d))
        };
        let mut per_seq = Vec::new();
        let mut stats = IndexStats::default();
        let (mut seqs, mut samples) = (Vec::new(), Vec::new());
        for (s, frames) in all {
            let set = |f: fn(&DvpsFrame) -> bool| {
                frames
                    .iter()
                    .filter(|(_, v)| f(v))
                    .map(|(k, _)| *k)
                    .collect::<BTreeSet<i64>>()
            };
            let (images, labelled, depth) =
                (set(|f| f.image), set(|f| f.panoptic), set(|f| f.depth));
            let anchors = opts.plan.anchors(
                images.iter().copied(),
                &images,
                Some(&labelled),
                Some(&depth),
                &mut stats,
            );
            let si = seqs.len();
            let k = match &cameras {
                None => intrinsics,
                Some((idx, d)) => {
                    let stem = frames
                        .values()
                        .next()
                        .map(|f| f.stem.as_str())
                        .unwrap_or("");
                    let (city, seq) = city_seq(stem).ok_or_else(|| {
                        anyhow!(
                            "{}: {stem}: no city and sequence in the name",
                            dir.display()
                        )
                    })?;
                    idx.intrinsics(d, &city, &seq)?
                }
            };
            // plain ratio, as `pdcast gen-data` renders downscaled trees (1 for real DVPS trees)
            per_seq.push(cs::to_native(k, native));
            samples.extend(
                anchors
                    .into_iter()
                    .step_by(opts.sample_stride.max(1))
                    .map(|t| (si, t)),
            );
            seqs.push((s, frames.into_iter().map(|(k, v)| (k, v.stem)).collect()));
        }
        Ok(Self {
            dir,
            opts,
            native,
            intrinsics: per_seq,
            seqs,
            samples,
            stats,
        })
    }

    fn path(&self, si: usize, f: i64, suffix: &str) -> Result<PathBuf> {
        let stem = self.seqs[si].1.get(&f).ok_or_else(|| {
            anyhow!(
                "{}: sequence {:06} has no frame {f:06}",
                self.dir.display(),
                self.seqs[si].0
            )
        })?;
        Ok(self.dir.join(format!("{stem}{suffix}")))
    }

    fn check_size(&self, p: &Path, h: usize, w: usize) -> Result<()> {
        check_size(p, (h, w), self.native)
    }

    /// class·1000+instance → (label-set trainId, instance key); key = value + 1 so that the
    /// first instance (number 0) is not mistaken for "no instance".
    /// `cityscapes-dvps/<file stem>` of frame `t` of sequence `si`.
    fn frame_name(&self, si: usize, t: i64) -> String {
        format!(
            "cityscapes-dvps/{}",
            self.seqs[si].1.get(&t).map(String::as_str).unwrap_or("?")
        )
    }

    fn decode_panoptic(&self, raw: &[u16]) -> Labels {
        let ls = self.opts.labels;
        let (mut semantic, mut instance) =
            (Vec::with_capacity(raw.len()), Vec::with_capacity(raw.len()));
        for &v in raw {
            let v = v as i32;
            let t = if v == VOID_PANOPTIC {
                255
            } else {
                ls.from_cityscapes19((v / LABEL_DIVISOR) as u32)
            };
            semantic.push(t);
            instance.push(if ls.is_thing(t) { v as u32 + 1 } else { 0 });
        }
        Labels { semantic, instance }
    }
}

impl Reader for CityscapesDvps {
    fn kind(&self) -> DatasetKind {
        DatasetKind::CityscapesDvps
    }

    fn len(&self) -> usize {
        self.samples.len()
    }

    fn name(&self, i: usize) -> String {
        let (si, t) = self.samples[i];
        self.frame_name(si, t)
    }

    fn stats(&self) -> IndexStats {
        self.stats
    }

    fn load(&self, i: usize) -> Result<Clip> {
        let (si, t) = *self
            .samples
            .get(i)
            .ok_or_else(|| anyhow!("cityscapes-dvps: sample {i} out of range"))?;
        let plan = &self.opts.plan;
        let feed = self.opts.feed;
        let mut images = Vec::with_capacity(plan.offsets.len());
        for o in &plan.offsets {
            let p = self.path(si, t + o, SUFFIX_IMAGE)?;
            let img = read_rgb8(&p)?;
            self.check_size(&p, img.height, img.width)?;
            images.push(resize_image(&img.data, self.native, 3, feed));
        }
        let (mut labels, mut depth, mut names, mut native_gt) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for h in &plan.horizons {
            let p = self.path(si, t + h, SUFFIX_PANOPTIC)?;
            let pan = read_gray16(&p)?;
            self.check_size(&p, pan.height, pan.width)?;
            let l = self.decode_panoptic(&pan.data);
            labels.push(Some(l.resized(self.native, feed)));
            let p = self.path(si, t + h, SUFFIX_DEPTH)?;
            let d = read_gray16(&p)?;
            self.check_size(&p, d.height, d.width)?;
            // every depth > 0 is GT, with no cap, as ViP-DeepLab's `eval_dvpq.py` masks it
            // (`data.max_depth` is the LiDAR readers' cap; the depth metrics apply eval's own
            // `--max-depth`, docs/metrics.md)
            let metres: Vec<f32> = d.data.iter().map(|&v| v as f32 / 256.0).collect();
            depth.push(resize_nearest(&metres, self.native, feed));
            names.push(self.frame_name(si, t + h));
            if self.opts.native_gt {
                native_gt.push(NativeGt {
                    size: self.native,
                    labels: Some(l),
                    depth: metres,
                });
            }
        }
        Ok(Clip {
            height: feed.0,
            width: feed.1,
            native: self.native,
            images,
            labels,
            depth,
            target_names: names,
            native_gt,
            intrinsics: scale_intrinsics(self.intrinsics[si], self.native, feed),
            cam_to_world: None,
        })
    }
}
