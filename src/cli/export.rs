//! `pdcast export --checkpoint CKPT --format torchscript|safetensors --out FILE`; see
//! docs/formats.md, "Export".
//!
//! - safetensors: the forecaster's variables with pdcast's names (PoseNet, a training-only
//!   network, is left out) and a metadata header: model name, resolved config, label set.
//! - torchscript: the inference forward traced from a frozen copy of the model (tracing cannot
//!   capture tensors that require grad), three modules:
//!   - `FILE`: input `frames` `[B, T, 3, H, W]` in [0, 1] at the config's feed size (the Oracle:
//!     the K target frames `[B, K, 3, H, W]`); one output (TorchScript methods return a single
//!     value) `[B, K, C + 4, H, W]`: for horizon k (in `data.horizons` order) channels `0..C` are
//!     the semantic logits, `C` the centre heatmap, `C+1..C+3` the offsets (dy, dx) and `C+3`
//!     the depth in metres;
//!   - the streaming split (docs/architecture.md, "Streaming"): `<stem>.encoder.pt`, every frame
//!     on its own, `[N, 3, H, W]` -> `[N, D]` (its encoder maps flattened and concatenated,
//!     [`pack_features`]), and `<stem>.forecaster.pt`, the rest on the features of a window,
//!     `[B, T, D]` -> the same `[B, K, C + 4, H, W]`; a deployment caches one `[D]` row per frame.
//!
//!   The batch size is free (every reshape keeps it as -1); the feed size is fixed at trace time
//!   (the dense Swin padding and the window grid are computed from it).
use crate::model::depth_decoder::disp_to_depth;
use crate::model::task::FrameInput;
use crate::run::load_checkpoint_task;
use anyhow::{anyhow, bail, Context, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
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
    /// batch size of the example the TorchScript modules are traced on (they serve any batch
    /// size; the feed size is fixed)
    #[arg(long, default_value_t = 2)]
    pub batch: i64,
    /// override a key of the checkpoint's config, e.g. `--set device=cuda` to trace on CUDA
    /// (repeatable)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// (torchscript) also write the trace's example input and the eager Rust forward's output
    /// of it to this file (tensors `input`, `output`; `Tensor::save_multi`, which
    /// `torch.jit.load` opens), so another runtime can check the module against Rust
    #[arg(long)]
    pub example: Option<PathBuf>,
}

pub fn run(args: &ExportArgs) -> Result<()> {
    if !args.checkpoint.is_file() {
        bail!("--checkpoint {}: no such file", args.checkpoint.display());
    }
    if args.batch < 1 {
        bail!("--batch: must be at least 1, got {}", args.batch);
    }
    // every file this export writes, checked before the model is even loaded
    let (enc_path, fc_path) = split_paths(&args.out);
    let mut outputs = match args.format {
        ExportFormat::Safetensors => vec![args.out.clone()],
        ExportFormat::Torchscript => vec![args.out.clone(), enc_path.clone(), fc_path.clone()],
    };
    if let Some(e) = &args.example {
        if args.format != ExportFormat::Torchscript {
            bail!("--example: only with --format torchscript");
        }
        outputs.push(e.clone());
    }
    for o in &outputs {
        crate::util::check_output_file(o, &[&args.checkpoint])
            .with_context(|| format!("--out {}", args.out.display()))?;
    }
    // one process per folder: the export's files are the folder's output (docs/formats.md)
    let folder = export_folder(&args.out);
    let _lock = crate::dir_lock::lock_dir(folder).context("--out")?;
    crate::temps::clean_output_dir_flat(folder)?;
    let (cfg, mut task) = load_checkpoint_task(&args.checkpoint, &args.set)?;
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
                    serde_json::to_string(&cfg.data.forecast_horizons())?,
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
                FrameInput::Targets => cfg.data.forecast_horizons().len() as i64,
            };
            let opts = (Kind::Float, task.vs.device());
            let example = Tensor::rand([args.batch, t, 3, h as i64, w as i64], opts);
            // a reading term of training (Δ < 0) is no forecast: the export serves Δ >= 0
            let horizons = cfg.data.forecast_horizons();
            let (min_d, max_d) = task.model.depth_range();
            let model = task.model.as_ref();
            // the example's per-frame features: the forecaster's trace input, and their shapes
            // fix the packed layout of the split modules
            let frames = example.flatten(0, 1);
            let maps = tch::no_grad(|| model.encode_frames(&frames, false));
            let shapes: Vec<[i64; 3]> = maps
                .iter()
                .map(|f| {
                    let s = f.size();
                    [s[1], s[2], s[3]]
                })
                .collect();
            let forward = |x: &Tensor| {
                pack_outputs(
                    &model.forward_t(x, &horizons, false),
                    &horizons,
                    min_d,
                    max_d,
                )
            };
            let whole = trace(&[example.shallow_clone()], &mut |x: &[Tensor]| {
                vec![forward(&x[0])]
            })?;
            // the eager forward, outside the tracer, on the same input
            let eager = args
                .example
                .as_ref()
                .map(|_| tch::no_grad(|| forward(&example)));
            let encoder = trace(&[frames.shallow_clone()], &mut |x: &[Tensor]| {
                vec![pack_features(&model.encode_frames(&x[0], false))]
            })?;
            let feats = pack_features(&maps).unflatten(0, [args.batch, t]);
            let forecaster = trace(&[feats], &mut |x: &[Tensor]| {
                let maps = unpack_features(&x[0], &shapes);
                let out = model.forward_encoded(&maps, &horizons, false);
                vec![pack_outputs(&out, &horizons, min_d, max_d)]
            })?;
            for (m, path) in [
                (&whole, &args.out),
                (&encoder, &enc_path),
                (&forecaster, &fc_path),
            ] {
                crate::util::atomic_write_with(path, |tmp| {
                    m.save(tmp)
                        .map_err(|e| anyhow!("saving TorchScript {}: {e}", path.display()))
                })?;
            }
            if let (Some(path), Some(eager)) = (&args.example, &eager) {
                write_example(path, &example, eager)?;
            }
            let d: i64 = shapes.iter().map(|s| s[0] * s[1] * s[2]).sum();
            println!(
                "exported TorchScript to {} (input [B, {t}, 3, {h}, {w}], any B; output [B, K, C+4, H, W] \
                 for horizons {:?}: semantic, center, offset, depth) and the streaming split: {} \
                 ([N, 3, {h}, {w}] -> per-frame features [N, {d}]) and {} ([B, {t}, {d}] -> [B, K, C+4, H, W])",
                args.out.display(),
                horizons,
                enc_path.display(),
                fc_path.display()
            );
        }
    }
    Ok(())
}

/// `input` and `output` through `Tensor::save_multi` (a TorchScript archive), via a temporary name.
fn write_example(path: &Path, input: &Tensor, output: &Tensor) -> Result<()> {
    let (input, output) = (input.to(tch::Device::Cpu), output.to(tch::Device::Cpu));
    crate::util::atomic_write_with(path, |tmp| {
        Tensor::save_multi(&[("input", &input), ("output", &output)], tmp)
            .map_err(|e| anyhow!("writing {}: {e}", path.display()))
    })
}

/// The folder an export writes into and locks: that of `--out` (`.` for a bare file name).
pub fn export_folder(out: &Path) -> &Path {
    out.parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Traces `f` on `inputs` into a module whose `forward` it becomes.
fn trace(inputs: &[Tensor], f: &mut dyn FnMut(&[Tensor]) -> Vec<Tensor>) -> Result<CModule> {
    CModule::create_by_tracing("pdcast", "forward", inputs, &mut |x: &[Tensor]| f(x))
        .map_err(|e| anyhow!("tracing the model: {e}"))
}

/// The files of the streaming split beside `out`: `<stem>.encoder.pt`, `<stem>.forecaster.pt`.
pub fn split_paths(out: &Path) -> (PathBuf, PathBuf) {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    (
        out.with_file_name(format!("{stem}.encoder.pt")),
        out.with_file_name(format!("{stem}.forecaster.pt")),
    )
}

/// Per-frame feature maps `[N, C_i, H_i, W_i]` as one `[N, D]` row per frame (D = Σ C_i·H_i·W_i,
/// maps in order, each flattened C-major): a TorchScript method returns one tensor.
pub fn pack_features(maps: &[Tensor]) -> Tensor {
    let flat: Vec<Tensor> = maps.iter().map(|m| m.flatten(1, -1)).collect();
    Tensor::cat(&flat, 1)
}

/// The inverse of [`pack_features`] for windows: `[B, T, D]` -> per map `[B, T, C_i, H_i, W_i]`.
pub fn unpack_features(packed: &Tensor, shapes: &[[i64; 3]]) -> Vec<Tensor> {
    let t = packed.size()[1];
    let mut at = 0;
    shapes
        .iter()
        .map(|&[c, h, w]| {
            let n = c * h * w;
            let m = packed.narrow(2, at, n).reshape([-1, t, c, h, w]);
            at += n;
            m
        })
        .collect()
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
