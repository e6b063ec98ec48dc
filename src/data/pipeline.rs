//! The sample pipeline: readers (`reader.rs`, opened here by kind) → crop → Panoptic-DeepLab targets → flip → colour jitter.
//!
//! [`PdDataset`] implements the loader's [`Dataset`] over one or more readers (mixed resolution:
//! each configured dataset is its own batch group, so a batch never mixes sizes). Randomness
//! comes only from the loader's [`Draw`]: the batch seed picks the multi-scale crop size (shared
//! by the batch so it stacks), the sample seed the crop position, the flip and the jitter factors.
use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::sync::Arc;

use super::augment::{
    flip_intrinsics, flip_rows, hwc_to_chw, resize_image, resize_nearest, scale_intrinsics, Crop,
    Jitter,
};
use super::cityscapes::Cityscapes;
use super::cityscapes_dvps::CityscapesDvps;
use super::config::{ColorJitterConfig, DataConfig, DatasetConfig, DatasetKind, EntryFrame};
use super::kitti360::Kitti360;
use super::kitti_raw::KittiRaw;
use super::labels::LabelSet;
use super::lidar::{cache_folder, DepthCache};
use super::loader::{Dataset, Draw, LoaderOptions};
use super::reader::{Reader, ReaderOptions};
use super::sample::{Clip, FramePlan, IndexStats, NativeGt, NativeTarget, Sample, TargetSample};
use super::targets::{panoptic_ids, panoptic_targets, small_area, PanopticTargets, TargetParams};

/// Training (augmented, cropped) or validation (plain feed size).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Train,
    Val,
}

/// The frames a sample of dataset group `d` holds in `role`. An entry-defined split
/// (`entry_frame` target / each-target: the Eigen test list, Cityscapes' annotated frames) is
/// evaluated without photometric sources, so that only a missing past frame drops an entry.
pub fn frame_plan(cfg: &DataConfig, d: &DatasetConfig, role: Role) -> FramePlan {
    let entry_defined = d.entry_frame != EntryFrame::Anchor;
    let sources: &[i64] = if role == Role::Val && entry_defined {
        &[]
    } else {
        &d.photometric_offsets
    };
    FramePlan::new(cfg.past_frames, &d.horizons, sources)
}

/// Open the reader of dataset group `d` (one of [`DatasetConfig::groups`]) on `split`.
pub fn open_reader(
    cfg: &DataConfig,
    d: &DatasetConfig,
    split: &str,
    role: Role,
) -> Result<Box<dyn Reader>> {
    open_reader_with(cfg, d, split, role, false)
}

/// [`open_reader`]; `native_gt` also delivers each target's GT at native size.
fn open_reader_with(
    cfg: &DataConfig,
    d: &DatasetConfig,
    split: &str,
    role: Role,
    native_gt: bool,
) -> Result<Box<dyn Reader>> {
    let root = Path::new(&d.root);
    if !root.is_dir() {
        let rel = super::reader::relative_note(root);
        bail!(
            "{} root {}{rel}: not a folder (set data.root)",
            d.kind.name(),
            root.display()
        );
    }
    let opts = ReaderOptions {
        plan: frame_plan(cfg, d, role),
        feed: (d.resize[0], d.resize[1]),
        labels: cfg.label_set,
        max_depth: cfg.max_depth,
        velodyne_x_depth: cfg.velodyne_x_depth,
        cache: DepthCache::new(Some(cache_folder(&cfg.cache_dir, root, d.kind.name())))?,
        sample_stride: d.sample_stride,
        entry_shift: match d.entry_frame {
            EntryFrame::Anchor => 0,
            EntryFrame::Target | EntryFrame::EachTarget => {
                d.horizons.iter().copied().max().unwrap_or(0)
            }
        },
        frame_stride: d.frame_stride.max(1),
        camera_dir: d.camera_dir.clone(),
        native_gt,
    };
    let r: Box<dyn Reader> = match d.kind {
        DatasetKind::Kitti360 => Box::new(Kitti360::open(root, split, &d.split_file, opts)?),
        DatasetKind::CityscapesDvps => Box::new(CityscapesDvps::open(
            root,
            split,
            &d.split_file,
            d.intrinsics,
            opts,
        )?),
        DatasetKind::KittiRaw => Box::new(KittiRaw::open(root, split, &d.split_file, opts)?),
        DatasetKind::Cityscapes => Box::new(Cityscapes::open(root, split, opts)?),
    };
    Ok(r)
}

struct Part {
    reader: Box<dyn Reader>,
    plan: FramePlan,
    start: usize,
}

/// Augmentation settings of a training dataset.
#[derive(Debug, Clone, Copy)]
struct Augment {
    crop_scale: [f64; 2],
    crop_resize: bool,
    multiple: usize,
    flip_prob: f64,
    jitter: ColorJitterConfig,
}

/// All configured datasets of one role, as one loader [`Dataset`].
pub struct PdDataset {
    parts: Vec<Part>,
    len: usize,
    augment: Option<Augment>,
    labels: LabelSet,
    sigma: f64,
    small_area_native: f64,
    small_weight: f32,
}

/// Build the datasets of `role` from the config (validated first). Every dataset with a split
/// for that role must yield at least one sample; the error says why one did not.
pub fn build_dataset(cfg: &DataConfig, role: Role) -> Result<PdDataset> {
    build_dataset_with(cfg, role, false)
}

/// [`build_dataset`]; with `native_gt` (validation only) every target also carries its GT at
/// the native image size (`TargetSample::native`), for `eval --score-resolution native`.
pub fn build_dataset_with(cfg: &DataConfig, role: Role, native_gt: bool) -> Result<PdDataset> {
    if native_gt && role == Role::Train {
        bail!("native-size GT is for evaluation (validation role) only");
    }
    cfg.validate()?;
    let mut parts = Vec::new();
    let mut len = 0;
    for d in cfg.datasets().iter().flat_map(DatasetConfig::groups) {
        let split = if role == Role::Train {
            &d.split
        } else {
            &d.val_split
        };
        if split.is_empty() {
            continue;
        }
        let reader = open_reader_with(cfg, &d, split, role, native_gt)
            .with_context(|| format!("{} {} split", d.kind.name(), split))?;
        if reader.is_empty() {
            bail!(
                "{} {split} split at {}: no usable sample for past_frames {} horizons {:?} photometric_offsets {:?} ({})",
                d.kind.name(),
                d.root,
                cfg.past_frames,
                d.horizons,
                d.photometric_offsets,
                reader.stats().describe()
            );
        }
        let plan = frame_plan(cfg, &d, role);
        parts.push(Part {
            start: len,
            plan,
            reader,
        });
        len += parts.last().map_or(0, |p| p.reader.len());
    }
    if parts.is_empty() {
        bail!(
            "data: no dataset has a {} split",
            if role == Role::Train {
                "training"
            } else {
                "validation"
            }
        );
    }
    let augment = (role == Role::Train).then_some(Augment {
        crop_scale: cfg.crop_scale,
        crop_resize: cfg.crop_resize,
        multiple: cfg.size_multiple.max(1),
        flip_prob: cfg.flip_prob,
        jitter: cfg.color_jitter,
    });
    Ok(PdDataset {
        parts,
        len,
        augment,
        labels: cfg.label_set,
        sigma: cfg.center_sigma,
        small_area_native: cfg.small_instance_area,
        small_weight: cfg.small_instance_weight,
    })
}

/// Loader options from the config (shuffled, drop_last for training).
pub fn loader_options(cfg: &DataConfig, role: Role, seed: u64) -> LoaderOptions {
    LoaderOptions {
        batch_size: cfg.batch_size,
        shuffle: role == Role::Train,
        drop_last: role == Role::Train,
        seed,
        workers: cfg.workers,
        prefetch: cfg.prefetch,
        shard: Default::default(),
    }
}

/// The crop of one sample, and whether its window is resized back to the source size.
struct Cutter {
    crop: Crop,
    src: (usize, usize),
    full: bool,
    zoom: bool,
}

impl Cutter {
    /// A single-channel map (labels, depth): cut, then nearest-resized when zooming.
    fn plane<T: Copy>(&self, v: Vec<T>) -> Vec<T> {
        let win = (self.crop.h, self.crop.w);
        match (self.full, self.zoom) {
            (true, _) => v,
            (false, false) => self.crop.apply(&v, self.src.1, 1),
            (false, true) => resize_nearest(&self.crop.apply(&v, self.src.1, 1), win, self.src),
        }
    }

    /// An HWC image of `c` channels: cut, then resized (antialiased) when zooming.
    fn image(&self, v: Vec<u8>, c: usize) -> Vec<u8> {
        let win = (self.crop.h, self.crop.w);
        match (self.full, self.zoom) {
            (true, _) => v,
            (false, false) => self.crop.apply(&v, self.src.1, c),
            (false, true) => resize_image(&self.crop.apply(&v, self.src.1, c), win, c, self.src),
        }
    }
}

/// Crop size for a batch: s·(H, W) rounded down to `multiple`, at least `multiple`.
pub fn crop_size(
    batch_seed: u64,
    (h, w): (usize, usize),
    [lo, hi]: [f64; 2],
    multiple: usize,
) -> (usize, usize) {
    let s = if hi > lo {
        ChaCha8Rng::seed_from_u64(batch_seed).random_range(lo..=hi)
    } else {
        lo
    };
    let fit =
        |n: usize| ((((n as f64) * s) as usize / multiple) * multiple).clamp(multiple.min(n), n);
    (fit(h), fit(w))
}

impl PdDataset {
    fn locate(&self, index: usize) -> Result<(usize, usize)> {
        if index >= self.len {
            bail!("sample {index} out of range ({} samples)", self.len);
        }
        let p = self.parts.partition_point(|p| p.start <= index) - 1;
        Ok((p, index - self.parts[p].start))
    }

    /// Readers in config order (primary first), with their sample counts and index stats.
    pub fn summary(&self) -> Vec<(DatasetKind, usize, IndexStats)> {
        self.parts
            .iter()
            .map(|p| (p.reader.kind(), p.reader.len(), p.reader.stats()))
            .collect()
    }

    /// One line per batch group: dataset, horizons, samples kept of the candidates and why the
    /// others were dropped (for evaluation reports: e.g. Eigen entries without past frames).
    pub fn describe_groups(&self) -> Vec<String> {
        self.parts
            .iter()
            .map(|p| {
                let st = p.reader.stats();
                format!(
                    "{} horizons {:?}: {} samples ({})",
                    p.reader.kind().name(),
                    p.plan.horizons,
                    p.reader.len(),
                    st.describe()
                )
            })
            .collect()
    }

    /// The frame plan of dataset group `g`.
    pub fn plan(&self, g: usize) -> Option<&FramePlan> {
        self.parts.get(g).map(|p| &p.plan)
    }

    /// Name of sample `index`.
    pub fn name(&self, index: usize) -> Result<String> {
        let (p, i) = self.locate(index)?;
        Ok(self.parts[p].reader.name(i))
    }

    /// Decode and augment without the loader (tests, tools).
    pub fn sample(&self, index: usize, draw: Draw) -> Result<Sample> {
        let (p, i) = self.locate(index)?;
        let part = &self.parts[p];
        let clip = part
            .reader
            .load(i)
            .with_context(|| format!("sample {}", part.reader.name(i)))?;
        self.assemble(p, part.reader.name(i), &part.plan, clip, draw)
    }

    fn assemble(
        &self,
        dataset: usize,
        name: String,
        plan: &FramePlan,
        clip: Clip,
        draw: Draw,
    ) -> Result<Sample> {
        let (h, w) = (clip.height, clip.width);
        let mut rng = ChaCha8Rng::seed_from_u64(draw.sample_seed);
        let (crop, flip, jitter) = match &self.augment {
            Some(a) => {
                let (ch, cw) = crop_size(draw.batch_seed, (h, w), a.crop_scale, a.multiple);
                let crop = Crop {
                    y0: rng.random_range(0..=h - ch),
                    x0: rng.random_range(0..=w - cw),
                    h: ch,
                    w: cw,
                };
                let flip = a.flip_prob > 0.0 && rng.random_bool(a.flip_prob);
                let jitter = Some(Jitter::draw(&a.jitter, &mut rng)).filter(|j| !j.is_identity());
                (crop, flip, jitter)
            }
            None => (Crop { y0: 0, x0: 0, h, w }, false, None),
        };
        let full = crop == Crop { y0: 0, x0: 0, h, w };
        // scale augmentation: the window is resized back to the feed size
        let zoom = !full && self.augment.is_some_and(|a| a.crop_resize);
        let win = (crop.h, crop.w);
        let (ch, cw) = if zoom { (h, w) } else { win };
        let cutter = Cutter {
            crop,
            src: (h, w),
            full,
            zoom,
        };
        let cut = |v: Vec<u8>, c: usize| cutter.image(v, c);
        // the small-instance threshold follows the apparent object size (× 1/s² when zoomed)
        let shown = if zoom {
            (h * h / win.0, w * w / win.1)
        } else {
            (h, w)
        };
        let params = TargetParams {
            sigma: self.sigma,
            small_area: small_area(self.small_area_native, clip.native, shown),
            small_weight: self.small_weight,
        };
        let mut targets = Vec::with_capacity(plan.horizons.len());
        let mut native_gt = clip.native_gt.into_iter();
        let mut names = clip.target_names.into_iter();
        for (k, (labels, depth)) in clip.labels.into_iter().zip(clip.depth).enumerate() {
            let mut depth = cutter.plane(depth);
            let mut panoptic = match labels {
                Some(l) => {
                    let (sem, ins) = (cutter.plane(l.semantic), cutter.plane(l.instance));
                    Some(
                        panoptic_targets(&sem, &ins, ch, cw, self.labels, &params).with_context(
                            || format!("{name}: targets at t+{}", plan.horizons[k]),
                        )?,
                    )
                }
                None => None,
            };
            if flip {
                flip_rows(&mut depth, cw, 1);
                if let Some(t) = &mut panoptic {
                    flip_targets(t, cw);
                }
            }
            let native = match native_gt.next() {
                Some(g) => Some(native_target(g, self.labels).with_context(|| {
                    format!("{name}: native-size targets at t+{}", plan.horizons[k])
                })?),
                None => None,
            };
            targets.push(TargetSample {
                horizon: plan.horizons[k],
                frame: plan.targets[k],
                sources: plan.sources[k].clone(),
                depth,
                panoptic,
                name: names
                    .next()
                    .unwrap_or_else(|| format!("{name}@t+{}", plan.horizons[k])),
                native,
            });
        }
        let n = plan.offsets.len() * ch * cw * 3;
        let mut images = Vec::with_capacity(n);
        let mut clean_images = jitter.as_ref().map(|_| Vec::with_capacity(n));
        for img in clip.images {
            let mut img = cut(img, 3);
            if flip {
                flip_rows(&mut img, cw, 3);
            }
            if let (Some(j), Some(clean)) = (&jitter, &mut clean_images) {
                hwc_to_chw(&img, ch * cw, clean);
                j.apply(&mut img);
            }
            hwc_to_chw(&img, ch * cw, &mut images);
        }
        let mut k = crop.intrinsics(clip.intrinsics);
        if zoom {
            k = scale_intrinsics(k, win, (h, w));
        }
        if flip {
            k = flip_intrinsics(k, cw);
        }
        let cam_to_world = clip.cam_to_world.map(|ms| {
            ms.iter()
                .map(|m| {
                    let mut out = [0.0; 16];
                    for (i, v) in out.iter_mut().enumerate() {
                        // C·diag(−1,1,1,1): mirror the camera x axis
                        *v = m[i / 4][i % 4] * if flip && i % 4 == 0 { -1.0 } else { 1.0 };
                    }
                    out
                })
                .collect()
        });
        Ok(Sample {
            dataset,
            name,
            height: ch,
            width: cw,
            frame_offsets: plan.offsets.clone(),
            images,
            clean_images,
            crop,
            jitter,
            input_frames: plan.inputs.clone(),
            intrinsics: k,
            targets,
            cam_to_world,
            flipped: flip,
        })
    }
}

/// A native-size GT as scored: panoptic ids (the same rule as the feed-size targets) and depth.
fn native_target(g: NativeGt, labels: LabelSet) -> Result<NativeTarget> {
    let (h, w) = g.size;
    let panoptic = match g.labels {
        Some(l) => Some(panoptic_ids(&l.semantic, &l.instance, w, labels)?),
        None => None,
    };
    Ok(NativeTarget {
        height: h,
        width: w,
        panoptic,
        depth: g.depth,
    })
}

/// Mirror all target maps of a [H, W] frame of width `w`; the x offset changes sign.
pub fn flip_targets(t: &mut PanopticTargets, w: usize) {
    flip_rows(&mut t.semantic, w, 1);
    flip_rows(&mut t.semantic_weight, w, 1);
    flip_rows(&mut t.center, w, 1);
    flip_rows(&mut t.center_weight, w, 1);
    flip_rows(&mut t.offset_weight, w, 1);
    flip_rows(&mut t.panoptic, w, 1);
    let n = t.offset.len() / 2;
    let (dy, dx) = t.offset.split_at_mut(n);
    flip_rows(dy, w, 1);
    flip_rows(dx, w, 1);
    dx.iter_mut().for_each(|v| *v = -*v);
}

impl Dataset for PdDataset {
    type Sample = Sample;

    fn len(&self) -> usize {
        self.len
    }

    fn group(&self, index: usize) -> usize {
        self.locate(index).map(|(p, _)| p).unwrap_or(0)
    }

    fn get(&self, index: usize, draw: Draw) -> Result<Sample> {
        self.sample(index, draw)
    }
}

/// `build_dataset` wrapped for the loader.
pub fn build_shared(cfg: &DataConfig, role: Role) -> Result<Arc<PdDataset>> {
    Ok(Arc::new(build_dataset(cfg, role)?))
}
