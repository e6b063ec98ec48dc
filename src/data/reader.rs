//! What every dataset reader implements ([`Reader`]) and the options the pipeline gives it
//! ([`ReaderOptions`]). The readers (`kitti360.rs`, `cityscapes.rs`, `cityscapes_dvps.rs`,
//! `kitti_raw.rs`) import this file; `pipeline.rs` opens them by `data.kind`.
use anyhow::Result;

use super::config::DatasetKind;
use super::labels::LabelSet;
use super::lidar::DepthCache;
use super::sample::{Clip, FramePlan, IndexStats};

/// What a reader needs besides its root and split.
#[derive(Debug, Clone)]
pub struct ReaderOptions {
    pub plan: FramePlan,
    /// feed size (H, W)
    pub feed: (usize, usize),
    pub labels: LabelSet,
    pub max_depth: f64,
    pub velodyne_x_depth: bool,
    pub cache: DepthCache,
    pub sample_stride: usize,
    /// frames to subtract from a split entry to get its anchor (kitti-raw `entry_frame`)
    pub entry_shift: i64,
    /// video frames per plan step (cityscapes `frame_stride`)
    pub frame_stride: usize,
    /// cityscapes-dvps: Cityscapes `camera/` folder for per-snippet intrinsics (empty: none)
    pub camera_dir: String,
    /// also deliver each target's GT at the native image size (`Clip::native_gt`), for
    /// `eval --score-resolution native`
    pub native_gt: bool,
}

/// A dataset reader: indexed anchors → decoded clips at feed resolution.
pub trait Reader: Send + Sync {
    fn kind(&self) -> DatasetKind;
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// a readable name of sample `i` (dataset/sequence/anchor frame)
    fn name(&self, i: usize) -> String;
    fn load(&self, i: usize) -> Result<Clip>;
    /// why candidate anchors were dropped while indexing
    fn stats(&self) -> IndexStats;
}

/// " (relative to the working directory D)" for a relative `root`, "" otherwise: what the errors
/// about a missing dataset root add, since a config's relative paths resolve against the
/// command's working directory, not the config file's folder.
pub fn relative_note(root: &std::path::Path) -> String {
    if !root.is_relative() {
        return String::new();
    }
    let cwd = std::env::current_dir().map_or_else(|_| "?".into(), |c| c.display().to_string());
    format!(" (relative to the working directory {cwd})")
}
