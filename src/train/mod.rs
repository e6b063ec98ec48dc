//! The training engine: optimisers, schedules, checkpoints, logging and the one training loop.
pub mod checkpoint;
pub mod flat_depth;
pub mod ddp;
mod forecast;
pub mod interrupt;
pub mod log;
pub mod optim;
pub mod schedule;
pub mod trainer;

pub use trainer::{backward, train, Losses, StepOutput, Task, TrainOptions};
