//! `pdcast check-data`: every problem of the configured dataset trees, each naming its file.
//!
//! Checked: calibration files (present, every key parses, counts right, transform invertible,
//! intrinsics finite with focal lengths > 0 and the principal point inside the image, rotations
//! orthonormal),
//! split lists (present, every line parses), split entries without files, gaps in the frame
//! numbering of image folders (missing frames), every PNG fully decoded (unreadable, truncated,
//! wrong bit depth or channels, wrong size), raw label ids outside the label tables (file, id,
//! pixel count), LiDAR scans (missing for a labelled frame, truncated,
//! empty), KITTI-360 poses (if present), and finally whether the split yields any sample at all.
//! Decoding runs on `data.workers` threads.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::calib::{parse_poses, Kitti360Calib, KittiRawCalib};
use super::cityscapes as cs;
use super::cityscapes_dvps::{self as dvps, scan_split};
use super::config::{DataConfig, DatasetConfig, DatasetKind};
use super::io::{
    check_png, frame_path, list_frames, read_gray8, read_text, read_velodyne, PngKind,
};
use super::kitti360 as k360;
use super::kitti_raw as kraw;
use super::labels::{describe_unknown, unknown_raw_ids};
use super::pipeline::{open_reader, Role};

/// One problem: the file concerned and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Problem {
    pub file: PathBuf,
    pub what: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.file.display(), self.what)
    }
}

/// The result of a check.
#[derive(Debug, Clone, Default)]
pub struct CheckReport {
    pub problems: Vec<Problem>,
    /// files opened and verified
    pub files_checked: usize,
    /// (dataset/split, usable samples) for splits without problems
    pub samples: Vec<(String, usize)>,
}

enum Job {
    Png(PathBuf, PngKind, Option<(usize, usize)>),
    /// an 8-bit raw label-id map: decoded, sized, and every id looked up in the label tables
    Labels(PathBuf, Option<(usize, usize)>),
    Scan(PathBuf),
}

#[derive(Default)]
struct Checker {
    problems: Vec<Problem>,
    jobs: Vec<Job>,
    queued: BTreeSet<PathBuf>,
}

impl Checker {
    fn problem(&mut self, file: &Path, what: impl Into<String>) {
        self.problems.push(Problem {
            file: file.to_path_buf(),
            what: what.into(),
        });
    }

    /// Record an error whose message already names the file.
    fn error(&mut self, file: &Path, e: anyhow::Error) {
        let msg = format!("{e:#}");
        let prefix = format!("{}: ", file.display());
        self.problem(file, msg.strip_prefix(&prefix).unwrap_or(&msg).to_string());
    }

    fn reported(&self, file: &Path) -> bool {
        self.problems.iter().any(|p| p.file == file)
    }

    /// Whether `file` exists; a missing one is a problem unless already reported.
    fn exists(&mut self, file: &Path, what: &str) -> bool {
        let ok = file.is_file();
        if !ok && !self.reported(file) {
            self.problem(file, format!("missing {what}"));
        }
        ok
    }

    fn png(&mut self, file: PathBuf, kind: PngKind, size: Option<(usize, usize)>) {
        if self.queued.insert(file.clone()) {
            self.jobs.push(Job::Png(file, kind, size));
        }
    }

    fn labels(&mut self, file: PathBuf, size: Option<(usize, usize)>) {
        if self.queued.insert(file.clone()) {
            self.jobs.push(Job::Labels(file, size));
        }
    }

    fn scan(&mut self, file: PathBuf) {
        if self.queued.insert(file.clone()) {
            self.jobs.push(Job::Scan(file));
        }
    }

    /// Frames missing inside the numbering range of a folder.
    fn gaps(&mut self, dir: &Path, frames: &BTreeSet<i64>, ext: &str) {
        if let (Some(&lo), Some(&hi)) = (frames.first(), frames.last()) {
            for f in lo..=hi {
                if !frames.contains(&f) && !self.reported(&frame_path(dir, f, ext)) {
                    self.problem(
                        &frame_path(dir, f, ext),
                        format!("missing frame {f} (between {lo} and {hi})"),
                    );
                }
            }
        }
    }

    fn listing(&mut self, dir: &Path, ext: &str, what: &str) -> BTreeSet<i64> {
        if !dir.is_dir() {
            self.problem(dir, format!("missing {what} folder"));
            return BTreeSet::new();
        }
        match list_frames(dir, ext) {
            Ok(s) => s,
            Err(e) => {
                self.error(dir, e);
                BTreeSet::new()
            }
        }
    }
}

/// Check every dataset and split of the config; never fails (failures are problems).
pub fn check_data(cfg: &DataConfig) -> CheckReport {
    let mut c = Checker::default();
    if let Err(e) = cfg.validate() {
        c.problem(Path::new("config"), format!("{e:#}"));
        return CheckReport {
            problems: c.problems,
            ..Default::default()
        };
    }
    let mut splits = Vec::new();
    for d in cfg.datasets() {
        let mut names = vec![d.split.clone()];
        if d.val_split != d.split {
            names.push(d.val_split.clone());
        }
        for split in names.into_iter().filter(|s| !s.is_empty()) {
            let before = c.problems.len();
            let root = PathBuf::from(&d.root);
            if !root.is_dir() {
                let rel = super::reader::relative_note(&root);
                c.problem(
                    &root,
                    format!("{} root{rel} is not a folder", d.kind.name()),
                );
                continue;
            }
            match d.kind {
                DatasetKind::Kitti360 => kitti360(&mut c, &root, &split, &d),
                DatasetKind::CityscapesDvps => cityscapes_dvps(&mut c, &root, &split, &d),
                DatasetKind::KittiRaw => kitti_raw(&mut c, &root, &split, &d),
                DatasetKind::Cityscapes => cityscapes(&mut c, &root, &split),
            }
            splits.push((d.clone(), split, before));
        }
    }
    let files_checked = run_jobs(&mut c, cfg.workers.max(1));
    let mut samples = Vec::new();
    for (d, split, _) in splits {
        // a split with file problems would only repeat them here
        let label = format!("{} {split}", d.kind.name());
        let dirty = c.problems.iter().any(|p| p.file.starts_with(&d.root));
        if dirty {
            continue;
        }
        let role = if split == d.split {
            Role::Train
        } else {
            Role::Val
        };
        let groups = d.groups();
        for g in &groups {
            let label = if groups.len() > 1 {
                format!("{label} (horizon {})", g.horizons[0])
            } else {
                label.clone()
            };
            match open_reader(cfg, g, &split, role) {
                Ok(r) if r.is_empty() => {
                    let what = format!("{label}: no usable sample ({})", r.stats().describe());
                    c.problem(Path::new(&d.root), what)
                }
                Ok(r) => samples.push((label, r.len())),
                Err(e) => c.problem(Path::new(&d.root), format!("{label}: {e:#}")),
            }
        }
    }
    c.problems.sort();
    c.problems.dedup();
    CheckReport {
        problems: c.problems,
        files_checked,
        samples,
    }
}

fn run_jobs(c: &mut Checker, workers: usize) -> usize {
    let jobs = std::mem::take(&mut c.jobs);
    let n = jobs.len();
    let found = Mutex::new(Vec::new());
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..workers.min(n.max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(job) = jobs.get(i) else { break };
                let res = match job {
                    Job::Png(p, kind, size) => match check_png(p, *kind) {
                        Ok((h, w)) => match size {
                            Some((eh, ew)) if (*eh, *ew) != (h, w) => {
                                Some((p.clone(), format!("image is {w}x{h}, expected {ew}x{eh}")))
                            }
                            _ => None,
                        },
                        Err(e) => Some((p.clone(), strip(p, format!("{e:#}")))),
                    },
                    Job::Labels(p, size) => match read_gray8(p) {
                        Ok(l) => match size {
                            Some((eh, ew)) if (*eh, *ew) != (l.height, l.width) => Some((
                                p.clone(),
                                format!("image is {}x{}, expected {ew}x{eh}", l.width, l.height),
                            )),
                            _ => {
                                let ids = unknown_raw_ids(&l.data);
                                (!ids.is_empty()).then(|| {
                                    (
                                        p.clone(),
                                        format!(
                                            "{} not in the label table (readers treat them as ignore)",
                                            describe_unknown(&ids)
                                        ),
                                    )
                                })
                            }
                        },
                        Err(e) => Some((p.clone(), strip(p, format!("{e:#}")))),
                    },
                    Job::Scan(p) => match read_velodyne(p) {
                        Ok(pts) if pts.is_empty() => {
                            Some((p.clone(), "empty LiDAR scan".to_string()))
                        }
                        Ok(_) => None,
                        Err(e) => Some((p.clone(), strip(p, format!("{e:#}")))),
                    },
                };
                if let Some(r) = res {
                    // a poisoned lock only means another checker thread panicked; keep its data
                    found.lock().unwrap_or_else(|e| e.into_inner()).push(r);
                }
            });
        }
    });
    for (file, what) in found.into_inner().unwrap_or_else(|e| e.into_inner()) {
        c.problem(&file, what);
    }
    n
}

fn strip(p: &Path, msg: String) -> String {
    let prefix = format!("{}: ", p.display());
    msg.strip_prefix(&prefix).map(str::to_string).unwrap_or(msg)
}

fn kitti360(c: &mut Checker, root: &Path, split: &str, d: &DatasetConfig) {
    let cal = root.join("calibration");
    let mut size = None;
    for (file, what) in [
        ("perspective.txt", "camera calibration"),
        ("calib_cam_to_velo.txt", "LiDAR calibration"),
    ] {
        c.exists(&cal.join(file), what);
    }
    // calib_cam_to_pose.txt is optional, for the reader too (without it the samples carry no
    // camera poses); a present one is parsed by `Kitti360Calib::load` below
    if cal.join("perspective.txt").is_file() && cal.join("calib_cam_to_velo.txt").is_file() {
        match Kitti360Calib::load(&cal) {
            Ok(k) => size = k.size,
            Err(e) => c.problem(&cal, format!("{e:#}")),
        }
    }
    let list = k360::split_file(root, split, &d.split_file);
    if !c.exists(&list, "split list") {
        return;
    }
    let (entries, bad) = match k360::read_split(&list) {
        Ok(v) => v,
        Err(e) => return c.error(&list, e),
    };
    for b in bad {
        c.problem(&list, b);
    }
    let mut labelled: BTreeMap<String, BTreeSet<i64>> = BTreeMap::new();
    for seq in entries
        .iter()
        .map(|e| e.seq.clone())
        .collect::<BTreeSet<_>>()
    {
        let dir = k360::image_dir(root, &seq);
        let images = c.listing(&dir, "png", "image");
        c.gaps(&dir, &images, "png");
        for f in &images {
            c.png(frame_path(&dir, *f, "png"), PngKind::Rgb8, size);
        }
    }
    for e in &entries {
        if c.exists(&root.join(&e.rgb), "image of a split entry") {
            c.png(root.join(&e.rgb), PngKind::Rgb8, size);
        }
        if let (Some(sem), Some(inst)) = (&e.semantic, e.instance()) {
            if c.exists(&root.join(sem), "semantic label of a split entry") {
                c.labels(root.join(sem), size);
            }
            if c.exists(&root.join(&inst), "instance label of a split entry") {
                c.png(root.join(&inst), PngKind::Gray16, size);
            }
            labelled.entry(e.seq.clone()).or_default().insert(e.frame);
        }
    }
    for (seq, frames) in labelled {
        let vdir = k360::velodyne_dir(root, &seq);
        for f in frames {
            let scan = frame_path(&vdir, f, "bin");
            if c.exists(&scan, "LiDAR scan of a labelled frame") {
                c.scan(scan);
            }
        }
        let pf = k360::poses_file(root, &seq);
        if pf.is_file() {
            if let Err(e) = read_text(&pf).and_then(|t| parse_poses(&pf, &t)) {
                c.problem(&pf, format!("{e:#}"));
            }
        }
    }
}

fn cityscapes_dvps(c: &mut Checker, root: &Path, split: &str, d: &DatasetConfig) {
    let dir = dvps::split_dir(root, split, &d.split_file);
    if !dir.is_dir() {
        return c.problem(&dir, "missing Cityscapes-DVPS split folder");
    }
    let (seqs, odd) = match scan_split(&dir) {
        Ok(v) => v,
        Err(e) => return c.error(&dir, e),
    };
    for name in odd {
        c.problem(&dir.join(name), "file name is not {S}_{F}_{city}_{seq}_{frame}_{leftImg8bit|gtFine_instanceTrainIds|depth}.png");
    }
    let mut size = None;
    for (s, frames) in &seqs {
        let (lo, hi) = (
            frames.keys().next().copied().unwrap_or(0),
            frames.keys().last().copied().unwrap_or(0),
        );
        for f in lo..=hi {
            let Some(fr) = frames.get(&f) else {
                c.problem(
                    &dir.join(format!("{s:06}_{f:06}_*")),
                    format!("missing frame {f} of sequence {s:06} (between {lo} and {hi})"),
                );
                continue;
            };
            for (has, suffix, kind) in [
                (fr.image, dvps::SUFFIX_IMAGE, PngKind::Rgb8),
                (fr.panoptic, dvps::SUFFIX_PANOPTIC, PngKind::Gray16),
                (fr.depth, dvps::SUFFIX_DEPTH, PngKind::Gray16),
            ] {
                let p = dir.join(format!("{}{suffix}", fr.stem));
                if !has {
                    c.problem(&p, "missing file of a sequence frame");
                    continue;
                }
                if size.is_none() && kind == PngKind::Rgb8 {
                    size = image::image_dimensions(&p)
                        .ok()
                        .map(|(w, h)| (h as usize, w as usize));
                }
                c.png(p, kind, size);
            }
        }
    }
}

fn kitti_raw(c: &mut Checker, root: &Path, split: &str, d: &DatasetConfig) {
    let list = kraw::split_file(root, split, &d.split_file);
    if !c.exists(&list, "split list") {
        return;
    }
    let (entries, bad) = match kraw::read_split(&list) {
        Ok(v) => v,
        Err(e) => return c.error(&list, e),
    };
    for b in bad {
        c.problem(&list, b);
    }
    let mut sizes: BTreeMap<(String, u8), Option<(usize, usize)>> = BTreeMap::new();
    let mut drives: BTreeMap<(String, u8), BTreeSet<i64>> = BTreeMap::new();
    for e in &entries {
        let key = (e.date().to_string(), e.cam);
        if let std::collections::btree_map::Entry::Vacant(slot) = sizes.entry(key) {
            let dd = root.join(e.date());
            let ok = c.exists(&dd.join("calib_cam_to_cam.txt"), "camera calibration")
                & c.exists(&dd.join("calib_velo_to_cam.txt"), "LiDAR calibration");
            let size = if ok {
                match KittiRawCalib::load(&dd, e.cam) {
                    Ok(k) => Some(k.size),
                    Err(err) => {
                        c.problem(&dd, format!("{err:#}"));
                        None
                    }
                }
            } else {
                None
            };
            slot.insert(size);
        }
        drives
            .entry((e.drive.clone(), e.cam))
            .or_default()
            .insert(e.frame);
    }
    for ((drive, cam), frames) in drives {
        let size = sizes
            .get(&(drive.split('/').next().unwrap_or("").to_string(), cam))
            .copied()
            .flatten();
        let dir = kraw::image_dir(root, &drive, cam);
        if !dir.is_dir() {
            c.problem(&dir, "missing image folder");
            continue;
        }
        let (images, ext) = match kraw::list_images(&dir) {
            Ok(v) => v,
            Err(e) => {
                c.error(&dir, e);
                continue;
            }
        };
        c.gaps(&dir, &images, ext);
        for f in &images {
            // PNG or JPEG: both are decoded in full, as the reader will
            c.png(frame_path(&dir, *f, ext), PngKind::Rgb8, size);
        }
        let vdir = kraw::velodyne_dir(root, &drive);
        for f in frames {
            c.exists(&frame_path(&dir, f, ext), "image of a split entry");
            let scan = frame_path(&vdir, f, "bin");
            if c.exists(&scan, "LiDAR scan of a split entry") {
                c.scan(scan);
            }
        }
    }
}

fn cityscapes(c: &mut Checker, root: &Path, split: &str) {
    let gt = root.join("gtFine").join(split);
    if !gt.is_dir() {
        return c.problem(&gt, "missing Cityscapes gtFine split folder");
    }
    let (entries, odd) = match cs::scan(&gt, "_gtFine_labelIds.png") {
        Ok(v) => v,
        Err(e) => return c.error(&gt, e),
    };
    for p in odd {
        c.problem(
            &p,
            "file name is not {city}_{seq:06}_{frame:06}_gtFine_labelIds.png",
        );
    }
    let mut size = None;
    for e in &entries {
        let (city, seq) = (e.city.as_str(), e.seq.as_str());
        // the snippet around the annotated frame: indices 0..30, the annotated one at 19
        let first = e.frame - cs::ANNOTATED_INDEX;
        for f in first..first + cs::SNIPPET_FRAMES {
            let p = cs::image_path(root, split, city, seq, f);
            if !p.is_file() {
                c.problem(
                    &p,
                    format!(
                        "missing frame {f} of the snippet of {}",
                        cs::stem(city, seq, e.frame)
                    ),
                );
                continue;
            }
            if size.is_none() {
                size = image::image_dimensions(&p)
                    .ok()
                    .map(|(w, h)| (h as usize, w as usize));
            }
            c.png(p, PngKind::Rgb8, size);
        }
        let p = cs::gt_path(root, split, city, seq, e.frame, "labelIds");
        if c.exists(&p, "label of an annotated frame") {
            c.labels(p, size);
        }
        let p = cs::gt_path(root, split, city, seq, e.frame, "instanceIds");
        if c.exists(&p, "label of an annotated frame") {
            c.png(p, PngKind::Gray16, size);
        }
        let cam = cs::camera_path(root, split, city, seq, e.frame);
        if c.exists(&cam, "camera file of an annotated frame") {
            if let Err(err) = cs::read_camera(&cam) {
                c.error(&cam, err);
            }
        }
        let disp = cs::disparity_path(root, split, city, seq, e.frame);
        if disp.is_file() {
            c.png(disp, PngKind::Gray16, size);
        }
    }
}
