//! The training engine: optimisers, schedules, checkpoints, logging and the one training loop.
pub mod checkpoint;
pub mod ddp;
pub mod flat_depth;
mod forecast;
pub mod interrupt;
pub mod log;
pub mod optim;
pub mod schedule;
pub mod trainer;

pub use trainer::{backward, train, Losses, StepOutput, Task, TrainOptions};
