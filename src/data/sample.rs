//! What one sample is: the frames it needs ([`FramePlan`]), a decoded clip at feed resolution
//! from a reader ([`Clip`]), and the augmented sample with its targets ([`Sample`]).
//!
//! A sample is anchored at the last observed frame t. It holds the images of every frame it
//! needs once: the k past frames t−k+1..t, each target frame t+Δ, and the photometric source
//! frames t+Δ+o (o ∈ photometric_offsets, default ±1). Indices into that frame list say which
//! frame plays which role.
use std::collections::BTreeSet;

use super::augment::resize_nearest;
use super::calib::Mat4;
use super::targets::PanopticTargets;

/// Frames of one sample, relative to the anchor t.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FramePlan {
    /// sorted distinct offsets of every frame the sample holds
    pub offsets: Vec<i64>,
    /// indices into `offsets` of the past frames, oldest first (t−k+1 .. t)
    pub inputs: Vec<usize>,
    /// forecast horizons Δ
    pub horizons: Vec<i64>,
    /// per horizon, index into `offsets` of the target frame t+Δ
    pub targets: Vec<usize>,
    /// photometric source offsets relative to the target frame
    pub source_offsets: Vec<i64>,
    /// per horizon, indices into `offsets` of the source frames t+Δ+o
    pub sources: Vec<Vec<usize>>,
}

impl FramePlan {
    pub fn new(past_frames: usize, horizons: &[i64], source_offsets: &[i64]) -> Self {
        let mut set: BTreeSet<i64> = (0..past_frames as i64).map(|i| -i).collect();
        for &h in horizons {
            set.insert(h);
            set.extend(source_offsets.iter().map(|o| h + o));
        }
        let offsets: Vec<i64> = set.into_iter().collect();
        // every looked-up offset was inserted above
        let at = |o: i64| offsets.iter().position(|&x| x == o).unwrap_or(0);
        let inputs = (0..past_frames as i64).rev().map(|i| at(-i)).collect();
        let targets = horizons.iter().map(|&h| at(h)).collect();
        let sources = horizons
            .iter()
            .map(|&h| source_offsets.iter().map(|o| at(h + o)).collect())
            .collect();
        Self {
            offsets,
            inputs,
            horizons: horizons.to_vec(),
            targets,
            source_offsets: source_offsets.to_vec(),
            sources,
        }
    }

    /// Anchors among `candidates` whose frames are all present; the reasons for dropping the
    /// others are counted in `stats`. `labelled`/`depth` = None: not required.
    pub fn anchors(
        &self,
        candidates: impl IntoIterator<Item = i64>,
        images: &BTreeSet<i64>,
        labelled: Option<&BTreeSet<i64>>,
        depth: Option<&BTreeSet<i64>>,
        stats: &mut IndexStats,
    ) -> Vec<i64> {
        let mut out = Vec::new();
        for t in candidates {
            stats.candidates += 1;
            if !self.offsets.iter().all(|o| images.contains(&(t + o))) {
                stats.missing_frames += 1;
            } else if labelled.is_some_and(|l| !self.horizons.iter().all(|h| l.contains(&(t + h))))
            {
                stats.unlabelled_targets += 1;
            } else if depth.is_some_and(|d| !self.horizons.iter().all(|h| d.contains(&(t + h)))) {
                stats.missing_lidar += 1;
            } else {
                out.push(t);
            }
        }
        out
    }
}

/// Why candidate anchors were dropped while indexing a split.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IndexStats {
    pub candidates: usize,
    /// a past, target or photometric source image is not on disk (sequence ends, gaps)
    pub missing_frames: usize,
    /// a target frame has no label in the split
    pub unlabelled_targets: usize,
    /// a target frame has no LiDAR scan
    pub missing_lidar: usize,
}

impl IndexStats {
    pub fn describe(&self) -> String {
        format!(
            "{} candidate anchors: {} lack a past/target/source frame, {} have an unlabelled target, {} lack a LiDAR scan",
            self.candidates, self.missing_frames, self.unlabelled_targets, self.missing_lidar
        )
    }
}

/// Semantic trainIds (255 ignore) and instance keys (0 = none or crowd) of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    pub semantic: Vec<u8>,
    pub instance: Vec<u32>,
}

impl Labels {
    /// Both maps nearest-resized from `from` to `to` (H, W), as every reader shrinks its labels.
    pub fn resized(&self, from: (usize, usize), to: (usize, usize)) -> Labels {
        Labels {
            semantic: resize_nearest(&self.semantic, from, to),
            instance: resize_nearest(&self.instance, from, to),
        }
    }
}

/// A target frame's GT at the dataset's native image size, for scoring there
/// (`eval --score-resolution native`). Readers deliver it only when
/// `ReaderOptions::native_gt` is set.
#[derive(Debug, Clone, PartialEq)]
pub struct NativeGt {
    /// (H, W) of the frame's image files
    pub size: (usize, usize),
    /// None for datasets without panoptic labels
    pub labels: Option<Labels>,
    /// metres, 0 = none (LiDAR projected at the native size: no pooling to the feed size)
    pub depth: Vec<f32>,
}

/// A decoded clip at feed resolution, before augmentation. Produced by a reader.
#[derive(Debug, Clone)]
pub struct Clip {
    pub height: usize,
    pub width: usize,
    /// native (H, W) of the dataset's images (for the small-instance area)
    pub native: (usize, usize),
    /// per plan offset: HWC RGB u8
    pub images: Vec<Vec<u8>>,
    /// per horizon: labels of the target frame (None for a dataset without labels)
    pub labels: Vec<Option<Labels>>,
    /// per horizon: depth of the target frame in metres, 0 = none
    pub depth: Vec<Vec<f32>>,
    /// per horizon: the target frame's name, the same from every sample that holds it
    /// (e.g. `kitti-raw/<drive>/image_02/0000000069`), to match entries across horizons
    pub target_names: Vec<String>,
    /// per horizon: the target's GT at native size; empty unless `ReaderOptions::native_gt`
    pub native_gt: Vec<NativeGt>,
    /// [fx, fy, cx, cy] at feed resolution
    pub intrinsics: [f64; 4],
    /// per plan offset: rectified camera → world, when the dataset has poses for all of them
    pub cam_to_world: Option<Vec<Mat4>>,
}

/// Targets of one horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSample {
    pub horizon: i64,
    /// index into `Sample::frame_offsets` of the target frame t+Δ
    pub frame: usize,
    /// indices into `Sample::frame_offsets` of the photometric sources
    pub sources: Vec<usize>,
    /// [H, W] metres, 0 = no depth
    pub depth: Vec<f32>,
    /// None for datasets without panoptic labels (KITTI raw)
    pub panoptic: Option<PanopticTargets>,
    /// the target frame's name ([`Clip::target_names`])
    pub name: String,
    /// GT at the native image size (validation only, when asked for)
    pub native: Option<NativeTarget>,
}

/// A target's GT at native size, as scored: panoptic ids (class·1000 + instance, void 32000),
/// depth in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct NativeTarget {
    pub height: usize,
    pub width: usize,
    pub panoptic: Option<Vec<i32>>,
    pub depth: Vec<f32>,
}

/// One augmented sample in plain memory (no tensors: built on worker threads).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// index of the dataset in `DataConfig::datasets()`
    pub dataset: usize,
    /// e.g. `kitti360/2013_05_28_drive_0000_sync/0000000250` (the anchor frame)
    pub name: String,
    pub height: usize,
    pub width: usize,
    /// offsets (relative to t) of the frames in `images`
    pub frame_offsets: Vec<i64>,
    /// [F, 3, H, W] RGB u8 planes, after colour jitter (what the networks see)
    pub images: Vec<u8>,
    /// the same planes before colour jitter, when jitter was applied: the photometric loss
    /// compares un-jittered images, as Monodepth2 does (`color` vs `color_aug`)
    pub clean_images: Option<Vec<u8>>,
    /// the crop window cut from the (resized) frames, the same for every frame and target
    pub crop: crate::data::augment::Crop,
    /// the colour jitter draw applied to every frame (None: no jitter)
    pub jitter: Option<crate::data::augment::Jitter>,
    /// indices into `frame_offsets` of the past frames, oldest first
    pub input_frames: Vec<usize>,
    /// [fx, fy, cx, cy] in pixels of this sample's (cropped, flipped) images
    pub intrinsics: [f64; 4],
    pub targets: Vec<TargetSample>,
    /// per frame, 4×4 row-major camera → world (mirrored by diag(−1,1,1,1) when flipped)
    pub cam_to_world: Option<Vec<[f64; 16]>>,
    pub flipped: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_dedups_frames_and_indexes_roles() {
        let p = FramePlan::new(4, &[0, 1, 3, 5], &[-1, 1]);
        assert_eq!(p.offsets, (-3..=6).collect::<Vec<_>>());
        assert_eq!(p.inputs, vec![0, 1, 2, 3]);
        assert_eq!(
            p.targets.iter().map(|&i| p.offsets[i]).collect::<Vec<_>>(),
            vec![0, 1, 3, 5]
        );
        assert_eq!(
            p.sources[3]
                .iter()
                .map(|&i| p.offsets[i])
                .collect::<Vec<_>>(),
            vec![4, 6]
        );
        let images: BTreeSet<i64> = (0..20).collect();
        let labelled: BTreeSet<i64> = (0..20).filter(|f| *f != 10).collect();
        let mut st = IndexStats::default();
        let a = p.anchors(0..20, &images, Some(&labelled), None, &mut st);
        // t needs t-3 >= 0 and t+6 <= 19; t+{0,1,3,5} != 10
        let want: Vec<i64> = (3..=13).filter(|t| ![10, 9, 7, 5].contains(t)).collect();
        assert_eq!(a, want);
        assert_eq!(st.candidates, 20);
        assert_eq!(st.missing_frames, 3 + 6);
        assert_eq!(st.unlabelled_targets, 4);
    }
}
