//! Command line: one file per subcommand, each with a clap `Args` struct and a `run` function.
//! `main.rs` prints the single `error:` line and exits with code 2.
use anyhow::Result;
use clap::{Parser, Subcommand};

pub mod check_data;
pub mod doctor;
pub mod eval;
pub mod export;
pub mod forecast_io;
pub mod gen_data;
pub mod inspect;
pub mod predict;
pub mod score;
pub mod stream;
pub mod train;

#[derive(Parser, Debug)]
#[command(
    name = "pdcast",
    version,
    about = "Panoptic-depth forecasting: train, evaluate, export"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Check the libtorch install, CUDA and bf16 support
    Doctor(doctor::DoctorArgs),
    /// Run a network part on stored tensors (e.g. `inspect swin`) to check converted weights
    Inspect(inspect::InspectArgs),
    /// Export a checkpoint as TorchScript or safetensors (docs/formats.md)
    Export(export::ExportArgs),
    /// Train a model from a YAML config
    Train(train::TrainArgs),
    /// Validate the dataset trees of a config; list every problem, exit 2 if any
    CheckData(check_data::CheckDataArgs),
    /// Write a synthetic dataset in the exact on-disk layout of the real one
    GenData(gen_data::GenDataArgs),
    /// Evaluate a checkpoint on the validation split: PDC-Q, PQ, depth, last-seen-frame baseline
    Eval(eval::EvalArgs),
    /// Score prediction PNGs against GT PNGs (model-free; docs/formats.md layout)
    Score(score::ScoreArgs),
    /// Forecast from past frame image files: panoptic and depth PNGs and a picture grid
    Predict(predict::PredictArgs),
    /// Forecast over a video: each new frame encoded once, PNGs per step and horizon, a GIF
    Stream(stream::StreamArgs),
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Doctor(a) => doctor::run(&a),
        Command::Inspect(a) => inspect::run(&a),
        Command::Export(a) => export::run(&a),
        Command::Train(a) => train::run(&a),
        Command::CheckData(a) => check_data::run(&a),
        Command::GenData(a) => gen_data::run(&a),
        Command::Eval(a) => eval::run(&a),
        Command::Score(a) => score::run(&a),
        Command::Predict(a) => predict::run(&a),
        Command::Stream(a) => stream::run(&a),
    }
}
