//! Spatio-temporal feature extraction (PDCast paper §III-A, Fig. 3a–b).
//!
//! Spatial: the Swin-T encoder runs on every past frame (shared weights; the frames are batched
//! through it as one `[B*T, 3, H, W]` tensor). Temporal, per scale s with C_s channels:
//! `DPC(cat[F_{t-3}, F_{t-2}, F_{t-1}])` (3·C_s -> C_s), concatenated with `F_t` (2·C_s), then a
//! Swin stage: Swin blocks at 2·C_s (W-MSA then SW-MSA) and a patch merging layer. PDCast keeps
//! multi-scale outputs at strides 4/8/16/32 with the encoder's widths, so the merging here is
//! *temporal*: like Swin's `PatchMerging` (LayerNorm over the concatenated patches, then a linear
//! reduction) but over the two temporal halves of a position (context, current) rather than over a
//! 2×2 spatial neighbourhood: 2·C_s -> C_s at the same resolution (docs/architecture.md).
//!
//! Names: `temporal.{s}.dpc.…`, `temporal.{s}.blocks.{j}.…` (Swin block names), `temporal.{s}.merge.{norm,reduction}`.
use crate::model::dpc::Dpc;
use crate::model::swin::{nchw_to_tokens, tokens_to_nchw, BlockConfig, SwinTransformerBlock};
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module, ModuleT};
use tch::Tensor;

/// The `model.temporal:` section.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TemporalConfig {
    /// Swin blocks of the temporal stage (paper: "a Swin Transformer block"; 2 = one W-MSA +
    /// SW-MSA pair, Swin paper Fig. 3b)
    pub depth: usize,
    /// DPC branch width as a multiple of the scale's channels C_s (APSNet pattern, see
    /// docs/architecture.md)
    pub dpc_branch_mult: f64,
    /// how the module starts (the paper gives none): `default` (random, the default), `copy`,
    /// `copy_open` or `copy_gate` ([`TemporalInit`]); docs/results.md, variant `temporal_gate`
    pub init: TemporalInit,
    /// the frames the DPC reads: `earlier` (default, the paper's F_{t-1}, F_{t-2}, F_{t-3}) or
    /// `all` (the k frames, F_t among them; not the paper's module, variant `dpc_all_gate`)
    pub dpc_frames: DpcFrames,
}

/// `model.temporal.dpc_frames`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum DpcFrames {
    /// the paper: "a DPC module processes earlier frames (F_{t-1}, F_{t-2}, F_{t-3})"
    #[default]
    Earlier,
    /// the k frames, F_t among them, so the context can compare frame t with the ones before it
    /// before the merge, as CoDEPS(+)'s block does with its k frames
    All,
}

/// `model.temporal.init`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum TemporalInit {
    /// random: timm's Swin init for the blocks, tch's Kaiming-uniform reduction
    #[default]
    Default,
    /// the module starts as the newest frame's features: the DPC's output zeroed (its
    /// projection's BN affine), Swin blocks with zeroed residual branches, and a merge reduction
    /// that selects the F_t half scaled by 1/√2, which undoes the merge LayerNorm exactly when
    /// F_t is normalised per position (the encoder's output norms at weight 1, bias 0, as after
    /// loading a Swin-T file); the context then reaches the output only through the LayerNorm's
    /// per-position mean and variance, a saddle that 250 fine-tuning steps do not leave
    Copy,
    /// `copy` with the reduction's context half at its random init: still F_t exactly at the
    /// start (the context half of the LayerNorm's output is zero while the context is), and the
    /// context's content reaches the output at first order from the first step
    CopyOpen,
    /// `copy` with the context switched on and gated, as CoDEPS(+) gates its forecast with a
    /// zero-initialised last convolution: the DPC's output at scale [`GATE_SCALE`] (its
    /// projection's BN weight), the reduction's context half zero, so that half gets a gradient
    /// from the first step; the output is F_t up to the context's share of the LayerNorm's
    /// statistics (about 2 %, `copy_gate_starts_near_the_copy_and_opens_the_context_half`)
    CopyGate,
}

/// The DPC's output scale under `temporal.init: copy_gate`: small, so that the context's share
/// of the merge LayerNorm's statistics moves F_t by about 2 % (mostly a shift of its mean), and not so small that the context
/// the gate learns to let in stays negligible within a fine-tuning (Adam moves each weight by
/// about the learning rate a step, whatever its gradient's scale).
pub const GATE_SCALE: f64 = 0.1;

impl Default for TemporalConfig {
    fn default() -> Self {
        Self {
            depth: 2,
            dpc_branch_mult: 1.0,
            init: TemporalInit::Default,
            dpc_frames: DpcFrames::Earlier,
        }
    }
}

/// One scale of the temporal module.
#[derive(Debug)]
pub struct TemporalScale {
    dpc: Dpc,
    blocks: Vec<SwinTransformerBlock>,
    merge_norm: nn::LayerNorm,
    merge_reduction: nn::Linear,
    past: i64,
    /// frames the DPC reads: the first `dpc_in` of the k (k − 1 or k)
    dpc_in: i64,
}

impl TemporalScale {
    /// Scale with `c` channels and `heads` attention heads in the encoder; `past` frames (k).
    pub fn new(p: nn::Path, c: i64, heads: i64, past: i64, cfg: &TemporalConfig) -> Self {
        let branch = ((c as f64 * cfg.dpc_branch_mult).round() as i64).max(1);
        let dpc_in = match cfg.dpc_frames {
            DpcFrames::Earlier => past - 1,
            DpcFrames::All => past,
        };
        let dpc = Dpc::new(&p / "dpc", dpc_in * c, branch, c);
        let bcfg = BlockConfig::new(2 * c, 2 * heads);
        let blocks: Vec<SwinTransformerBlock> = (0..cfg.depth)
            .map(|j| SwinTransformerBlock::new(&p / "blocks" / j, &bcfg, j % 2 == 1, 0.0))
            .collect();
        let ln = nn::LayerNormConfig {
            eps: 1e-5,
            ..Default::default()
        };
        let merge_norm = nn::layer_norm(&p / "merge" / "norm", vec![2 * c], ln);
        let merge_reduction = nn::linear(
            &p / "merge" / "reduction",
            2 * c,
            c,
            nn::LinearConfig {
                bias: false,
                ..Default::default()
            },
        );
        if matches!(
            cfg.init,
            TemporalInit::Copy | TemporalInit::CopyOpen | TemporalInit::CopyGate
        ) {
            // context = 0 exactly; the Swin blocks are identities
            dpc.zero_output();
            for b in &blocks {
                b.zero_residual_branches();
            }
            // For z = cat[0, F_t] with F_t normalised per position (mean 0, variance 1, as the
            // encoder's output norms leave it at their initial weight 1, bias 0), LN_2C(z) is
            // cat[0, √2·F_t]: the reduction takes that half times 1/√2 and returns F_t itself
            // copy_open keeps the context half at its random init: it multiplies LN's context
            // half, which is zero while the context is
            let context_half = (cfg.init == TemporalInit::CopyOpen)
                .then(|| merge_reduction.ws.narrow(1, 0, c).copy());
            crate::model::layers::select_input_init(
                &merge_reduction,
                c,
                std::f64::consts::FRAC_1_SQRT_2,
            );
            if let Some(h) = context_half {
                tch::no_grad(|| merge_reduction.ws.narrow(1, 0, c).copy_(&h));
            }
            // copy_gate: the context on at a small scale, the reduction's context half (zero)
            // the gate
            if cfg.init == TemporalInit::CopyGate {
                dpc.scale_output(GATE_SCALE);
            }
        }
        Self {
            dpc,
            blocks,
            merge_norm,
            merge_reduction,
            past,
            dpc_in,
        }
    }

    /// The DPC's context of the frames it reads (the earlier ones, or all k).
    ///
    /// # Shapes
    /// `frames`: `[B, T, C, H, W]` (oldest first, T = k) -> `[B, C, H, W]`
    fn context(&self, frames: &Tensor, train: bool) -> Tensor {
        let (_, _, c, h, w) = frames.size5().expect("temporal: [B, T, C, H, W]");
        let n = self.dpc_in;
        // -1: the batch size stays out of a TorchScript trace
        let read = frames.narrow(1, 0, n).reshape([-1, n * c, h, w]); // [B, nC, H, W]
        self.dpc.forward_t(&read, train)
    }

    /// # Shapes
    /// `frames`: `[B, T, C, H, W]` (oldest first, T = k) -> `F_t`: `[B, C, H, W]`
    pub fn forward_t(&self, frames: &Tensor, train: bool) -> Tensor {
        let t = frames.size()[1];
        debug_assert_eq!(t, self.past);
        let current = frames.select(1, t - 1); // [B, C, H, W]
        let context = self.context(frames, train); // [B, C, H, W]
        let (mut x, h, w) = nchw_to_tokens(&Tensor::cat(&[context, current], 1)); // [B, H*W, 2C]
        for blk in &self.blocks {
            x = blk.forward_tokens_t(&x, h, w, None, train);
        }
        let x = self.merge_reduction.forward(&self.merge_norm.forward(&x)); // [B, H*W, C]
        tokens_to_nchw(&x, h, w)
    }
}

/// The temporal module over all scales.
#[derive(Debug)]
pub struct TemporalModule {
    scales: Vec<TemporalScale>,
}

impl TemporalModule {
    /// `channels`/`heads` per scale, as the encoder reports them; `past` = k frames.
    pub fn new(
        p: nn::Path,
        channels: &[i64],
        heads: &[i64],
        past: i64,
        cfg: &TemporalConfig,
    ) -> Self {
        let scales = channels
            .iter()
            .zip(heads)
            .enumerate()
            .map(|(s, (&c, &hd))| TemporalScale::new(&p / s, c, hd, past, cfg))
            .collect();
        Self { scales }
    }

    /// # Shapes
    /// per scale `[B, T, C_s, H_s, W_s]` -> per scale `[B, C_s, H_s, W_s]`
    pub fn forward_t(&self, per_scale: &[Tensor], train: bool) -> Vec<Tensor> {
        self.scales
            .iter()
            .zip(per_scale)
            .map(|(m, f)| m.forward_t(f, train))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::OptimizerConfig;
    use tch::{Device, Kind};

    #[test]
    fn keeps_scale_shape_and_uses_every_frame() {
        let vs = nn::VarStore::new(Device::Cpu);
        let m = TemporalScale::new(vs.root(), 8, 2, 4, &TemporalConfig::default());
        let f = Tensor::randn([2, 4, 8, 5, 9], (Kind::Float, Device::Cpu));
        let y = m.forward_t(&f, false);
        assert_eq!(y.size(), vec![2, 8, 5, 9]);
        for t in 0..4 {
            let g = f.copy();
            let _ = g.select(1, t).g_add_scalar_(1.0);
            let d = (m.forward_t(&g, false) - &y).abs().max().double_value(&[]);
            assert!(d > 1e-6, "frame {t} has no influence");
        }
        // batch elements stay independent
        let g = f.copy();
        let _ = g.select(0, 1).g_add_scalar_(1.0);
        let d0 = (m.forward_t(&g, false).select(0, 0) - y.select(0, 0))
            .abs()
            .max()
            .double_value(&[]);
        assert_eq!(d0, 0.0);
        assert!(vs.variables().contains_key("merge.reduction.weight"));
        assert!(vs.variables().contains_key("blocks.1.attn.qkv.weight"));
    }

    /// Past frames as the encoder's output norms leave them (weight 1, bias 0): per position,
    /// normalised over C = 8.
    fn normalised_frames() -> Tensor {
        let raw = Tensor::randn([2, 4, 8, 5, 9], (Kind::Float, Device::Cpu)) * 3.0 + 1.0;
        raw.permute([0, 1, 3, 4, 2])
            .layer_norm([8], None::<Tensor>, None::<Tensor>, 1e-5, false)
            .permute([0, 1, 4, 2, 3])
    }

    /// The gradient's L1 norm at the context's last BN weight (the DPC's output scale, zero
    /// under both copy inits), for a squared error against a fixed target.
    fn context_scale_gradient(init: TemporalInit) -> f64 {
        tch::manual_seed(5);
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = TemporalConfig {
            init,
            ..Default::default()
        };
        let m = TemporalScale::new(vs.root(), 8, 2, 4, &cfg);
        let f = normalised_frames();
        let target = Tensor::randn([2, 8, 5, 9], (Kind::Float, Device::Cpu));
        let y = m.forward_t(&f, true);
        assert!((&y - f.select(1, 3)).abs().max().double_value(&[]) < 1e-4);
        (y - &target)
            .pow_tensor_scalar(2)
            .sum(Kind::Float)
            .backward();
        let g = vs.variables()["dpc.conv.bn.weight"].grad();
        g.abs().sum(Kind::Float).double_value(&[])
    }

    #[test]
    fn copy_open_starts_as_the_copy_and_lets_the_context_in_at_first_order() {
        // under `copy` the context reaches the output only through the LayerNorm's statistics;
        // under `copy_open` through the reduction's context half too
        let closed = context_scale_gradient(TemporalInit::Copy);
        let open = context_scale_gradient(TemporalInit::CopyOpen);
        assert!(closed > 0.0);
        assert!(open > 5.0 * closed, "open {open}, closed {closed}");
    }

    #[test]
    fn copy_gate_starts_near_the_copy_and_opens_the_context_half() {
        tch::manual_seed(4);
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = TemporalConfig {
            init: TemporalInit::CopyGate,
            ..Default::default()
        };
        let m = TemporalScale::new(vs.root(), 8, 2, 4, &cfg);
        let f = normalised_frames();
        let current = f.select(1, 3);
        let y = m.forward_t(&f, true);
        // near F_t, not exactly: the context's share of the LayerNorm's statistics
        let rel = ((&y - &current).norm().double_value(&[])) / current.norm().double_value(&[]);
        assert!(rel > 1e-4 && rel < 0.05, "relative distance to F_t {rel}");
        // every frame already moves the output a little (through the statistics)
        let g = f.copy();
        let _ = g.select(1, 0).g_add_scalar_(1.0);
        assert!((m.forward_t(&g, true) - &y).abs().max().double_value(&[]) > 0.0);
        // the gate (the reduction's context half, zero) gets a gradient at once, and it is of
        // the order of the F_t half's: the context's content, not its statistics
        let target = Tensor::randn([2, 8, 5, 9], (Kind::Float, Device::Cpu));
        (y - &target)
            .pow_tensor_scalar(2)
            .sum(Kind::Float)
            .backward();
        let w = vs.variables()["merge.reduction.weight"].shallow_clone();
        let half = |o: i64| {
            w.grad()
                .narrow(1, o, 8)
                .abs()
                .sum(Kind::Float)
                .double_value(&[])
        };
        let (ctx, cur) = (half(0), half(8));
        assert!(ctx > 1e-3 * cur, "context half {ctx}, current half {cur}");
        let zero = w.narrow(1, 0, 8).abs().max().double_value(&[]);
        assert_eq!(zero, 0.0);
        // the DPC itself is reached only through the (zero) gate and the statistics: its inner
        // layers learn once the gate opens
        let bn = vs.variables()["dpc.conv.bn.weight"].shallow_clone();
        assert!((bn - GATE_SCALE).abs().max().double_value(&[]) < 1e-7);
    }

    /// `dpc_frames: all` reads frame t in the context, `earlier` does not; under `copy` both
    /// start as F_t exactly.
    #[test]
    fn the_context_reads_frame_t_only_under_dpc_frames_all() {
        for (frames, reads_t) in [(DpcFrames::Earlier, false), (DpcFrames::All, true)] {
            tch::manual_seed(6);
            let vs = nn::VarStore::new(Device::Cpu);
            let cfg = TemporalConfig {
                init: TemporalInit::CopyGate,
                dpc_frames: frames,
                ..Default::default()
            };
            let m = TemporalScale::new(vs.root(), 8, 2, 4, &cfg);
            let f = normalised_frames();
            let ctx = m.context(&f, false);
            for (j, expect) in [(0, true), (3, reads_t)] {
                let g = f.copy();
                let _ = g.select(1, j).g_add_scalar_(1.0);
                let d = (m.context(&g, false) - &ctx).abs().max().double_value(&[]);
                assert_eq!(
                    d > 1e-6,
                    expect,
                    "{frames:?}: frame {j} moves the context by {d}"
                );
            }
            let copy = TemporalScale::new(
                vs.root() / "copy",
                8,
                2,
                4,
                &TemporalConfig {
                    init: TemporalInit::Copy,
                    ..cfg.clone()
                },
            );
            let d = (copy.forward_t(&f, false) - f.select(1, 3)).abs().max();
            assert!(d.double_value(&[]) < 1e-4, "{frames:?}: copy is not F_t");
        }
    }

    #[test]
    fn copy_init_passes_the_current_frame_on_exactly() {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = TemporalConfig {
            init: TemporalInit::Copy,
            ..Default::default()
        };
        let m = TemporalScale::new(vs.root(), 8, 2, 4, &cfg);
        let f = normalised_frames();
        for train in [false, true] {
            let y = m.forward_t(&f, train);
            let d = (&y - f.select(1, 3)).abs().max().double_value(&[]);
            assert!(d < 1e-4, "train {train}: {d}");
        }
        // trainable: the context's last BN, the blocks and the reduction get a gradient now,
        // the rest of the DPC after the first update
        let mut opt = nn::Adam::default().build(&vs, 1e-3).unwrap();
        let target = Tensor::randn([2, 8, 5, 9], (Kind::Float, Device::Cpu));
        let loss = (m.forward_t(&f, true) - &target)
            .pow_tensor_scalar(2)
            .sum(Kind::Float);
        opt.zero_grad();
        loss.backward();
        let vars = vs.variables();
        let grad = |k: &str| vars[k].grad().abs().sum(Kind::Float).double_value(&[]);
        assert!(grad("dpc.conv.bn.weight") > 0.0);
        assert!(grad("blocks.0.mlp.fc2.weight") > 0.0);
        assert!(grad("merge.reduction.weight") > 0.0);
        assert_eq!(grad("dpc.convs.0.pointwise_conv.conv.weight"), 0.0);
        opt.step();
        let loss = (m.forward_t(&f, true) - &target)
            .pow_tensor_scalar(2)
            .sum(Kind::Float);
        opt.zero_grad();
        loss.backward();
        assert!(grad("dpc.convs.0.pointwise_conv.conv.weight") > 0.0);
        let g = vars["merge.reduction.weight"].grad();
        assert!(g.narrow(1, 0, 8).abs().sum(Kind::Float).double_value(&[]) > 0.0);
    }
}
