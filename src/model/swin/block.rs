//! `SwinTransformerBlock` (Swin paper §3.2, Fig. 3b) and its `Mlp`.
//!
//! microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` `SwinTransformerBlock` for
//! the names (`norm1`, `attn`, `norm2`, `mlp.fc1`, `mlp.fc2`) and the official mode;
//! Swin-Transformer-Semantic-Segmentation @ 87e6f905 `mmseg/models/backbones/swin_transformer.py`
//! for the dense mode's order pad -> roll -> attention -> unroll -> crop
//! (docs/swin.md, "Decisions").
use tch::nn::{self, Module};
use tch::Tensor;

use super::attention::{linear_init, WindowAttention};
use super::config::{SwinConfig, SwinMode};
use super::ops::{
    drop_path, dropout, pad_bottom_right_nhwc, round_up, shifted_window_mask, window_partition,
    window_reverse,
};

/// What a Swin block needs besides its position: width, heads, window and the mode.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockConfig {
    /// token channels C
    pub dim: i64,
    /// attention heads (C must be divisible by it)
    pub num_heads: i64,
    /// window side in tokens
    pub window_size: i64,
    /// MLP hidden width / C
    pub mlp_ratio: f64,
    /// bias in the qkv projection
    pub qkv_bias: bool,
    /// dropout in the MLP and after the attention projection
    pub drop: f64,
    /// dropout on the attention weights
    pub attn_drop: f64,
    /// dense (always shift, pad before roll) or official (no shift where `min(H, W) <= window`)
    pub mode: SwinMode,
}

impl BlockConfig {
    /// Swin-T defaults for everything but width and heads: window 7, MLP ratio 4, qkv bias,
    /// no dropout, dense mode.
    pub fn new(dim: i64, num_heads: i64) -> Self {
        Self {
            dim,
            num_heads,
            window_size: 7,
            mlp_ratio: 4.0,
            qkv_bias: true,
            drop: 0.0,
            attn_drop: 0.0,
            mode: SwinMode::Dense,
        }
    }

    /// The blocks of encoder stage `stage` of `cfg` (width `embed_dim * 2^stage`).
    pub fn for_stage(cfg: &SwinConfig, stage: usize) -> Self {
        Self {
            dim: cfg.embed_dim << stage,
            num_heads: cfg.num_heads[stage],
            window_size: cfg.window_size,
            mlp_ratio: cfg.mlp_ratio,
            qkv_bias: cfg.qkv_bias,
            drop: cfg.drop_rate,
            attn_drop: cfg.attn_drop_rate,
            mode: cfg.mode,
        }
    }
}

/// Transformer MLP: `fc1` (C -> rC), exact GELU, dropout, `fc2` (rC -> C), dropout.
#[derive(Debug)]
pub struct Mlp {
    fc1: nn::Linear,
    fc2: nn::Linear,
    drop: f64,
}

impl Mlp {
    pub fn new(p: nn::Path, dim: i64, hidden: i64, drop: f64) -> Self {
        Self {
            fc1: linear_init(&p / "fc1", dim, hidden, true),
            fc2: linear_init(&p / "fc2", hidden, dim, true),
            drop,
        }
    }
}

impl Mlp {
    /// Zero `fc2`: the MLP branch adds nothing until trained.
    pub(crate) fn zero_output(&self) {
        super::attention::zero_linear(&self.fc2);
    }
}

impl nn::ModuleT for Mlp {
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        // [..., C] -> [..., C]
        let x = dropout(&self.fc1.forward(x).gelu("none"), self.drop, train); // exact erf GELU
        dropout(&self.fc2.forward(&x), self.drop, train)
    }
}

pub(crate) fn layer_norm(p: nn::Path, dim: i64) -> nn::LayerNorm {
    // eps 1e-5, weight 1, bias 0: torch.nn.LayerNorm defaults, as in OFF and SEG
    nn::layer_norm(p, vec![dim], nn::LayerNormConfig::default())
}

/// One (shifted-)window transformer block:
/// `x = x + drop_path(W-MSA(norm1(x)))`, `x = x + drop_path(mlp(norm2(x)))`.
#[derive(Debug)]
pub struct SwinTransformerBlock {
    norm1: nn::LayerNorm,
    attn: WindowAttention,
    norm2: nn::LayerNorm,
    mlp: Mlp,
    window_size: i64,
    /// cyclic shift of the shifted blocks (`window/2`), 0 for regular ones
    shift_size: i64,
    drop_path: f64,
    mode: SwinMode,
}

impl SwinTransformerBlock {
    /// Zero both residual branches (attention output projection, MLP `fc2`), so the block starts
    /// as the identity (the "zero-init residual" of ReZero / Goyal et al.).
    pub fn zero_residual_branches(&self) {
        self.attn.zero_output();
        self.mlp.zero_output();
    }

    /// A block at `p`; `shifted` selects SW-MSA (odd blocks of a stage), `drop_path` is its
    /// stochastic-depth rate.
    pub fn new(p: nn::Path, cfg: &BlockConfig, shifted: bool, drop_path: f64) -> Self {
        let hidden = (cfg.dim as f64 * cfg.mlp_ratio) as i64;
        Self {
            norm1: layer_norm(&p / "norm1", cfg.dim),
            attn: WindowAttention::new(
                &p / "attn",
                cfg.dim,
                cfg.window_size,
                cfg.num_heads,
                cfg.qkv_bias,
                cfg.attn_drop,
                cfg.drop,
            ),
            norm2: layer_norm(&p / "norm2", cfg.dim),
            mlp: Mlp::new(&p / "mlp", cfg.dim, hidden, cfg.drop),
            window_size: cfg.window_size,
            shift_size: if shifted { cfg.window_size / 2 } else { 0 },
            drop_path,
            mode: cfg.mode,
        }
    }

    /// Cyclic shift used on an `h`×`w` map: dense mode always shifts the shifted blocks; official
    /// mode turns the shift off where `min(h, w) <= window` (OFF `SwinTransformerBlock.__init__`).
    pub fn shift_at(&self, h: i64, w: i64) -> i64 {
        match self.mode {
            SwinMode::Official if h.min(w) <= self.window_size => 0,
            _ => self.shift_size,
        }
    }

    /// The region mask `[nW, N, N]` this block adds on an `h`×`w` map (built on the grid padded to
    /// the window), or `None` where it does not shift. Blocks of one stage with the same window and
    /// shift share it ([`BasicLayer`](super::BasicLayer) builds it once per forward, like SEG).
    pub fn attn_mask(&self, h: i64, w: i64, like: &Tensor) -> Option<Tensor> {
        let shift = self.shift_at(h, w);
        (shift > 0).then(|| {
            let ws = self.window_size;
            shifted_window_mask(
                round_up(h, ws),
                round_up(w, ws),
                ws,
                shift,
                like.kind(),
                like.device(),
            )
        })
    }

    /// Forward on tokens.
    ///
    /// # Shapes
    /// - `x`: `[B, H*W, C]`, row-major tokens of an `h`×`w` map
    /// - `mask`: the stage's [`attn_mask`](Self::attn_mask) for `h`×`w`, or `None` to build it here
    /// - returns `[B, H*W, C]`
    pub fn forward_tokens_t(
        &self,
        x: &Tensor,
        h: i64,
        w: i64,
        mask: Option<&Tensor>,
        train: bool,
    ) -> Tensor {
        // [B, H*W, C] -> [B, H*W, C]
        let (_, l, c) = x
            .size3()
            .expect("SwinTransformerBlock: input must be [B, H*W, C]");
        assert_eq!(
            l,
            h * w,
            "SwinTransformerBlock: {l} tokens for a {h}x{w} map"
        );
        let ws = self.window_size;
        let (hp, wp) = (round_up(h, ws), round_up(w, ws));
        let shift = self.shift_at(h, w);

        // -1 for B here and below: the batch size stays out of a TorchScript trace
        let y = self.norm1.forward(x).view([-1, h, w, c]); // [B, H, W, C]
                                                           // pad after norm1: padded tokens are exact zeros and are not masked (as in SEG)
        let y = pad_bottom_right_nhwc(&y, hp - h, wp - w); // [B, Hp, Wp, C]
        let y = if shift > 0 {
            y.roll([-shift, -shift], [1, 2])
        } else {
            y
        };
        let windows = window_partition(&y, ws); // [B*nW, ws*ws, C]
        let own_mask;
        let mask = match (shift > 0, mask) {
            (false, _) => None,
            (true, Some(m)) => Some(m),
            (true, None) => {
                own_mask = self.attn_mask(h, w, x);
                own_mask.as_ref()
            }
        };
        let windows = self.attn.forward_t(&windows, mask, train); // [B*nW, ws*ws, C]
        let y = window_reverse(&windows, ws, hp, wp); // [B, Hp, Wp, C]
        let y = if shift > 0 {
            y.roll([shift, shift], [1, 2])
        } else {
            y
        };
        let y = if hp > h || wp > w {
            y.narrow(1, 0, h).narrow(2, 0, w)
        } else {
            y
        }; // [B, H, W, C]
        let y = y.reshape([-1, l, c]); // [B, H*W, C]

        let x = x + drop_path(&y, self.drop_path, train);
        let m = nn::ModuleT::forward_t(&self.mlp, &self.norm2.forward(&x), train);
        &x + drop_path(&m, self.drop_path, train)
    }

    /// Forward on a feature map.
    ///
    /// # Shapes
    /// `[B, C, H, W]` -> `[B, C, H, W]`
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        // [B, C, H, W] -> [B, C, H, W]
        let (_, c, h, w) = x
            .size4()
            .expect("SwinTransformerBlock: input must be [B, C, H, W]");
        let tokens = x.flatten(2, 3).transpose(1, 2); // [B, H*W, C]
        self.forward_tokens_t(&tokens, h, w, None, train)
            .transpose(1, 2) // [B, C, H*W]
            .reshape([-1, c, h, w])
    }
}
