//! Data: dataset readers, synthetic trees, targets, augmentation and the threaded loader.
pub mod augment;
pub mod batch;
pub mod bench;
pub mod calib;
pub mod check;
pub mod cityscapes;
pub mod cityscapes_dvps;
pub mod config;
pub mod io;
pub mod kitti360;
pub mod kitti_raw;
pub mod labels;
pub mod lidar;
pub mod loader;
pub mod pipeline;
pub mod reader;
pub mod sample;
pub mod synth;
pub mod targets;

pub use batch::{collate, Batch, PanopticBatch, TargetBatch};
pub use config::{DataConfig, DatasetConfig, DatasetKind};
pub use labels::LabelSet;
pub use pipeline::{build_dataset, loader_options, PdDataset, Role};
pub use sample::Sample;
