//! Where a training step's time goes: each part of the model and each loss, built alone with the
//! run's config, fed inputs of the shapes it sees in a step, timed forward and backward
//! (`Σ (out · g)` with a fixed random `g`, so every output's backward runs on a dense gradient).
use pdcast::config::Config;
use pdcast::data::batch::Batch;
use pdcast::loss::{bootstrapped_cross_entropy, center_loss, offset_loss};
use pdcast::model::adapter::FeatureAdapter;
use pdcast::model::depth_decoder::DepthDecoder;
use pdcast::model::forecast::ForecastModule;
use pdcast::model::panoptic_decoder::{InstanceHead, SemanticHead};
use pdcast::model::pose::PoseNet;
use pdcast::model::swin::SwinTransformer;
use pdcast::model::task::ForecastTask;
use pdcast::model::temporal::TemporalModule;
use std::time::Instant;
use tch::{nn, Device, Kind, Tensor};

/// Time of one part, seconds per step.
pub struct PartTime {
    pub name: String,
    pub forward: f64,
    pub backward: f64,
}

/// Seconds of the calling thread's CPU time (`/proc/thread-self/stat`, 10 ms ticks): with one
/// intra-op thread, a clock that other processes on the machine do not inflate.
pub fn thread_cpu() -> f64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap_or_default();
    // fields after the parenthesised command: state is field 3, utime 14, stime 15
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = rest
        .split_whitespace()
        .map(|x| x.parse().unwrap_or(0.0))
        .collect();
    (f.get(11).unwrap_or(&0.0) + f.get(12).unwrap_or(&0.0)) / 100.0
}

/// The bench clock in seconds: wall time, or with `PDCAST_BENCH_CLOCK=cpu` the thread's CPU time.
pub fn now() -> f64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    if std::env::var("PDCAST_BENCH_CLOCK").as_deref() == Ok("cpu") {
        thread_cpu()
    } else {
        START.get_or_init(Instant::now).elapsed().as_secs_f64()
    }
}

/// Times `f` (forward) and the backward of its outputs, `reps` times after one warm-up.
fn time_part(name: &str, reps: usize, f: &dyn Fn() -> Vec<Tensor>) -> PartTime {
    let (mut fw, mut bw) = (0.0, 0.0);
    for i in 0..=reps {
        let t0 = now();
        let outs = f();
        let t1 = now();
        let loss = outs
            .iter()
            .filter(|o| o.requires_grad())
            .map(|o| (o * o.randn_like().detach()).sum(Kind::Float))
            .reduce(|a, b| a + b);
        let t2 = now();
        if let Some(l) = loss {
            l.backward();
        }
        let t3 = now();
        if i > 0 {
            fw += t1 - t0;
            bw += t3 - t2;
        }
    }
    PartTime {
        name: name.to_string(),
        forward: fw / reps as f64,
        backward: bw / reps as f64,
    }
}

fn leaf(shape: &[i64], dev: Device) -> Tensor {
    Tensor::randn(shape, (Kind::Float, dev)).set_requires_grad(true)
}

/// Every part of a PDCast step at the batch's shapes; `task` supplies the losses' settings.
pub fn profile_parts(
    cfg: &Config,
    task: &ForecastTask,
    batch: &Batch,
    reps: usize,
) -> Vec<PartTime> {
    let dev = task.vs.device();
    let vs = nn::VarStore::new(dev);
    let root = vs.root();
    let m = &cfg.model;
    let (b, t, _, h, w) = batch.images.size5().unwrap();
    let horizons = batch.horizons();
    let nk = horizons.len() as i64;
    let encoder = SwinTransformer::new(&root / "encoder", &m.encoder);
    let ch = encoder.out_channels().to_vec();
    let temporal = TemporalModule::new(
        &root / "temporal",
        &ch,
        &m.encoder.num_heads,
        t,
        &m.temporal,
    );
    let forecast = ForecastModule::new(&root / "forecast", &ch, &m.forecast);
    let adapter = FeatureAdapter::new(&root / "adapter", &ch, m.decoder_channels);
    let dec_ch = adapter.out_channels();
    let depth = DepthDecoder::new(&root / "depth_head", &dec_ch, &m.depth_decoder);
    let ncls = cfg.data.label_set.num_classes() as i64;
    let semantic = SemanticHead::new(&root / "semantic_head", &dec_ch, ncls);
    let instance = InstanceHead::new(&root / "instance_head", &dec_ch, false);
    let pose = PoseNet::new(&root / "pose");

    let strides = [4i64, 8, 16, 32];
    // images need no gradient (as in a step); every feature input does
    let frames = Tensor::rand([b * t, 3, h, w], (Kind::Float, dev));
    let per_scale: Vec<Tensor> = strides
        .iter()
        .zip(&ch)
        .map(|(s, c)| leaf(&[b, t, *c, h / s, w / s], dev))
        .collect();
    let f_t: Vec<Tensor> = strides
        .iter()
        .zip(&ch)
        .map(|(s, c)| leaf(&[b, *c, h / s, w / s], dev))
        .collect();
    // K horizons' swin features batched [K*B, ...]
    let f_k: Vec<Tensor> = strides
        .iter()
        .zip(&ch)
        .map(|(s, c)| leaf(&[nk * b, *c, h / s, w / s], dev))
        .collect();
    let dec_in: Vec<Tensor> = (0..5)
        .map(|i| leaf(&[nk * b, dec_ch[i], h >> (i + 1), w >> (i + 1)], dev))
        .collect();
    // distinct (earlier, later) frame pairs of the photometric sources
    let npairs = pdcast::model::task::pose_pairs(batch).0.len() as i64;
    let pairs = Tensor::randn([npairs * b, 6, h, w], (Kind::Float, dev));
    let train = true;
    let mut out = vec![
        time_part("encoder (all past frames)", reps, &|| {
            encoder.forward_t(&frames, train)
        }),
        time_part("temporal module", reps, &|| {
            temporal.forward_t(&per_scale, train)
        }),
        time_part("forecasting (all horizons)", reps, &|| {
            forecast
                .forward_t(&f_t, &horizons, train)
                .into_values()
                .flatten()
                .collect()
        }),
        time_part("adapter (all horizons)", reps, &|| adapter.forward(&f_k)),
        time_part("depth decoder (all horizons)", reps, &|| {
            depth.forward_t(&dec_in, train).disp.into()
        }),
        time_part("semantic head (all horizons)", reps, &|| {
            vec![semantic.forward_t(&dec_in, train)]
        }),
        time_part("instance head (all horizons)", reps, &|| {
            let o = instance.forward_t(&dec_in, train);
            vec![o.center, o.offset]
        }),
        time_part("PoseNet (all pairs)", reps, &|| {
            let (aa, t) = pose.pair_parameters(&pairs, train);
            vec![aa, t]
        }),
    ];
    // losses on leaf predictions of the decoders' output shapes
    let sem = leaf(&[b, ncls, h, w], dev);
    let cen = leaf(&[b, 1, h, w], dev);
    let off = leaf(&[b, 2, h, w], dev);
    if let Some(p) = batch.targets.iter().find_map(|t| t.panoptic.as_ref()) {
        let hpm = &task.loss.hard_pixel_mining;
        out.push(time_part("semantic loss (all horizons)", reps, &|| {
            (0..nk)
                .map(|_| {
                    bootstrapped_cross_entropy(&sem, &p.semantic, Some(&p.semantic_weights), hpm)
                        .unwrap()
                })
                .collect()
        }));
        out.push(time_part(
            "centre + offset losses (all horizons)",
            reps,
            &|| {
                (0..nk)
                    .flat_map(|_| {
                        [
                            center_loss(&cen, &p.center, Some(&p.center_weights)).unwrap(),
                            offset_loss(&off, &p.offset, Some(&p.offset_weights)).unwrap(),
                        ]
                    })
                    .collect()
            },
        ));
    }
    let poses: Vec<Vec<Tensor>> = tch::no_grad(|| task.poses(batch, false));
    let ks: Vec<usize> = (0..batch.targets.len()).collect();
    let disps: Vec<Tensor> = (0..4)
        .map(|s| leaf(&[nk * b, 1, h >> s, w >> s], dev))
        .collect();
    out.push(time_part(
        "photometric + smoothness (all horizons)",
        reps,
        &|| {
            let per_h: Vec<Vec<Tensor>> = disps.iter().map(|d| d.sigmoid().chunk(nk, 0)).collect();
            let per_k: Vec<Vec<Tensor>> = (0..nk as usize)
                .map(|k| per_h.iter().map(|s| s[k].shallow_clone()).collect())
                .collect();
            let refs: Vec<&[Tensor]> = per_k.iter().map(|v| v.as_slice()).collect();
            let (p, sm) = task
                .photometric_terms(batch, &ks, &refs, &poses, None)
                .unwrap();
            vec![p, sm]
        },
    ));
    out
}
