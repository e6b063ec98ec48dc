//! pdcast: panoptic-depth forecasting (PDCast, Hurtado, Mohan, Valada) on libtorch through tch.
//!
//! Module layout: see docs/architecture.md.
pub mod cli;
pub mod config;
pub mod data;
pub mod device;
pub mod dir_lock;
pub mod dist;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod progress;
pub mod run;
pub mod temps;
pub mod tensor_io;
pub mod train;
pub mod util;
pub mod viz;
pub mod weights;
