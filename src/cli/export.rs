//! `pdcast export --checkpoint CKPT --format torchscript|safetensors --out FILE`; see
//! docs/formats.md, "Export".
//!
//! - safetensors: the forecaster's variables with pdcast's names (PoseNet, a training-only
//!   network, is left out) and a metadata header: model name, resolved config, label set.
//! - torchscript: the inference forward traced from a frozen copy of the model (tracing cannot
//!   capture tensors that require grad): input `frames` `[B, T, 3, H, W]` in [0, 1] at the
//!   config's feed size (the Oracle: the K target frames `[B, K, 3, H, W]`); one output (TorchScript methods return a single value)
//!   `[B, K, C + 4, H, W]`: for horizon k (in `data.horizons` order) channels `0..C` are the
//!   semantic logits, `C` the centre heatmap, `C+1..C+3` the offsets (dy, dx) and `C+3` the depth
//!   in metres. Shapes are fixed at trace time (the dense Swin padding is computed from them), so
//!   the module serves the traced feed size.
use crate::model::depth_decoder::disp_to_depth;
use crate::model::registry::load_checkpoint_task;
use crate::model::task::FrameInput;
use anyhow::{anyhow, bail, Context, Result};
use std::collections::HashMap;
use std::path::PathBuf;
use tch::{CModule, Kind, Tensor};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExportFormat {
    Torchscript,
    Safetensors,
}

#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// checkpoint written by `pdcast train`
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// output file
    #[arg(long)]
    pub out: PathBuf,
    /// batch size of the traced TorchScript input
    #[arg(long, default_value_t = 1)]
    pub batch: i64,
}

pub fn run(args: &ExportArgs) -> Result<()> {
    if !args.checkpoint.is_file() {
        bail!("--checkpoint {}: no such file", args.checkpoint.display());
    }
    let (cfg, mut task) = load_checkpoint_task(&args.checkpoint, &[])?;
    match args.format {
        ExportFormat::Safetensors => {
            let tensors: Vec<(String, Tensor)> = task
                .vs
                .variables()
                .into_iter()
                .filter(|(n, _)| !n.starts_with("pose."))
                .collect();
            let meta = HashMap::from([
                ("format".to_string(), "pdcast-model-1".to_string()),
                ("model".to_string(), cfg.model.name.clone()),
                (
                    "label_set".to_string(),
                    cfg.data.label_set.name().to_string(),
                ),
                (
                    "horizons".to_string(),
                    serde_json::to_string(&cfg.data.horizons)?,
                ),
                ("config".to_string(), cfg.to_yaml()),
            ]);
            crate::tensor_io::write(&args.out, &tensors, meta)?;
            println!(
                "exported {} tensors to {}",
                tensors.len(),
                args.out.display()
            );
        }
        ExportFormat::Torchscript => {
            task.vs.freeze();
            let [h, w] = cfg.data.resize;
            // the Oracle reads the frames of the targets (one per horizon), the others the past
            let t = match task.model.input() {
                FrameInput::Past => task.model.past_frames(),
                FrameInput::Targets => cfg.data.horizons.len() as i64,
            };
            let example = Tensor::rand(
                [args.batch, t, 3, h as i64, w as i64],
                (Kind::Float, task.vs.device()),
            );
            let horizons = cfg.data.horizons.clone();
            let (min_d, max_d) = task.model.depth_range();
            let model = &task.model;
            let mut forward = |inputs: &[Tensor]| -> Vec<Tensor> {
                let out = model.forward_t(&inputs[0], &horizons, false);
                vec![pack_outputs(&out, &horizons, min_d, max_d)]
            };
            let module = CModule::create_by_tracing("pdcast", "forward", &[example], &mut forward)
                .map_err(|e| anyhow!("tracing the model: {e}"))?;
            let tmp = crate::util::temp_path(&args.out);
            module
                .save(&tmp)
                .map_err(|e| anyhow!("saving TorchScript: {e}"))?;
            std::fs::rename(&tmp, &args.out)
                .with_context(|| format!("writing {}", args.out.display()))?;
            println!(
                "exported TorchScript to {} (input [{}, {t}, 3, {h}, {w}]; output [B, K, C+4, H, W] for horizons {:?}: semantic, center, offset, depth)",
                args.out.display(),
                args.batch,
                horizons
            );
        }
    }
    Ok(())
}

/// The exported output layout: `[B, K, C + 4, H, W]` (see the module doc).
pub fn pack_outputs(
    out: &std::collections::BTreeMap<i64, crate::model::task::HorizonOutputs>,
    horizons: &[i64],
    min_d: f64,
    max_d: f64,
) -> Tensor {
    let per: Vec<Tensor> = horizons
        .iter()
        .map(|d| {
            let o = &out[d];
            let depth = disp_to_depth(&o.disp[0], min_d, max_d).1;
            Tensor::cat(&[&o.semantic, &o.center, &o.offset, &depth], 1) // [B, C+4, H, W]
        })
        .collect();
    Tensor::stack(&per, 1) // [B, K, C+4, H, W]
}
