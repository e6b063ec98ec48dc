//! Data configuration (the `data:` section of a run config).
//!
//! The primary dataset is described by the top-level fields (`kind`, `root`, `split`, ...); more
//! datasets for mixed-resolution training go in `mixed` (each its own group of batches, see
//! docs/datasets.md). Sequence structure (past frames, horizons, photometric offsets) and
//! augmentation are shared; a dataset may override horizons and offsets.
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

use super::labels::LabelSet;

/// Which on-disk layout a dataset root follows (docs/datasets.md, "Layouts read").
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// KITTI-360: `data_2d_raw`, `data_2d_semantics`, `data_3d_raw`, `calibration`, `data_poses`
    #[default]
    Kitti360,
    /// Cityscapes-DVPS: flat `video_sequence/{split}/` folder of 6-frame sequences
    CityscapesDvps,
    /// KITTI raw with Eigen split files: `<date>/<drive>_sync/image_02/data`, velodyne
    KittiRaw,
    /// Cityscapes: `leftImg8bit_sequence/` 30-frame snippets, `gtFine/` on the 20th frame,
    /// `camera/` JSON per snippet, optional `disparity/`
    Cityscapes,
}

impl DatasetKind {
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Kitti360 => "kitti360",
            DatasetKind::CityscapesDvps => "cityscapes-dvps",
            DatasetKind::KittiRaw => "kitti-raw",
            DatasetKind::Cityscapes => "cityscapes",
        }
    }
}

/// What the frame of a KITTI raw split entry is (open for t+5 depth forecasting; docs/datasets.md).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EntryFrame {
    /// the anchor t, the last observed frame
    #[default]
    Anchor,
    /// the target at the largest horizon, t + max Δ (option (a): the Eigen GT frame)
    Target,
    /// the target of every horizon: one batch group per horizon Δ with t = entry − Δ, so each
    /// horizon is scored on the entry frames (the Eigen GT frames; Cityscapes' annotated frame)
    EachTarget,
}

/// One extra dataset of a mixed-resolution run (an entry of `data.mixed`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// layout of the tree; default kitti360
    pub kind: DatasetKind,
    /// dataset root folder
    pub root: String,
    /// training split name (kitti360: train|val; cityscapes-dvps: train|val; kitti-raw: train|val|test); default train
    pub split: String,
    /// validation split name; empty = no validation data from this dataset; default val
    pub val_split: String,
    /// split list file relative to root (or absolute), overriding the layout's default; default empty
    pub split_file: String,
    /// feed size [H, W] in pixels after resizing; paper: 192×704 for KITTI-360
    pub resize: [usize; 2],
    /// horizons Δ in frames of this dataset; empty = `data.horizons`
    pub horizons: Vec<i64>,
    /// photometric source offsets around each target frame; empty = `data.photometric_offsets`
    pub photometric_offsets: Vec<i64>,
    /// native intrinsics [fx, fy, cx, cy] in pixels for layouts without calibration files
    /// (cityscapes-dvps); default: typical Cityscapes camera (UNVERIFIED, docs/datasets.md)
    pub intrinsics: [f64; 4],
    /// keep every n-th anchor frame (e.g. 10 for a quick validation); default 1
    pub sample_stride: usize,
    /// kitti-raw, cityscapes: what frame a split entry is (anchor, target, each-target)
    pub entry_frame: EntryFrame,
    /// video frames per sequence step (past-frame spacing, horizon and photometric offset unit);
    /// cityscapes only: Graber et al. observe every 3rd frame; default 1
    pub frame_stride: usize,
    /// cityscapes-dvps: Cityscapes `camera/` folder (camera_trainvaltest) whose per-snippet JSON
    /// give each sequence its own intrinsics; empty = `intrinsics` for every city
    pub camera_dir: String,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            kind: DatasetKind::Kitti360,
            root: String::new(),
            split: "train".into(),
            val_split: "val".into(),
            split_file: String::new(),
            resize: [192, 704],
            horizons: Vec::new(),
            photometric_offsets: Vec::new(),
            intrinsics: CITYSCAPES_INTRINSICS,
            sample_stride: 1,
            entry_frame: EntryFrame::Anchor,
            frame_stride: 1,
            camera_dir: String::new(),
        }
    }
}

impl DatasetConfig {
    /// The batch groups of this dataset: itself, or with `entry_frame: each-target` one copy per
    /// horizon Δ (horizons [Δ], entry = its target), so that every horizon is scored on the
    /// split's entry frames.
    pub fn groups(&self) -> Vec<DatasetConfig> {
        if self.entry_frame != EntryFrame::EachTarget {
            return vec![self.clone()];
        }
        self.horizons
            .iter()
            .map(|&h| DatasetConfig {
                horizons: vec![h],
                entry_frame: EntryFrame::Target,
                ..self.clone()
            })
            .collect()
    }
}

/// Typical Cityscapes left-camera intrinsics at 1024×2048 (camera/*.json of most cities;
/// UNVERIFIED per city). Cityscapes-DVPS ships no camera files.
pub const CITYSCAPES_INTRINSICS: [f64; 4] = [2262.52, 2265.3017905988554, 1096.98, 513.137];

/// Colour jitter ranges (CoDEPS `datasets/preprocessing.py` `augment_data`); 0 disables one.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ColorJitterConfig {
    /// brightness factor drawn from [1-b, 1+b]; CoDEPS 0.2
    pub brightness: f64,
    /// contrast factor drawn from [1-c, 1+c]; CoDEPS 0.2
    pub contrast: f64,
    /// saturation factor drawn from [1-s, 1+s]; CoDEPS 0.2
    pub saturation: f64,
    /// hue shift in turns drawn from [-h, h] (h ≤ 0.5); CoDEPS 0.1
    pub hue: f64,
}

impl Default for ColorJitterConfig {
    fn default() -> Self {
        Self {
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.2,
            hue: 0.1,
        }
    }
}

/// The `data:` section. Every field has a documented default.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DataConfig {
    /// layout of the primary dataset; default kitti360
    pub kind: DatasetKind,
    /// dataset root folder; empty = none
    pub root: String,
    /// training split of the primary dataset; default train
    pub split: String,
    /// validation split of the primary dataset; empty = none; default val
    pub val_split: String,
    /// split list file relative to root (or absolute) overriding the layout default; default empty
    pub split_file: String,
    /// feed size [H, W] in pixels; paper §IV: 192×704 on KITTI-360
    pub resize: [usize; 2],
    /// native intrinsics [fx, fy, cx, cy] for cityscapes-dvps (no calibration files in the layout)
    pub intrinsics: [f64; 4],
    /// keep every n-th anchor frame; default 1
    pub sample_stride: usize,
    /// kitti-raw, cityscapes: what frame a split entry is: `anchor` (default), `target` (t =
    /// entry − max Δ) or `each-target` (one batch group per horizon, t = entry − Δ)
    pub entry_frame: EntryFrame,
    /// cityscapes: video frames per sequence step; Graber et al.: 3; default 1
    pub frame_stride: usize,
    /// cityscapes-dvps: Cityscapes `camera/` folder giving per-snippet intrinsics; default empty
    pub camera_dir: String,
    /// further datasets trained in the same run (mixed resolution: one batch group each)
    pub mixed: Vec<DatasetConfig>,
    /// label set of the semantic targets: codeps14 | cityscapes19; CoDEPS default codeps14
    pub label_set: LabelSet,
    /// past frames k fed to the network, t-k+1..t; paper §III: k = 4
    pub past_frames: usize,
    /// forecast horizons Δ (frames after t) with targets; paper: [0, 1, 3, 5]. A Δ < 0 (down to
    /// −(k−1)) is a training-only *reading* term: the past frame t+Δ decoded from its own
    /// encoder features (docs/config.md, "Reading terms"; not in the paper)
    pub horizons: Vec<i64>,
    /// photometric source frames relative to each target frame; Monodepth2 frame_ids [0, -1, 1]
    pub photometric_offsets: Vec<i64>,
    /// training crops: per-batch scale s ∈ [min, max] of the feed size; default [1, 1] = no crop
    pub crop_scale: [f64; 2],
    /// scale augmentation: resize each training crop back to the feed size, so objects appear
    /// 1/s times larger (labels and depth nearest, intrinsics scaled) and every batch has the feed
    /// size; default false = crops of varying size at the feed scale
    pub crop_resize: bool,
    /// crop and feed sizes are multiples of this (Swin/decoders need 32); default 32
    pub size_multiple: usize,
    /// probability of a horizontal flip of a whole training sequence; CoDEPS 0.5
    pub flip_prob: f64,
    /// colour jitter applied identically to every frame of a training sequence
    pub color_jitter: ColorJitterConfig,
    /// LiDAR points are kept when 0 < depth < max_depth, in metres; CoDEPS / Monodepth2 80
    pub max_depth: f64,
    /// KITTI raw: depth = velodyne x (Monodepth2 Eigen GT, vel_depth=True) instead of camera z
    pub velodyne_x_depth: bool,
    /// centre heatmap Gaussian σ in pixels; Panoptic-DeepLab 8
    pub center_sigma: f64,
    /// small-instance area threshold at native resolution in pixels; Panoptic-DeepLab 4096
    pub small_instance_area: f64,
    /// semantic loss weight on small instances; Panoptic-DeepLab 3
    pub small_instance_weight: f32,
    /// folder of the LiDAR depth cache; empty = `<root>/.pdcast_cache`
    pub cache_dir: String,
    /// samples per optimiser micro-step
    pub batch_size: usize,
    /// decoding threads
    pub workers: usize,
    /// batches decoded ahead of the training step
    pub prefetch: usize,
}

impl Default for DataConfig {
    fn default() -> Self {
        let d = DatasetConfig::default();
        Self {
            kind: d.kind,
            root: String::new(),
            split: d.split,
            val_split: d.val_split,
            split_file: String::new(),
            resize: d.resize,
            intrinsics: d.intrinsics,
            sample_stride: 1,
            entry_frame: EntryFrame::Anchor,
            frame_stride: 1,
            camera_dir: String::new(),
            mixed: Vec::new(),
            label_set: LabelSet::Codeps14,
            past_frames: 4,
            horizons: vec![0, 1, 3, 5],
            photometric_offsets: vec![-1, 1],
            crop_scale: [1.0, 1.0],
            crop_resize: false,
            size_multiple: 32,
            flip_prob: 0.5,
            color_jitter: ColorJitterConfig::default(),
            max_depth: 80.0,
            velodyne_x_depth: true,
            center_sigma: 8.0,
            small_instance_area: 4096.0,
            small_instance_weight: 3.0,
            cache_dir: String::new(),
            batch_size: 2,
            workers: 2,
            prefetch: 4,
        }
    }
}

impl DataConfig {
    /// The horizons a trained model forecasts: `horizons` without the reading terms (Δ < 0).
    pub fn forecast_horizons(&self) -> Vec<i64> {
        forecasts(&self.horizons)
    }

    /// This config with the reading terms taken out of every dataset's horizons: what scoring
    /// the forecasts of a run trained on it reads (validation during training).
    pub fn forecasts_only(&self) -> DataConfig {
        let mut d = self.clone();
        d.horizons = forecasts(&self.horizons);
        for m in &mut d.mixed {
            m.horizons = forecasts(&m.horizons);
        }
        d
    }

    /// For the commands that forecast or score (`eval`, `predict`, `stream`): every horizon
    /// Δ ≥ 0. A reading term (Δ < 0) is a training loss, not a forecast.
    pub fn check_forecast_horizons(&self) -> Result<()> {
        let all = self.datasets().into_iter().flat_map(|d| d.horizons);
        if let Some(h) = all.into_iter().find(|&h| h < 0) {
            bail!(
                "data.horizons: Δ = {h} is a reading term of training (the past frame t{h} \
                 decoded on its own), not a forecast; this command needs every Δ >= 0 \
                 (e.g. --set data.horizons=[0,1,3,5]; got {:?})",
                self.horizons
            );
        }
        Ok(())
    }

    /// The primary dataset followed by `mixed`, with horizons/offsets resolved.
    pub fn datasets(&self) -> Vec<DatasetConfig> {
        let primary = DatasetConfig {
            kind: self.kind,
            root: self.root.clone(),
            split: self.split.clone(),
            val_split: self.val_split.clone(),
            split_file: self.split_file.clone(),
            resize: self.resize,
            horizons: Vec::new(),
            photometric_offsets: Vec::new(),
            intrinsics: self.intrinsics,
            sample_stride: self.sample_stride,
            entry_frame: self.entry_frame,
            frame_stride: self.frame_stride,
            camera_dir: self.camera_dir.clone(),
        };
        let mut all = vec![primary];
        all.extend(self.mixed.iter().cloned());
        for d in &mut all {
            if d.horizons.is_empty() {
                d.horizons = self.horizons.clone();
            }
            if d.photometric_offsets.is_empty() {
                d.photometric_offsets = self.photometric_offsets.clone();
            }
        }
        all
    }

    /// Check values that serde cannot (ranges, sizes) and that every dataset has a root; errors
    /// name the `data.` key.
    pub fn validate(&self) -> Result<()> {
        self.check(true)
    }

    /// [`Self::validate`] without the dataset-root check: what a config must satisfy when it is
    /// loaded, even by commands that never open a dataset (`predict`, `export`).
    pub fn validate_values(&self) -> Result<()> {
        self.check(false)
    }

    fn check(&self, roots: bool) -> Result<()> {
        if self.past_frames == 0 {
            bail!("data.past_frames: must be at least 1");
        }
        if self.horizons.is_empty() {
            bail!("data.horizons: need at least one horizon (got [])");
        }
        check_horizons("data.horizons", &self.horizons, self.past_frames)?;
        if self.horizons.iter().all(|&h| h < 0) {
            bail!(
                "data.horizons: need at least one forecast horizon Δ >= 0 besides the reading \
                 terms (got {:?})",
                self.horizons
            );
        }
        let [lo, hi] = self.crop_scale;
        if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
            bail!("data.crop_scale: need 0 < min <= max <= 1 (got [{lo}, {hi}])");
        }
        if !(0.0..=1.0).contains(&self.flip_prob) {
            bail!(
                "data.flip_prob: must lie in [0, 1] (got {})",
                self.flip_prob
            );
        }
        let j = &self.color_jitter;
        if [j.brightness, j.contrast, j.saturation]
            .iter()
            .any(|v| !(0.0..1.0).contains(v))
            || !(0.0..=0.5).contains(&j.hue)
        {
            bail!("data.color_jitter: brightness/contrast/saturation in [0, 1), hue in [0, 0.5]");
        }
        if self.max_depth.is_nan() || self.max_depth <= 0.0 {
            bail!(
                "data.max_depth: must be > 0 metres (got {})",
                self.max_depth
            );
        }
        if self.center_sigma.is_nan() || self.center_sigma <= 0.0 {
            bail!("data.center_sigma: must be > 0 (got {})", self.center_sigma);
        }
        if self.batch_size == 0 {
            bail!("data.batch_size: must be at least 1");
        }
        for (key, v) in [
            ("workers", self.workers),
            ("prefetch", self.prefetch),
            ("size_multiple", self.size_multiple),
        ] {
            if v == 0 {
                bail!("data.{key}: must be at least 1 (got 0)");
            }
        }
        if !(self.small_instance_area >= 0.0 && self.small_instance_area.is_finite()) {
            bail!(
                "data.small_instance_area: must be a finite number >= 0 (got {})",
                self.small_instance_area
            );
        }
        if !(self.small_instance_weight >= 0.0 && self.small_instance_weight.is_finite()) {
            bail!(
                "data.small_instance_weight: must be a finite number >= 0 (got {})",
                self.small_instance_weight
            );
        }
        for (i, d) in self.datasets().iter().enumerate() {
            let key = if i == 0 {
                "data".to_string()
            } else {
                format!("data.mixed[{}]", i - 1)
            };
            if roots && d.root.is_empty() {
                bail!("{key}.root: no dataset root given");
            }
            let [h, w] = d.resize;
            let m = self.size_multiple.max(1);
            if h == 0 || w == 0 || h % m != 0 || w % m != 0 {
                bail!("{key}.resize: [{h}, {w}] must be positive multiples of data.size_multiple = {m}");
            }
            check_horizons(&format!("{key}.horizons"), &d.horizons, self.past_frames)?;
            if let Some(h) = repeated(&d.horizons) {
                bail!(
                    "{key}.horizons: horizon {h} is listed twice (got {:?}); each horizon once",
                    d.horizons
                );
            }
            if let Some(o) = repeated(&d.photometric_offsets) {
                bail!(
                    "{key}.photometric_offsets: offset {o} is listed twice (got {:?})",
                    d.photometric_offsets
                );
            }
            if d.photometric_offsets.contains(&0) {
                bail!("{key}.photometric_offsets: 0 is the target frame itself; list only sources");
            }
            if d.sample_stride == 0 {
                bail!("{key}.sample_stride: must be at least 1");
            }
            if d.frame_stride == 0 || (d.frame_stride != 1 && d.kind != DatasetKind::Cityscapes) {
                bail!(
                    "{key}.frame_stride: {} (must be >= 1; only kind cityscapes reads every n-th frame)",
                    d.frame_stride
                );
            }
            if !d.camera_dir.is_empty() && d.kind != DatasetKind::CityscapesDvps {
                bail!("{key}.camera_dir: only kind cityscapes-dvps reads a separate camera folder");
            }
            // given at Cityscapes' full resolution (1024×2048), scaled to the tree's images
            if let Err(e) = super::calib::check_intrinsics(
                d.intrinsics,
                Some(super::cityscapes_dvps::CITYSCAPES_SIZE),
            ) {
                bail!("{key}.intrinsics: need finite [fx, fy, cx, cy] with fx, fy > 0: {e}");
            }
        }
        Ok(())
    }
}

/// Every horizon of `key` is a forecast (Δ >= 0) or the reading of one of the k = `past` past
/// frames other than t (−(k−1) <= Δ < 0).
fn check_horizons(key: &str, horizons: &[i64], past: usize) -> Result<()> {
    let lo = 1 - past as i64;
    if let Some(h) = horizons.iter().find(|&&h| h < lo) {
        bail!(
            "{key}: horizon {h} is before the oldest past frame t{lo:+} (data.past_frames = \
             {past}); a Δ < 0 reads one of the past frames, so −(k−1) <= Δ (got {horizons:?})"
        );
    }
    Ok(())
}

/// The forecasts among `horizons` (Δ >= 0), in order.
fn forecasts(horizons: &[i64]) -> Vec<i64> {
    horizons.iter().copied().filter(|&h| h >= 0).collect()
}

/// The first value that occurs twice in `v` (any order).
fn repeated(v: &[i64]) -> Option<i64> {
    let mut seen = std::collections::BTreeSet::new();
    v.iter().copied().find(|x| !seen.insert(*x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_round_trip_and_strictness() {
        let c = DataConfig {
            root: "x".into(),
            ..Default::default()
        };
        let text = serde_yaml::to_string(&c).unwrap();
        let back: DataConfig = serde_yaml::from_str(&text).unwrap();
        assert_eq!(c, back);
        let partial: DataConfig =
            serde_yaml::from_str("root: r\nkind: cityscapes-dvps\nlabel_set: cityscapes19\n")
                .unwrap();
        assert_eq!(partial.kind, DatasetKind::CityscapesDvps);
        assert_eq!(partial.horizons, vec![0, 1, 3, 5]);
        assert!(serde_yaml::from_str::<DataConfig>("rooot: r\n").is_err());
        assert!(
            serde_yaml::from_str::<DataConfig>("mixed: [{kind: kitti-raw, bogus: 1}]\n").is_err()
        );
        partial.validate().unwrap();
    }

    #[test]
    fn validation_names_the_key() {
        let c = DataConfig {
            root: "x".into(),
            resize: [190, 704],
            ..Default::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("data.resize"));
        let c = DataConfig {
            root: "x".into(),
            mixed: vec![DatasetConfig::default()],
            ..Default::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("data.mixed[0].root"));
        // a repeated horizon is an error, an unsorted list is not
        let with = |h: Vec<i64>| DataConfig {
            root: "x".into(),
            horizons: h,
            ..Default::default()
        };
        let e = with(vec![0, 1, 1, 5]).validate().unwrap_err().to_string();
        assert!(e.contains("horizon 1 is listed twice"), "{e}");
        with(vec![5, 0, 3]).validate().unwrap();
        let c = DataConfig {
            workers: 0,
            ..with(vec![0])
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("data.workers"));
    }
}
