//! `WindowAttention` (W-MSA / SW-MSA, Swin paper §3.2) with the relative position bias.
//!
//! microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` `WindowAttention`; names as
//! the official checkpoint: `qkv`, `proj`, `relative_position_bias_table`. The index buffer is
//! computed here and never registered as a variable (docs/swin.md, "Numerics").
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::ops::{dropout, relative_position_index};

/// Multi-head self-attention inside one window of `window_size`×`window_size` tokens.
#[derive(Debug)]
pub struct WindowAttention {
    qkv: nn::Linear,
    proj: nn::Linear,
    relative_position_bias_table: Tensor,
    /// `[N*N]` int64, see [`relative_position_index`]
    relative_position_index: Tensor,
    num_heads: i64,
    window_size: i64,
    scale: f64,
    attn_drop: f64,
    proj_drop: f64,
}

/// Zero a linear layer's weight and bias (a residual branch that starts as nothing).
pub(crate) fn zero_linear(l: &nn::Linear) {
    tch::no_grad(|| {
        let _ = l.ws.shallow_clone().zero_();
        if let Some(b) = &l.bs {
            let _ = b.shallow_clone().zero_();
        }
    });
}

impl WindowAttention {
    /// Zero the output projection: the attention branch adds nothing until trained.
    pub(crate) fn zero_output(&self) {
        zero_linear(&self.proj);
    }
}

/// OFF `_init_weights`: Linear weights trunc_normal(std .02) — timm's `trunc_normal_` cuts at ±2
/// absolute, i.e. ±100 std, so a plain normal — and zero biases.
pub(crate) fn linear_init(p: nn::Path, in_dim: i64, out_dim: i64, bias: bool) -> nn::Linear {
    let cfg = nn::LinearConfig {
        ws_init: nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        },
        bs_init: Some(nn::Init::Const(0.0)),
        bias,
    };
    nn::linear(p, in_dim, out_dim, cfg)
}

impl WindowAttention {
    /// Builds `qkv` (C -> 3C), `proj` (C -> C) and the `((2ws-1)^2, heads)` bias table at `p`.
    pub fn new(
        p: nn::Path,
        dim: i64,
        window_size: i64,
        num_heads: i64,
        qkv_bias: bool,
        attn_drop: f64,
        proj_drop: f64,
    ) -> Self {
        let table_len = (2 * window_size - 1) * (2 * window_size - 1);
        let relative_position_bias_table = p.var(
            "relative_position_bias_table",
            &[table_len, num_heads],
            nn::Init::Randn {
                mean: 0.0,
                stdev: 0.02,
            },
        );
        let head_dim = dim / num_heads;
        Self {
            qkv: linear_init(&p / "qkv", dim, 3 * dim, qkv_bias),
            proj: linear_init(&p / "proj", dim, dim, true),
            relative_position_bias_table,
            relative_position_index: relative_position_index(window_size, p.device()),
            num_heads,
            window_size,
            scale: (head_dim as f64).powf(-0.5),
            attn_drop,
            proj_drop,
        }
    }

    /// Window side this attention was built for (its bias table's size).
    pub fn window_size(&self) -> i64 {
        self.window_size
    }

    /// Relative position bias `[1, heads, N, N]` for the full window.
    fn relative_position_bias(&self) -> Tensor {
        let n = self.window_size * self.window_size;
        let table = &self.relative_position_bias_table;
        // the index follows the table if the store was moved to another device
        let index = self.relative_position_index.to_device(table.device());
        table
            .index_select(0, &index) // [N*N, heads]
            .view([n, n, self.num_heads]) // [N, N, heads]
            .permute([2, 0, 1]) // [heads, N, N]
            .unsqueeze(0) // [1, heads, N, N]
    }

    /// Attention over windows.
    ///
    /// # Shapes
    /// - `x`: `[B*nW, N, C]` with `N = ws*ws`, windows batch-major (see `window_partition`)
    /// - `mask`: `[nW, N, N]` of 0 / -100, or `None` for unshifted windows
    /// - returns `[B*nW, N, C]`
    ///
    /// `N` must equal the built window's `ws*ws` (the bias table is sized for it).
    pub fn forward_t(&self, x: &Tensor, mask: Option<&Tensor>, train: bool) -> Tensor {
        // [B*nW, N, C] -> [B*nW, N, C]
        let (_, n, c) = x
            .size3()
            .expect("WindowAttention: input must be [B*nW, N, C]");
        let hd = c / self.num_heads;
        let qkv = self
            .qkv
            .forward(x) // [B*nW, N, 3C]
            .view([-1, n, 3, self.num_heads, hd]) // -1 = B*nW: no batch size in a trace
            .permute([2, 0, 3, 1, 4]); // [3, B*nW, heads, N, hd]
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        let q = q * self.scale;
        let attn = q.matmul(&k.transpose(-2, -1)); // [B*nW, heads, N, N]
        let bias = self.relative_position_bias().to_kind(attn.kind());
        let attn = attn + bias;
        let attn = match mask {
            Some(mask) => {
                let nw = mask.size()[0];
                (attn.view([-1, nw, self.num_heads, n, n]) // [B, nW, heads, N, N]
                    + mask.unsqueeze(1).unsqueeze(0)) // [1, nW, 1, N, N]
                .view([-1, self.num_heads, n, n])
            }
            None => attn,
        };
        let attn = dropout(&attn.softmax(-1, None::<Kind>), self.attn_drop, train);
        let out = attn
            .matmul(&v) // [B*nW, heads, N, hd]
            .transpose(1, 2) // [B*nW, N, heads, hd]
            .reshape([-1, n, c]); // [B*nW, N, C]
        dropout(&self.proj.forward(&out), self.proj_drop, train)
    }
}
