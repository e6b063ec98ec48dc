//! Cityscapes reader for panoptic forecasting (cityscapesScripts layout; protocol of Graber et
//! al., CVPR 2021; docs/datasets.md "Cityscapes").
//!
//! Layout under the root:
//! `leftImg8bit_sequence/{split}/{city}/{city}_{seq:06}_{frame:06}_leftImg8bit.png` (the 30-frame
//! snippets, 17 Hz), `gtFine/{split}/{city}/{city}_{seq}_{frame}_gtFine_{labelIds,instanceIds}.png`
//! on the annotated frame (snippet index 19: 8-bit label ids; 16-bit `id·1000 + k` with k from 0
//! on thing pixels with an instance, the plain id elsewhere and on crowd regions),
//! `camera/{split}/{city}/{city}_{seq}_{frame}_camera.json` (intrinsics fx, fy, u0, v0 and the
//! stereo baseline, given for 1024×2048) and, optionally, `disparity/{split}/{city}/…_disparity.png`
//! (16-bit, d = (p − 1)/256 px for p > 0) from which the depth of the annotated frame is
//! baseline·fx/d.
//!
//! A split entry is an annotated frame a. A plan step is `frame_stride` video frames (Graber et
//! al.: 3), so horizon Δ is Δ·stride frames ahead and the anchor of the entry is
//! t = a − shift·stride, with shift from `entry_frame`. Only the annotated frame has labels, so
//! every horizon of a dataset group must land on it: `entry_frame: each-target` gives one group
//! per horizon (t = a − Δ·stride: short term Δ = 1 reads 7, 10, 13, 16 → 19 with four past
//! frames, mid term Δ = 3 reads 1, 4, 7, 10 → 19).
use anyhow::{anyhow, bail, Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::augment::{resize_image, resize_nearest, scale_intrinsics};
use super::cityscapes_dvps::CITYSCAPES_SIZE;
use super::config::DatasetKind;
use super::io::{check_size, read_gray16, read_gray8, read_rgb8, read_text};
use super::labels::LABEL_DIVISOR;
use super::reader::{Reader, ReaderOptions};
use super::sample::{Clip, IndexStats, Labels, NativeGt};

/// Snippet index of the annotated frame (0-based; "the 20th frame").
pub const ANNOTATED_INDEX: i64 = 19;
/// Frames of a snippet.
pub const SNIPPET_FRAMES: i64 = 30;

/// A Cityscapes camera file's values: [fx, fy, u0, v0] at 1024×2048 and the baseline in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub intrinsics: [f64; 4],
    pub baseline: f64,
}

/// Parse a `*_camera.json` (cityscapesScripts: `intrinsic.{fx,fy,u0,v0}`, `extrinsic.baseline`).
pub fn read_camera(path: &Path) -> Result<Camera> {
    let text = read_text(path)?;
    let j: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| anyhow!("{}: not a camera JSON: {e}", path.display()))?;
    let num = |sec: &str, key: &str| {
        j.get(sec)
            .and_then(|s| s.get(key))
            .and_then(serde_json::Value::as_f64)
            .filter(|v| v.is_finite())
            .ok_or_else(|| anyhow!("{}: missing or non-numeric {sec}.{key}", path.display()))
    };
    let k = [
        num("intrinsic", "fx")?,
        num("intrinsic", "fy")?,
        num("intrinsic", "u0")?,
        num("intrinsic", "v0")?,
    ];
    // given at Cityscapes' full resolution, whatever the tree's image size
    super::calib::check_intrinsics(k, Some(CITYSCAPES_SIZE))
        .map_err(|e| anyhow!("{}: intrinsic fx, fy, u0, v0: {e}", path.display()))?;
    Ok(Camera {
        intrinsics: k,
        baseline: num("extrinsic", "baseline")?,
    })
}

/// Intrinsics given at 1024×2048 on an image of `native` (H, W): the plain size ratio (1 for
/// real trees; `pdcast gen-data` renders downscaled ones that way).
pub fn to_native(k: [f64; 4], native: (usize, usize)) -> [f64; 4] {
    let (sx, sy) = (
        native.1 as f64 / CITYSCAPES_SIZE.1 as f64,
        native.0 as f64 / CITYSCAPES_SIZE.0 as f64,
    );
    [k[0] * sx, k[1] * sy, k[2] * sx, k[3] * sy]
}

/// The `{city}_{seq}_{frame}` stem of a frame.
pub fn stem(city: &str, seq: &str, frame: i64) -> String {
    format!("{city}_{seq}_{frame:06}")
}

pub fn image_path(root: &Path, split: &str, city: &str, seq: &str, frame: i64) -> PathBuf {
    root.join("leftImg8bit_sequence")
        .join(split)
        .join(city)
        .join(format!("{}_leftImg8bit.png", stem(city, seq, frame)))
}

/// `gtFine/{split}/{city}/{stem}_gtFine_{what}.png`, what = labelIds | instanceIds.
pub fn gt_path(root: &Path, split: &str, city: &str, seq: &str, frame: i64, what: &str) -> PathBuf {
    root.join("gtFine")
        .join(split)
        .join(city)
        .join(format!("{}_gtFine_{what}.png", stem(city, seq, frame)))
}

pub fn camera_path(root: &Path, split: &str, city: &str, seq: &str, frame: i64) -> PathBuf {
    root.join("camera")
        .join(split)
        .join(city)
        .join(format!("{}_camera.json", stem(city, seq, frame)))
}

pub fn disparity_path(root: &Path, split: &str, city: &str, seq: &str, frame: i64) -> PathBuf {
    root.join("disparity")
        .join(split)
        .join(city)
        .join(format!("{}_disparity.png", stem(city, seq, frame)))
}

/// An annotated frame: city, sequence number (as written, 6 digits) and frame number.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Entry {
    pub city: String,
    pub seq: String,
    pub frame: i64,
}

/// Parse `{city}_{seq}_{frame}` (city names have no `_`).
pub fn parse_stem(stem: &str) -> Option<Entry> {
    let mut it = stem.rsplitn(3, '_');
    let frame = it.next()?.parse::<i64>().ok()?;
    let seq = it.next()?;
    let city = it.next()?;
    (seq.len() == 6 && seq.bytes().all(|b| b.is_ascii_digit()) && !city.is_empty()).then(|| Entry {
        city: city.to_string(),
        seq: seq.to_string(),
        frame,
    })
}

/// Files in `dir/*/` ending in `suffix`, as parsed stems; names that fit no stem are returned too.
pub fn scan(dir: &Path, suffix: &str) -> Result<(Vec<Entry>, Vec<PathBuf>)> {
    let list = |d: &Path| -> Result<Vec<PathBuf>> {
        let rd = std::fs::read_dir(d).map_err(|e| anyhow!("{}: cannot list: {e}", d.display()))?;
        let mut v = Vec::new();
        for e in rd {
            v.push(
                e.map_err(|e| anyhow!("{}: cannot list: {e}", d.display()))?
                    .path(),
            );
        }
        v.sort();
        Ok(v)
    };
    let (mut found, mut odd) = (Vec::new(), Vec::new());
    for city in list(dir)?.into_iter().filter(|p| p.is_dir()) {
        for f in list(&city)? {
            let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
            let Some(st) = name.as_deref().and_then(|n| n.strip_suffix(suffix)) else {
                continue;
            };
            match parse_stem(st) {
                Some(e) => found.push(e),
                None => odd.push(f),
            }
        }
    }
    found.sort();
    Ok((found, odd))
}

/// One sample: the entry, its anchor frame and its camera.
struct Item {
    entry: Entry,
    anchor: i64,
    camera: Camera,
    disparity: bool,
}

pub struct Cityscapes {
    root: PathBuf,
    split: String,
    opts: ReaderOptions,
    native: (usize, usize),
    items: Vec<Item>,
    stats: IndexStats,
}

impl Cityscapes {
    pub fn open(root: &Path, split: &str, opts: ReaderOptions) -> Result<Self> {
        let stride = opts.frame_stride.max(1) as i64;
        let shift = opts.entry_shift;
        if let Some(h) = opts.plan.horizons.iter().find(|&&h| h != shift) {
            bail!(
                "cityscapes: only the annotated frame of a snippet is labelled, but horizon {h} targets frame a{:+} (entry_frame gives anchor a−{}); use `entry_frame: each-target` (one batch group per horizon)",
                (h - shift) * stride,
                shift * stride
            );
        }
        let gt = root.join("gtFine").join(split);
        let (entries, _) = scan(&gt, "_gtFine_labelIds.png")
            .with_context(|| format!("cityscapes {split}: annotated frames"))?;
        if entries.is_empty() {
            bail!("{}: no */*_gtFine_labelIds.png", gt.display());
        }
        // the video frames on disk, per (city, seq)
        let seq_dir = root.join("leftImg8bit_sequence").join(split);
        let (frames, _) = scan(&seq_dir, "_leftImg8bit.png")
            .with_context(|| format!("cityscapes {split}: sequence frames"))?;
        let mut on_disk: BTreeMap<(String, String), BTreeSet<i64>> = BTreeMap::new();
        for f in frames {
            on_disk.entry((f.city, f.seq)).or_default().insert(f.frame);
        }
        let mut stats = IndexStats::default();
        let mut items = Vec::new();
        let mut native = None;
        for entry in entries.into_iter().step_by(opts.sample_stride.max(1)) {
            stats.candidates += 1;
            let anchor = entry.frame - shift * stride;
            let have = on_disk.get(&(entry.city.clone(), entry.seq.clone()));
            let absent = opts
                .plan
                .offsets
                .iter()
                .map(|o| anchor + o * stride)
                .find(|f| !have.is_some_and(|s| s.contains(f)));
            if let Some(f) = absent {
                // a frame outside the 30-frame snippet is the config's reach, not a defect
                let first = entry.frame - ANNOTATED_INDEX;
                if (first..first + SNIPPET_FRAMES).contains(&f) {
                    eprintln!(
                        "warning: {}: missing frame of the snippet of {}; sample skipped",
                        image_path(root, split, &entry.city, &entry.seq, f).display(),
                        stem(&entry.city, &entry.seq, entry.frame)
                    );
                }
                stats.missing_frames += 1;
                continue;
            }
            let cam = camera_path(root, split, &entry.city, &entry.seq, entry.frame);
            let camera = read_camera(&cam)?;
            if native.is_none() {
                let p = image_path(root, split, &entry.city, &entry.seq, anchor);
                let (w, h) = image::image_dimensions(&p)
                    .map_err(|e| anyhow!("{}: cannot read image size: {e}", p.display()))?;
                native = Some((h as usize, w as usize));
            }
            let disparity =
                disparity_path(root, split, &entry.city, &entry.seq, entry.frame).is_file();
            items.push(Item {
                entry,
                anchor,
                camera,
                disparity,
            });
        }
        Ok(Self {
            root: root.to_path_buf(),
            split: split.to_string(),
            opts,
            native: native.unwrap_or(CITYSCAPES_SIZE),
            items,
            stats,
        })
    }

    fn check_size(&self, p: &Path, h: usize, w: usize) -> Result<()> {
        check_size(p, (h, w), self.native)
    }

    /// Label ids → trainIds of the label set; instanceIds `id·1000 + k` → key id·1000 + k + 1 on
    /// thing pixels (k starts at 0), 0 elsewhere (a thing pixel without one is crowd).
    fn labels(&self, it: &Item) -> Result<Labels> {
        let e = &it.entry;
        let lp = gt_path(
            &self.root,
            &self.split,
            &e.city,
            &e.seq,
            e.frame,
            "labelIds",
        );
        let ip = gt_path(
            &self.root,
            &self.split,
            &e.city,
            &e.seq,
            e.frame,
            "instanceIds",
        );
        let (ids, inst) = (read_gray8(&lp)?, read_gray16(&ip)?);
        self.check_size(&lp, ids.height, ids.width)?;
        self.check_size(&ip, inst.height, inst.width)?;
        crate::data::labels::warn_unknown_raw_ids(&lp, &ids.data);
        let lut = self.opts.labels.raw_id_table();
        let semantic: Vec<u8> = ids.data.iter().map(|&v| lut[v as usize]).collect();
        let instance = semantic
            .iter()
            .zip(&inst.data)
            .map(|(&t, &v)| {
                let thing = self.opts.labels.is_thing(t) && v as i32 >= LABEL_DIVISOR;
                if thing {
                    v as u32 + 1
                } else {
                    0
                }
            })
            .collect();
        Ok(Labels { semantic, instance })
    }

    /// Depth of the annotated frame from its disparity (0 where none or beyond `max_depth`).
    fn depth(&self, it: &Item, fx: f64) -> Result<Vec<f32>> {
        let (h, w) = self.native;
        if !it.disparity {
            return Ok(vec![0.0; h * w]);
        }
        let e = &it.entry;
        let p = disparity_path(&self.root, &self.split, &e.city, &e.seq, e.frame);
        let d = read_gray16(&p)?;
        self.check_size(&p, d.height, d.width)?;
        let (bf, max) = (it.camera.baseline * fx, self.opts.max_depth);
        Ok(d.data
            .iter()
            .map(|&v| {
                let disp = (v as f64 - 1.0) / 256.0;
                let z = if v > 1 { bf / disp } else { 0.0 };
                if z > 0.0 && z < max {
                    z as f32
                } else {
                    0.0
                }
            })
            .collect())
    }
}

impl Reader for Cityscapes {
    fn kind(&self) -> DatasetKind {
        DatasetKind::Cityscapes
    }

    fn len(&self) -> usize {
        self.items.len()
    }

    fn name(&self, i: usize) -> String {
        self.items.get(i).map_or("cityscapes/?".into(), |it| {
            format!(
                "cityscapes/{}",
                stem(&it.entry.city, &it.entry.seq, it.anchor)
            )
        })
    }

    fn stats(&self) -> IndexStats {
        self.stats
    }

    fn load(&self, i: usize) -> Result<Clip> {
        let it = self
            .items
            .get(i)
            .ok_or_else(|| anyhow!("cityscapes: sample {i} out of range"))?;
        let (plan, feed) = (&self.opts.plan, self.opts.feed);
        let stride = self.opts.frame_stride.max(1) as i64;
        let e = &it.entry;
        let mut images = Vec::with_capacity(plan.offsets.len());
        for o in &plan.offsets {
            let p = image_path(
                &self.root,
                &self.split,
                &e.city,
                &e.seq,
                it.anchor + o * stride,
            );
            let img = read_rgb8(&p)?;
            self.check_size(&p, img.height, img.width)?;
            images.push(resize_image(&img.data, self.native, 3, feed));
        }
        let k = to_native(it.camera.intrinsics, self.native);
        let l = self.labels(it)?;
        let labels = l.resized(self.native, feed);
        let native_depth = self.depth(it, k[0])?;
        let depth = resize_nearest(&native_depth, self.native, feed);
        let n = plan.horizons.len();
        // only the annotated frame is labelled: every horizon targets it
        let name = format!("cityscapes/{}", stem(&e.city, &e.seq, e.frame));
        let native_gt = if self.opts.native_gt {
            let g = NativeGt {
                size: self.native,
                labels: Some(l),
                depth: native_depth,
            };
            vec![g; n]
        } else {
            Vec::new()
        };
        Ok(Clip {
            height: feed.0,
            width: feed.1,
            native: self.native,
            images,
            labels: vec![Some(labels); n],
            depth: vec![depth; n],
            target_names: vec![name; n],
            native_gt,
            intrinsics: scale_intrinsics(k, self.native, feed),
            cam_to_world: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stems_parse_and_print() {
        let e = parse_stem("frankfurt_000001_000019").unwrap();
        assert_eq!(
            (e.city.as_str(), e.seq.as_str(), e.frame),
            ("frankfurt", "000001", 19)
        );
        assert_eq!(stem(&e.city, &e.seq, 7), "frankfurt_000001_000007");
        assert!(parse_stem("frankfurt_1_19").is_none());
        assert!(parse_stem("000001_000019").is_none());
        let k = to_native([2000.0, 2000.0, 1000.0, 500.0], (256, 512));
        assert_eq!(k, [500.0, 500.0, 250.0, 125.0]);
    }
}
