//! Swin Transformer (Liu et al., ICCV 2021), the PDCast encoder (Swin-T, paper §3.1).
//!
//! Upstream: microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py` (architecture and
//! parameter names: the official `swin_tiny_patch4_window7_224.pth` layout, downsample at the END
//! of stage i as `layers.{i}.downsample`) and SwinTransformer/Swin-Transformer-Semantic-Segmentation
//! @ 87e6f905 `mmseg/models/backbones/swin_transformer.py` (dense mode). Facts, gotchas and
//! decisions: `docs/swin.md`.
//!
//! One file per paper component: [`PatchEmbed`], [`WindowAttention`], [`SwinTransformerBlock`]
//! (+ [`Mlp`]), [`PatchMerging`], [`BasicLayer`] (a stage), [`SwinTransformer`] (the encoder);
//! reshuffles in [`ops`]. Buffers (`relative_position_index`, the shift mask) are computed, never
//! variables, so a converted checkpoint loads with `weights::load_strict`.
//!
//! # Modes ([`SwinMode`])
//! - `dense` (default, pdcast's encoder = SEG): image zero-padded to a multiple of 4; each block
//!   pads its tokens to a multiple of 7 *before* the cyclic shift and crops after; odd blocks
//!   always shift by 3; odd maps padded before patch merging; outputs after `norm0..norm3`.
//! - `official` (OFF / timm at 224): no shift where `min(H, W) <= 7`, raw stage outputs, no
//!   `norm{i}` variables; sizes checked by [`SwinConfig::check_input_size`].
//!
//! # Public API for other modules
//! ```ignore
//! use pdcast::model::swin::{BasicLayer, BlockConfig, SwinConfig, SwinMode, SwinTransformer, SwinTransformerBlock};
//! // encoder: 4 NCHW maps at strides 4/8/16/32, channels 96/192/384/768
//! let enc = SwinTransformer::new(&p / "encoder", &SwinConfig::tiny());
//! let feats: Vec<Tensor> = enc.forward_t(&images, train);          // [B,3,H,W] -> [B,C_i,H_i,W_i]
//! let allow = enc.pretrained_allow_missing();                        // ["norm0.", .., "norm3."]
//! // a Swin block / a stage of depth 2 with 6 heads at 192 channels, from the same components
//! let cfg = BlockConfig::new(192, 6);                                // window 7, mlp 4, dense
//! let blk = SwinTransformerBlock::new(&p / "blk", &cfg, /*shifted*/ true, /*drop_path*/ 0.0);
//! let y = blk.forward_t(&x_nchw, train);                             // [B,C,H,W] -> [B,C,H,W]
//! let y = blk.forward_tokens_t(&tokens, h, w, None, train);          // [B,H*W,C] -> [B,H*W,C]
//! let stage = BasicLayer::new(&p / "stage", &cfg, 2, &[0.0, 0.0], /*downsample*/ true);
//! let (y, merged) = stage.forward_nchw_t(&x_nchw, train);            // [B,C,H,W], Some([B,2C,H/2,W/2])
//! let out = stage.forward_t(&tokens, h, w, train);                   // StageOutput { x, h, w, down }
//! ```
//! Variables under a block's path: `norm1`, `attn.{qkv,proj,relative_position_bias_table}`,
//! `norm2`, `mlp.{fc1,fc2}`; under a stage: `blocks.{j}.…` and `downsample.{norm,reduction}`.
pub mod attention;
pub mod block;
pub mod config;
pub mod merging;
pub mod ops;
pub mod patch_embed;
pub mod stage;
pub mod transformer;

pub use attention::WindowAttention;
pub use block::{BlockConfig, Mlp, SwinTransformerBlock};
pub use config::{SwinConfig, SwinMode};
pub use merging::PatchMerging;
pub use patch_embed::PatchEmbed;
pub use stage::{nchw_to_tokens, tokens_to_nchw, BasicLayer, StageOutput};
pub use transformer::SwinTransformer;
