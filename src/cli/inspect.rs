//! `pdcast inspect swin`: run the Swin-T backbone on a stored tensor and write its stage outputs,
//! so that converted weights can be checked against PyTorch (docs/formats.md, "Command line").
//!
//! ```text
//! pdcast inspect swin --weights W.safetensors --input X.safetensors --output Y.safetensors [--mode dense|official]
//! ```
//! `X` holds `image` (`[N, 3, H, W]`, float, already normalised); `Y` gets `stage1`..`stage4`
//! (NCHW; after `norm0..norm3` in dense mode, raw stage outputs in official mode), written
//! atomically. Weights load strictly (`weights::load_strict`); in dense mode `norm0..norm3` may be
//! absent (ImageNet checkpoints lack them) and then keep LayerNorm weight 1, bias 0.
use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;
use tch::{nn, Device, Kind, Tensor};

use crate::model::swin::{SwinConfig, SwinMode, SwinTransformer};

#[derive(clap::Args, Debug)]
pub struct InspectArgs {
    #[command(subcommand)]
    pub target: InspectTarget,
}

#[derive(clap::Subcommand, Debug)]
pub enum InspectTarget {
    /// Run the Swin-T backbone on tensor `image` and write `stage1`..`stage4`
    Swin(SwinInspectArgs),
}

/// `--mode` of `inspect swin`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeArg {
    /// Swin-Transformer-Semantic-Segmentation backbone (padding, shift always on, norm0..3)
    Dense,
    /// classification model (OFF / timm at 224): raw stage outputs
    Official,
}

/// `--device` of `inspect swin`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceArg {
    Cpu,
    Cuda,
}

#[derive(clap::Args, Debug)]
pub struct SwinInspectArgs {
    /// converted weights (`tools/convert_weights.py swin`)
    #[arg(long)]
    pub weights: PathBuf,
    /// safetensors file with tensor `image` [N, 3, H, W], already normalised
    #[arg(long)]
    pub input: PathBuf,
    /// output safetensors file: `stage1`..`stage4` (NCHW, float32)
    #[arg(long)]
    pub output: PathBuf,
    /// which upstream behaviour to reproduce
    #[arg(long, value_enum, default_value = "dense")]
    pub mode: ModeArg,
    /// further variable-name prefixes the weights may lack (they keep their initial values)
    #[arg(long = "allow-missing", value_name = "PREFIX")]
    pub allow_missing: Vec<String>,
    /// require every variable, also `norm0..norm3` in dense mode
    #[arg(long)]
    pub strict: bool,
    /// where to run
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
    /// run the forward this many times (after one warm-up when > 1) and print the timings
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
}

pub fn run(args: &InspectArgs) -> Result<()> {
    match &args.target {
        InspectTarget::Swin(a) => run_swin(a),
    }
}

/// Reads `image` from `args.input` and checks it is `[N, 3, H, W]` floating point.
fn read_image(args: &SwinInspectArgs) -> Result<Tensor> {
    let path = &args.input;
    let mut loaded = crate::tensor_io::read(path)?;
    let Some(image) = loaded.tensors.remove("image") else {
        let mut names: Vec<_> = loaded.tensors.keys().cloned().collect();
        names.sort();
        bail!(
            "{}: no tensor `image` (found: {})",
            path.display(),
            names.join(", ")
        );
    };
    let size = image.size();
    if size.len() != 4 || size[1] != 3 || size.iter().any(|&d| d < 1) {
        bail!(
            "{}: `image` must be [N, 3, H, W], got {size:?}",
            path.display()
        );
    }
    if !matches!(
        image.kind(),
        Kind::Float | Kind::Double | Kind::Half | Kind::BFloat16
    ) {
        bail!(
            "{}: `image` must be floating point (normalised), got {:?}",
            path.display(),
            image.kind()
        );
    }
    Ok(image)
}

fn run_swin(args: &SwinInspectArgs) -> Result<()> {
    let device = match args.device {
        DeviceArg::Cpu => Device::Cpu,
        DeviceArg::Cuda if tch::Cuda::is_available() => Device::Cuda(0),
        DeviceArg::Cuda => {
            bail!("--device cuda: no CUDA device is available (see `pdcast doctor`)")
        }
    };
    let mode = match args.mode {
        ModeArg::Dense => SwinMode::Dense,
        ModeArg::Official => SwinMode::Official,
    };
    let cfg = SwinConfig::tiny().with_mode(mode);
    crate::util::check_output_file(&args.output, &[&args.input, &args.weights])
        .context("--output")?;
    let image = read_image(args)?;
    let (n, _, h, w) = image.size4()?;
    cfg.check_input_size(h, w)
        .with_context(|| format!("{}: `image`", args.input.display()))?;

    let mut vs = nn::VarStore::new(device);
    let model = SwinTransformer::new(vs.root(), &cfg);
    let mut allow = if args.strict {
        vec![]
    } else {
        model.pretrained_allow_missing()
    };
    allow.extend(args.allow_missing.iter().cloned());
    let report = crate::weights::load_strict(&mut vs, &args.weights, &allow)?;
    println!("{report}");

    let x = image.to_device(device).to_kind(Kind::Float);
    let _guard = tch::no_grad_guard();
    let mut times = Vec::new();
    if args.repeat == 0 {
        bail!("--repeat: must be at least 1, got 0");
    }
    let runs = args.repeat;
    if runs > 1 {
        let _ = model.forward_t(&x, false); // warm-up
    }
    let mut outs = Vec::new();
    for _ in 0..runs {
        let t0 = Instant::now();
        outs = model.forward_t(&x, false);
        if let Device::Cuda(i) = device {
            tch::Cuda::synchronize(i as i64);
        }
        times.push(t0.elapsed().as_secs_f64());
    }
    if runs > 1 {
        let mean = times.iter().sum::<f64>() / runs as f64;
        let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
        println!(
            "forward {n}x3x{h}x{w} {:?} threads {}: mean {:.1} ms, min {:.1} ms over {runs} runs",
            device,
            tch::get_num_threads(),
            1e3 * mean,
            1e3 * min
        );
    }

    let tensors: Vec<(String, Tensor)> = outs
        .iter()
        .enumerate()
        .map(|(i, t)| {
            (
                format!("stage{}", i + 1),
                t.to_device(Device::Cpu).contiguous(),
            )
        })
        .collect();
    for (name, t) in &tensors {
        println!("{name} {:?}", t.size());
    }
    let mode_name = match mode {
        SwinMode::Dense => "dense",
        SwinMode::Official => "official",
    };
    let meta = HashMap::from([
        ("pdcast".to_string(), "inspect swin".to_string()),
        ("mode".to_string(), mode_name.to_string()),
        ("weights".to_string(), args.weights.display().to_string()),
        ("input".to_string(), args.input.display().to_string()),
    ]);
    crate::tensor_io::write(&args.output, &tensors, meta)?;
    println!("wrote {}", args.output.display());
    Ok(())
}
