//! Networks of the paper, one file per component, parameter names as in the PyTorch originals.
pub mod adapter;
pub mod codeps_plus;
pub mod config;
pub mod depth_decoder;
pub mod depth_ps_plus;
pub mod dpc;
pub mod forecast;
pub mod layers;
pub mod oracle;
pub mod panoptic_decoder;
pub mod pdcast;
pub mod pose;
pub mod resnet;
pub mod st_conv;
pub mod stream;
pub mod swin;
pub mod swin_forecaster;
pub mod sync_batchnorm;
pub mod task;
pub mod task_decoders;
pub mod temporal;

pub use config::ModelConfig;
