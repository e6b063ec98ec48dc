//! Tensor reshuffles of the Swin Transformer: window partition / reverse, the relative-position
//! index, the shifted-window region mask, right/bottom zero padding and stochastic depth.
//!
//! Behaviour as microsoft/Swin-Transformer @ f82860bf `models/swin_transformer.py`
//! (`window_partition`, `window_reverse`, `relative_position_index`, `attn_mask`) and
//! Swin-Transformer-Semantic-Segmentation @ 87e6f905 (mask on the padded grid,
//! `BasicLayer.forward`); see docs/swin.md.
use tch::{Device, Kind, Tensor};

/// Value added to the attention scores of token pairs from different shift regions (OFF: -100,
/// not -inf; `SwinTransformerBlock.__init__` `attn_mask`).
pub const MASK_VALUE: f64 = -100.0;

/// `[B, H, W, C]` -> `[B*nW, ws*ws, C]`, windows batch-major then row-major
/// (window index = b*nW + wh*nWw + ww). H and W must be multiples of `ws`.
pub fn window_partition(x: &Tensor, ws: i64) -> Tensor {
    let (_, h, w, c) = x
        .size4()
        .expect("window_partition: input must be [B, H, W, C]");
    // -1 for B here and below: the batch size stays out of a TorchScript trace
    x.view([-1, h / ws, ws, w / ws, ws, c]) // [B, H/ws, ws, W/ws, ws, C]
        .permute([0, 1, 3, 2, 4, 5]) // [B, H/ws, W/ws, ws, ws, C]
        .contiguous()
        .view([-1, ws * ws, c]) // [B*nW, ws*ws, C]
}

/// `[B*nW, ws*ws, C]` -> `[B, H, W, C]`, the inverse of [`window_partition`].
pub fn window_reverse(windows: &Tensor, ws: i64, h: i64, w: i64) -> Tensor {
    let (_, _, c) = windows
        .size3()
        .expect("window_reverse: input must be [B*nW, ws*ws, C]");
    windows
        .view([-1, h / ws, w / ws, ws, ws, c]) // [B, H/ws, W/ws, ws, ws, C]
        .permute([0, 1, 3, 2, 4, 5]) // [B, H/ws, ws, W/ws, ws, C]
        .contiguous()
        .view([-1, h, w, c]) // [B, H, W, C]
}

/// `relative_position_index` for a `ws`×`ws` window: `[ws*ws * ws*ws]` int64 (flattened
/// `[N, N]`), `index[i, j] = (r_i - r_j + ws-1) * (2ws-1) + (c_i - c_j + ws-1)` with query i,
/// key j and row-major tokens (OFF `WindowAttention.__init__`). Computed, never loaded.
pub fn relative_position_index(ws: i64, device: Device) -> Tensor {
    let n = ws * ws;
    let mut idx = Vec::with_capacity((n * n) as usize);
    for i in 0..n {
        for j in 0..n {
            let dr = i / ws - j / ws + ws - 1;
            let dc = i % ws - j % ws + ws - 1;
            idx.push(dr * (2 * ws - 1) + dc);
        }
    }
    Tensor::from_slice(&idx).to_device(device)
}

/// Region mask of the shifted windows on an `hp`×`wp` grid (already a multiple of `ws`):
/// `[nW, ws*ws, ws*ws]`, 0 within a region and [`MASK_VALUE`] across regions.
///
/// Regions: rows and columns are cut at `[0, L-ws)`, `[L-ws, L-shift)`, `[L-shift, L)`, giving up
/// to nine region ids (OFF `SwinTransformerBlock.__init__`, SEG `BasicLayer.forward`).
pub fn shifted_window_mask(
    hp: i64,
    wp: i64,
    ws: i64,
    shift: i64,
    kind: Kind,
    device: Device,
) -> Tensor {
    // built from tensor ops, not host data: a tensor made from a Rust slice while a TorchScript
    // trace runs is recorded as `zeros` (its data copy is invisible to the tracer)
    let region = |len: i64| -> Tensor {
        let i = Tensor::arange(len, (Kind::Int64, device));
        i.ge(len - ws).to_kind(Kind::Int64) + i.ge(len - shift).to_kind(Kind::Int64)
        // 0, 1, 2
    };
    let img = (region(hp).view([hp, 1]) * 3 + region(wp).view([1, wp]))
        .to_kind(Kind::Float)
        .view([1, hp, wp, 1]); // [1, Hp, Wp, 1]
    let win = window_partition(&img, ws).squeeze_dim(-1); // [nW, N]
    let diff = win.unsqueeze(1) - win.unsqueeze(2); // [nW, N, N]: id[w, j] - id[w, i]
    (diff.ne(0.0).to_kind(Kind::Float) * MASK_VALUE)
        .to_kind(kind)
        .to_device(device)
}

/// Zero-pads `[B, H, W, C]` at the bottom and right to `[B, H+ph, W+pw, C]` (F.pad order:
/// last dim first). Returns the input unchanged when both pads are 0.
pub fn pad_bottom_right_nhwc(x: &Tensor, ph: i64, pw: i64) -> Tensor {
    if ph == 0 && pw == 0 {
        return x.shallow_clone();
    }
    x.constant_pad_nd([0, 0, 0, pw, 0, ph])
}

/// Smallest multiple of `m` that is >= `x`.
pub fn round_up(x: i64, m: i64) -> i64 {
    (x + m - 1) / m * m
}

/// Dropout that costs nothing when it is off (`!train` or `p == 0`, the Swin-T defaults).
pub fn dropout(x: &Tensor, p: f64, train: bool) -> Tensor {
    if train && p > 0.0 {
        x.dropout(p, true)
    } else {
        x.shallow_clone()
    }
}

/// Stochastic depth on a residual branch `[B, ...]` (timm `drop_path`): in training, each sample
/// is zeroed with probability `p` and the rest scaled by `1/(1-p)`; identity when `!train` or
/// `p == 0`.
pub fn drop_path(x: &Tensor, p: f64, train: bool) -> Tensor {
    if !train || p <= 0.0 {
        return x.shallow_clone();
    }
    let keep = 1.0 - p;
    let mut shape = vec![1i64; x.dim()];
    shape[0] = x.size()[0];
    let mask = Tensor::empty(shape.as_slice(), (x.kind(), x.device())).bernoulli_float_(keep);
    x * mask / keep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partition_round_trip() {
        let x = Tensor::randn([2, 14, 21, 5], (Kind::Float, Device::Cpu));
        let w = window_partition(&x, 7);
        assert_eq!(w.size(), vec![2 * 2 * 3, 49, 5]);
        // window 1 of image 0 is rows 0..7, cols 7..14; its token 8 is (row 1, col 1)
        let a = w.get(1).get(8);
        let b = x.get(0).get(1).get(8);
        assert_eq!(f64::try_from((a - b).abs().max()).unwrap(), 0.0);
        // image 1 starts at window 6 (batch-major)
        let a = w.get(6).get(0);
        let b = x.get(1).get(0).get(0);
        assert_eq!(f64::try_from((a - b).abs().max()).unwrap(), 0.0);
        let y = window_reverse(&w, 7, 14, 21);
        assert!(x.equal(&y));
    }

    #[test]
    fn relative_index_closed_form() {
        let idx = relative_position_index(7, Device::Cpu).view([49, 49]);
        assert_eq!(i64::try_from(idx.min()).unwrap(), 0);
        assert_eq!(i64::try_from(idx.max()).unwrap(), 168);
        assert_eq!(i64::try_from(idx.get(0).get(0)).unwrap(), 84);
        // query (0,0), key (6,6): dr = -6, dc = -6 -> 0; key (0,0) for query (6,6) -> 168
        assert_eq!(i64::try_from(idx.get(0).get(48)).unwrap(), 0);
        assert_eq!(i64::try_from(idx.get(48).get(0)).unwrap(), 168);
        // query (0,1), key (0,0): (0+6)*13 + (1+6) = 85
        assert_eq!(i64::try_from(idx.get(1).get(0)).unwrap(), 85);
    }

    #[test]
    fn mask_regions() {
        // 14x14, window 7, shift 3: 4 windows; window 0 is one region, window 3 has four
        let m = shifted_window_mask(14, 14, 7, 3, Kind::Float, Device::Cpu);
        assert_eq!(m.size(), vec![4, 49, 49]);
        assert_eq!(f64::try_from(m.get(0).abs().max()).unwrap(), 0.0);
        let vals = m.get(3);
        assert_eq!(f64::try_from(vals.min()).unwrap(), MASK_VALUE);
        // window 3, token 0 (row 7, col 7 -> region (1,1)) vs token 48 (row 13, col 13 -> (2,2))
        assert_eq!(f64::try_from(vals.get(0).get(48)).unwrap(), MASK_VALUE);
        // tokens 0 and 3 (cols 7 and 10: both < 14-3) share a region
        assert_eq!(f64::try_from(vals.get(0).get(3)).unwrap(), 0.0);
        assert_eq!(f64::try_from(vals.get(0).get(4)).unwrap(), MASK_VALUE);
        // a 7x7 grid: the first slice is empty, the mask still separates the last 3 rows/cols
        let m7 = shifted_window_mask(7, 7, 7, 3, Kind::Float, Device::Cpu);
        assert_eq!(f64::try_from(m7.get(0).get(0).get(4)).unwrap(), MASK_VALUE);
        assert_eq!(f64::try_from(m7.get(0).get(0).get(3)).unwrap(), 0.0);
    }

    #[test]
    fn drop_path_eval_is_identity() {
        let x = Tensor::randn([4, 3, 2], (Kind::Float, Device::Cpu));
        assert!(drop_path(&x, 0.2, false).equal(&x));
        let y = drop_path(&x, 0.5, true);
        // each sample is either zero or x / 0.5
        for b in 0..4 {
            let yb = y.get(b);
            let zero = f64::try_from(yb.abs().max()).unwrap() == 0.0;
            let scaled = yb.allclose(&(x.get(b) * 2.0), 1e-6, 1e-6, false);
            assert!(zero || scaled);
        }
    }

    #[test]
    fn pad_and_round() {
        assert_eq!(round_up(48, 7), 49);
        assert_eq!(round_up(49, 7), 49);
        let x = Tensor::ones([1, 2, 3, 4], (Kind::Float, Device::Cpu));
        let y = pad_bottom_right_nhwc(&x, 1, 2);
        assert_eq!(y.size(), vec![1, 3, 5, 4]);
        assert_eq!(f64::try_from(y.sum(Kind::Float)).unwrap(), 24.0);
        assert_eq!(
            f64::try_from(y.get(0).get(2).get(4).sum(Kind::Float)).unwrap(),
            0.0
        );
    }
}
