//! The motion probe: a forecaster trained alone (no encoder, no decoders) on multi-scale feature
//! maps that move between frames, scored against the copy (F_t carried forward).
//!
//! Each sample is a smooth random feature field per scale, seen through a window that moves
//! with the sample's own velocity (`Motion::Translate`) or grows with its own zoom rate
//! (`Motion::Zoom`, the ego-motion of a camera driving forward). The maps have the benchmark's
//! trunk shapes (64×192 input, strides 4–32, channels 24–192) and are normalised per position,
//! as the encoder's output norms leave them. k = 4 past frames in, F_{t+1} … F_{t+5} the
//! targets, a mean squared error per scale.
#![allow(dead_code)] // the test and the sweep use different parts
use pdcast::model::forecast::{ForecastConfig, ForecastInit, ForecastModule};
use pdcast::model::st_conv::{StConvConfig, StConvForecast};
use pdcast::model::temporal::{TemporalConfig, TemporalInit, TemporalModule};
use std::collections::BTreeMap;
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// The benchmark trunk's widths, heads and map sizes (embed 24 at 64×192).
pub const CHANNELS: [i64; 4] = [24, 48, 96, 192];
pub const HEADS: [i64; 4] = [1, 2, 4, 8];
pub const SIZES: [(i64, i64); 4] = [(16, 48), (8, 24), (4, 12), (2, 6)];
pub const PAST: i64 = 4;
pub const HORIZONS: [i64; 5] = [1, 2, 3, 4, 5];

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// a velocity per sample, up to `max` stride-4 tokens a frame in each direction
    Translate { max: f64 },
    /// a zoom rate per sample, up to `max` a frame (the window shrinks by exp(−rate) a frame)
    Zoom { max: f64 },
}

/// One batch: per scale the past frames `[B, k, C, H, W]` (oldest first) and, per horizon Δ,
/// per scale the target F_{t+Δ} `[B, C, H, W]`.
pub struct Batch {
    pub past: Vec<Tensor>,
    pub future: BTreeMap<i64, Vec<Tensor>>,
}

/// A smooth field `[B, C, 2H, 2W]` (the window sees its central half): white noise at the
/// window's token grid, upsampled ×2 and blurred, so that its features vary over about two
/// tokens, as an encoder's do at the motion of a frame.
fn field(b: i64, c: i64, h: i64, w: i64) -> Tensor {
    let noise = Tensor::randn([b, c, h, w], (Kind::Float, Device::Cpu));
    noise
        .upsample_bilinear2d([2 * h, 2 * w], false, None, None)
        .avg_pool2d([3, 3], [1, 1], [1, 1], false, false, None::<i64>)
}

/// Per-position layer norm over C (the encoder's output norm at weight 1, bias 0).
fn normalise(x: &Tensor) -> Tensor {
    let c = x.size()[1];
    x.permute([0, 2, 3, 1])
        .layer_norm([c], None::<Tensor>, None::<Tensor>, 1e-5, false)
        .permute([0, 3, 1, 2])
        .contiguous()
}

/// Frame τ (relative to t) of every sample: the window at scale ½·exp(−zoom·τ), shifted by
/// τ·velocity (normalised coordinates of the field, so the motion is the same at every scale).
fn view(f: &Tensor, h: i64, w: i64, vel: &Tensor, zoom: &Tensor, tau: f64) -> Tensor {
    let b = f.size()[0];
    let s = (zoom * -tau).exp() * 0.5; // [B]
    let zero = Tensor::zeros([b], (Kind::Float, Device::Cpu));
    let theta = Tensor::stack(
        &[
            Tensor::stack(&[&s, &zero, &(vel.select(1, 0) * tau)], 1),
            Tensor::stack(&[&zero, &s, &(vel.select(1, 1) * tau)], 1),
        ],
        1,
    ); // [B, 2, 3]
    let grid = Tensor::affine_grid_generator(&theta, [b, f.size()[1], h, w], false);
    normalise(&f.grid_sampler(&grid, 0, 1, false))
}

/// A batch of `b` samples under `motion`, drawn from the current generator.
pub fn batch(b: i64, motion: Motion) -> Batch {
    let opts = (Kind::Float, Device::Cpu);
    let (vel, zoom) = match motion {
        // stride-4 tokens -> normalised units of the field: the window spans 1.0 = W_0 tokens
        Motion::Translate { max } => {
            let v = (Tensor::rand([b, 2], opts) * 2.0 - 1.0) * max;
            let per = Tensor::from_slice(&[1.0 / SIZES[0].1 as f32, 1.0 / SIZES[0].0 as f32]);
            (v * per, Tensor::zeros([b], opts))
        }
        Motion::Zoom { max } => (Tensor::zeros([b, 2], opts), Tensor::rand([b], opts) * max),
    };
    let mut past = Vec::new();
    let mut future: BTreeMap<i64, Vec<Tensor>> = BTreeMap::new();
    for (&c, &(h, w)) in CHANNELS.iter().zip(&SIZES) {
        let f = field(b, c, h, w);
        let frames: Vec<Tensor> = (1 - PAST..=0)
            .map(|tau| view(&f, h, w, &vel, &zoom, tau as f64))
            .collect();
        past.push(Tensor::stack(&frames, 1));
        for d in HORIZONS {
            future
                .entry(d)
                .or_default()
                .push(view(&f, h, w, &vel, &zoom, d as f64));
        }
    }
    Batch { past, future }
}

/// Which forecaster the probe trains.
#[derive(Debug, Clone)]
pub enum Model {
    /// PDCast's spatio-temporal module + recursive forecasting module
    PdCast {
        temporal: TemporalConfig,
        forecast: ForecastConfig,
    },
    /// CoDEPS(+)'s spatio-temporal convolutional block
    StConv(StConvConfig),
}

impl Model {
    /// PDCast at the benchmark's widths with the given inits.
    pub fn pdcast(temporal: TemporalInit, forecast: ForecastInit) -> Self {
        Model::PdCast {
            temporal: TemporalConfig {
                init: temporal,
                ..Default::default()
            },
            forecast: ForecastConfig {
                init: forecast,
                embed_dim: 24,
                num_heads: HEADS.to_vec(),
                ..Default::default()
            },
        }
    }
}

enum Net {
    PdCast(TemporalModule, ForecastModule),
    StConv(StConvForecast),
}

impl Net {
    fn new(p: nn::Path, m: &Model) -> Self {
        match m {
            Model::PdCast { temporal, forecast } => Net::PdCast(
                TemporalModule::new(&p / "temporal", &CHANNELS, &HEADS, PAST, temporal),
                ForecastModule::new(&p / "forecast", &CHANNELS, forecast),
            ),
            Model::StConv(cfg) => Net::StConv(StConvForecast::new(p, &CHANNELS, PAST, cfg)),
        }
    }

    fn forward(&self, past: &[Tensor], train: bool) -> BTreeMap<i64, Vec<Tensor>> {
        match self {
            Net::PdCast(t, f) => f.forward_t(&t.forward_t(past, train), &HORIZONS, train),
            Net::StConv(s) => s.forward_t(past, &HORIZONS, train),
        }
    }
}

/// Mean over scales of the MSE at horizon Δ.
fn mse(pred: &[Tensor], target: &[Tensor]) -> Tensor {
    let n = pred.len() as f64;
    pred.iter()
        .zip(target)
        .map(|(p, t)| (p - t).square().mean(Kind::Float))
        .fold(Tensor::from(0.0f32), |a, b| a + b)
        / n
}

/// The training setting.
#[derive(Debug, Clone)]
pub struct Setting {
    pub model: Model,
    pub motion: Motion,
    pub lr: f64,
    pub steps: usize,
    pub batch: i64,
    /// score the held-out batch every `every` steps
    pub every: usize,
    /// feed every past frame as frame t (the past cut off: the mutation the test must catch)
    pub cut_past: bool,
    pub seed: i64,
}

/// What one run measured.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// (step, error / copy error at Δ = 1, 3, 5) on the held-out batch
    pub curve: Vec<(usize, [f64; 3])>,
    /// first scored step where the error at t+3 is at most half the copy's
    pub half_at: Option<usize>,
    /// L2 norm of the loss gradient at each past frame's features (oldest first), at step 0
    /// and at the last step
    pub frame_grad: [[f64; PAST as usize]; 2],
    pub secs: f64,
}

/// The frames the forecaster is fed: `past` itself, or with the past cut off, every frame
/// replaced by frame t.
fn fed(past: &[Tensor], cut_past: bool) -> Vec<Tensor> {
    past.iter()
        .map(|f| {
            if cut_past {
                f.narrow(1, PAST - 1, 1).expand_as(f).contiguous()
            } else {
                f.shallow_clone()
            }
        })
        .collect()
}

/// The copy's error (F_t carried forward) at Δ = 1, 3, 5 on `held`.
fn copy_errors(held: &Batch) -> [f64; 3] {
    let copy: Vec<Tensor> = held.past.iter().map(|f| f.select(1, PAST - 1)).collect();
    [1i64, 3, 5].map(|d| mse(&copy, &held.future[&d]).double_value(&[]))
}

/// Error / copy error at Δ = 1, 3, 5 on `held`, fed `past`.
fn score(net: &Net, held: &Batch, past: &[Tensor], copy: &[f64; 3]) -> [f64; 3] {
    let out = tch::no_grad(|| net.forward(past, false));
    let mut r = [0.0; 3];
    for (i, d) in [1i64, 3, 5].into_iter().enumerate() {
        r[i] = mse(&out[&d], &held.future[&d]).double_value(&[]) / copy[i];
    }
    r
}

/// Gradient norm of the loss at each past frame.
fn frame_grads(net: &Net, b: &Batch, cut_past: bool) -> [f64; PAST as usize] {
    let past: Vec<Tensor> = b
        .past
        .iter()
        .map(|f| f.detach().set_requires_grad(true))
        .collect();
    let out = net.forward(&fed(&past, cut_past), true);
    let loss = loss_of(&out, b);
    let g = Tensor::run_backward(&[loss], &past, false, false);
    let mut n = [0.0; PAST as usize];
    for gs in &g {
        for (j, v) in n.iter_mut().enumerate() {
            *v += gs
                .select(1, j as i64)
                .square()
                .sum(Kind::Float)
                .double_value(&[]);
        }
    }
    n.map(f64::sqrt)
}

fn loss_of(out: &BTreeMap<i64, Vec<Tensor>>, b: &Batch) -> Tensor {
    HORIZONS
        .iter()
        .map(|d| mse(&out[d], &b.future[d]))
        .fold(Tensor::from(0.0f32), |a, x| a + x)
        / HORIZONS.len() as f64
}

/// Train `s.model` with Adam on fresh batches; score a fixed held-out batch.
pub fn run(s: &Setting) -> Outcome {
    // one thread: the maps are small, and a second one only waits on the first
    tch::set_num_threads(1);
    let start = std::time::Instant::now();
    tch::manual_seed(1000 + s.seed);
    let held = batch(16, s.motion);
    tch::manual_seed(s.seed);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Net::new(vs.root(), &s.model);
    let mut opt = nn::Adam::default().build(&vs, s.lr).unwrap();
    let held_past = fed(&held.past, s.cut_past);
    let copy = copy_errors(&held);
    let mut curve = vec![(0, score(&net, &held, &held_past, &copy))];
    let probe = batch(s.batch, s.motion);
    let g0 = frame_grads(&net, &probe, s.cut_past);
    let mut half_at = None;
    for step in 1..=s.steps {
        let b = batch(s.batch, s.motion);
        let b = Batch {
            past: fed(&b.past, s.cut_past),
            future: b.future,
        };
        let loss = loss_of(&net.forward(&b.past, true), &b);
        opt.backward_step(&loss);
        if step % s.every == 0 || step == s.steps {
            let r = score(&net, &held, &held_past, &copy);
            if half_at.is_none() && r[1] <= 0.5 {
                half_at = Some(step);
            }
            curve.push((step, r));
        }
    }
    let g1 = frame_grads(&net, &probe, s.cut_past);
    Outcome {
        curve,
        half_at,
        frame_grad: [g0, g1],
        secs: start.elapsed().as_secs_f64(),
    }
}
