//! Synthetic datasets (`pdcast gen-data`): street scenes with a forward-moving camera and moving
//! agents, rendered by a CPU ray caster and written in the exact on-disk layouts of KITTI-360,
//! Cityscapes-DVPS and KITTI raw, plus sidecars with the exact depth. See docs/datasets.md,
//! "Synthetic trees".
pub mod agents;
pub mod cityscapes;
pub mod cityscapes_dvps;
pub mod classes;
pub mod generate;
pub mod kitti360;
pub mod kitti_raw;
pub mod lidar;
pub mod math;
pub mod output;
pub mod path;
pub mod render;
pub mod scene;
pub mod shade;
pub mod statics;

pub use generate::{generate, Dataset, GenRequest, Summary};
