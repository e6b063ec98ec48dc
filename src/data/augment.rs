//! Resizing, cropping, flipping and colour jitter on plain row-major buffers.
//!
//! One pixel-centre convention everywhere: output pixel j of a resize by s = dst/src sits at
//! source coordinate (j + ½)/s − ½. Images use an antialiased triangle (bilinear) filter, labels
//! and depth nearest (source pixel ⌊(j + ½)/s⌋), and intrinsics follow the same map:
//! f' = f·s, c' = (c + ½)·s − ½. A crop at (y0, x0) gives c' = c − offset; a horizontal flip of
//! width W gives cx' = W − 1 − cx and negates the x offset channel (as CoDEPS
//! `datasets/preprocessing.py` `augment_data`; CoDEPS itself scales c by the plain ratio and
//! resizes labels with OpenCV's floor rule, a half-pixel difference we do not copy — see
//! docs/datasets.md).
use rand::Rng;

use super::config::ColorJitterConfig;

/// Filter taps of a 1-D resize: (first source index, weights) per output index.
fn triangle_taps(src: usize, dst: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = src as f64 / dst as f64;
    let support = scale.max(1.0);
    (0..dst)
        .map(|j| {
            let centre = (j as f64 + 0.5) * scale;
            let lo = ((centre - support).floor().max(0.0)) as usize;
            let hi = ((centre + support).ceil() as usize).min(src);
            let mut w: Vec<f64> = (lo..hi)
                .map(|i| (1.0 - ((i as f64 + 0.5 - centre) / support).abs()).max(0.0))
                .collect();
            let sum: f64 = w.iter().sum();
            if sum > 0.0 {
                w.iter_mut().for_each(|v| *v /= sum);
            } else {
                // unreachable for src ≥ 1: the nearest source pixel always has weight > 0
                w = vec![1.0];
            }
            (lo, w.into_iter().map(|v| v as f32).collect())
        })
        .collect()
}

/// Antialiased bilinear resize of an HWC u8 image with `c` (≤ 4) channels (separable: rows first,
/// whole rows at a time so that the loop vectorises, then columns on the fewer output rows).
pub fn resize_image(
    src: &[u8],
    (h, w): (usize, usize),
    c: usize,
    (dh, dw): (usize, usize),
) -> Vec<u8> {
    if (h, w) == (dh, dw) {
        return src.to_vec();
    }
    let tx = triangle_taps(w, dw);
    let ty = triangle_taps(h, dh);
    // vertical pass: [dh, w, c] f32
    let stride = w * c;
    let mut mid = vec![0f32; dh * stride];
    for (acc, (lo, wts)) in mid.chunks_exact_mut(stride).zip(&ty) {
        for (k, wt) in wts.iter().enumerate() {
            let row = &src[(lo + k) * stride..(lo + k + 1) * stride];
            for (a, &v) in acc.iter_mut().zip(row) {
                *a += wt * v as f32;
            }
        }
    }
    // horizontal pass, all channels of a pixel per tap
    let mut dst = vec![0u8; dh * dw * c];
    for (row, out) in mid.chunks_exact(stride).zip(dst.chunks_exact_mut(dw * c)) {
        for (px, (lo, wts)) in out.chunks_exact_mut(c).zip(&tx) {
            let mut acc = [0f32; 4];
            for (sp, wt) in row[lo * c..].chunks_exact(c).zip(wts) {
                for ch in 0..c {
                    acc[ch] += wt * sp[ch];
                }
            }
            for (o, a) in px.iter_mut().zip(acc) {
                // a ≥ 0 (positive weights); `as` saturates at 255; +0.5 rounds (no libm call)
                *o = (a + 0.5) as u8;
            }
        }
    }
    dst
}

/// Nearest resize (labels, depth) of a single-channel map.
pub fn resize_nearest<T: Copy>(
    src: &[T],
    (h, w): (usize, usize),
    (dh, dw): (usize, usize),
) -> Vec<T> {
    if (h, w) == (dh, dw) {
        return src.to_vec();
    }
    let xs: Vec<usize> = (0..dw)
        .map(|j| (((j as f64 + 0.5) * w as f64 / dw as f64) as usize).min(w - 1))
        .collect();
    let mut out = Vec::with_capacity(dh * dw);
    for j in 0..dh {
        let y = (((j as f64 + 0.5) * h as f64 / dh as f64) as usize).min(h - 1);
        let row = &src[y * w..(y + 1) * w];
        out.extend(xs.iter().map(|&x| row[x]));
    }
    out
}

/// Intrinsics [fx, fy, cx, cy] after resizing (h, w) → (dh, dw).
pub fn scale_intrinsics(k: [f64; 4], (h, w): (usize, usize), (dh, dw): (usize, usize)) -> [f64; 4] {
    let (sx, sy) = (dw as f64 / w as f64, dh as f64 / h as f64);
    [
        k[0] * sx,
        k[1] * sy,
        (k[2] + 0.5) * sx - 0.5,
        (k[3] + 0.5) * sy - 0.5,
    ]
}

/// A crop window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crop {
    pub y0: usize,
    pub x0: usize,
    pub h: usize,
    pub w: usize,
}

impl Crop {
    /// Crop of a row-major [H, W, c] buffer (c = 1 for maps, 3 for HWC images).
    pub fn apply<T: Copy>(&self, src: &[T], w: usize, c: usize) -> Vec<T> {
        let mut out = Vec::with_capacity(self.h * self.w * c);
        for y in self.y0..self.y0 + self.h {
            out.extend_from_slice(&src[(y * w + self.x0) * c..(y * w + self.x0 + self.w) * c]);
        }
        out
    }

    pub fn intrinsics(&self, k: [f64; 4]) -> [f64; 4] {
        [k[0], k[1], k[2] - self.x0 as f64, k[3] - self.y0 as f64]
    }
}

/// Mirror every row of a [H, W, c] buffer in place.
pub fn flip_rows<T>(buf: &mut [T], w: usize, c: usize) {
    for row in buf.chunks_exact_mut(w * c) {
        row.reverse();
        if c > 1 {
            // reversing the row also reversed the channel order inside each pixel
            row.chunks_exact_mut(c).for_each(|px| px.reverse());
        }
    }
}

/// Append an HWC RGB image of `n` pixels to `out` as three planes (CHW), so that collation is a
/// contiguous u8 → f32 conversion.
pub fn hwc_to_chw(src: &[u8], n: usize, out: &mut Vec<u8>) {
    for c in 0..3 {
        out.extend(src.iter().skip(c).step_by(3).take(n));
    }
}

/// Intrinsics after a horizontal flip of width `w`.
pub fn flip_intrinsics(k: [f64; 4], w: usize) -> [f64; 4] {
    [k[0], k[1], (w as f64 - 1.0) - k[2], k[3]]
}

/// One draw of colour jitter factors, shared by all frames of a sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jitter {
    pub brightness: f32,
    pub contrast: f32,
    pub saturation: f32,
    pub hue: f32,
    /// order of the four operations (0 brightness, 1 contrast, 2 saturation, 3 hue)
    pub order: [u8; 4],
}

impl Jitter {
    /// torchvision ColorJitter: factors uniform in [1−b, 1+b] etc., random op order.
    pub fn draw<R: Rng>(cfg: &ColorJitterConfig, rng: &mut R) -> Self {
        let mut f = |r: f64, centre: f64| {
            if r > 0.0 {
                rng.random_range(centre - r..=centre + r) as f32
            } else {
                centre as f32
            }
        };
        let (brightness, contrast, saturation, hue) = (
            f(cfg.brightness, 1.0),
            f(cfg.contrast, 1.0),
            f(cfg.saturation, 1.0),
            f(cfg.hue, 0.0),
        );
        let mut order = [0u8, 1, 2, 3];
        for i in (1..4).rev() {
            let j = rng.random_range(0..=i);
            order.swap(i, j);
        }
        Self {
            brightness,
            contrast,
            saturation,
            hue,
            order,
        }
    }

    pub fn is_identity(&self) -> bool {
        self.brightness == 1.0 && self.contrast == 1.0 && self.saturation == 1.0 && self.hue == 0.0
    }

    /// Apply to an HWC RGB u8 image in place. Ops run per pixel in the drawn order; contrast
    /// needs the mean grey of the image as the earlier ops left it, so the pixels pass twice.
    pub fn apply(&self, rgb: &mut [u8]) {
        if self.is_identity() {
            return;
        }
        let split = self.order.iter().position(|&o| o == 1).unwrap_or(4);
        let (before, after) = (&self.order[..split], &self.order[(split + 1).min(4)..]);
        let mut buf = vec![0f32; rgb.len()];
        let mut sum = 0f64;
        for (src, dst) in rgb.chunks_exact(3).zip(buf.chunks_exact_mut(3)) {
            let mut p = [src[0] as f32, src[1] as f32, src[2] as f32];
            for &op in before {
                self.pixel_op(op, &mut p);
            }
            sum += gray(&p) as f64;
            dst.copy_from_slice(&p);
        }
        let mean = (sum / (rgb.len() / 3).max(1) as f64) as f32;
        let contrast = split < 4;
        for (src, dst) in buf.chunks_exact(3).zip(rgb.chunks_exact_mut(3)) {
            let mut p = [src[0], src[1], src[2]];
            if contrast {
                p.iter_mut()
                    .for_each(|v| *v = (mean + self.contrast * (*v - mean)).clamp(0.0, 255.0));
            }
            for &op in after {
                self.pixel_op(op, &mut p);
            }
            for (o, v) in dst.iter_mut().zip(p) {
                *o = (v + 0.5) as u8; // v in [0, 255] after the clamps
            }
        }
    }

    /// Brightness (0), saturation (2) or hue (3) on one pixel.
    #[inline]
    fn pixel_op(&self, op: u8, p: &mut [f32; 3]) {
        match op {
            0 => p
                .iter_mut()
                .for_each(|v| *v = (*v * self.brightness).clamp(0.0, 255.0)),
            2 => {
                let g = gray(p);
                p.iter_mut()
                    .for_each(|v| *v = (g + self.saturation * (*v - g)).clamp(0.0, 255.0));
            }
            3 if self.hue != 0.0 => shift_hue(p, self.hue),
            _ => {}
        }
    }
}

fn gray(p: &[f32]) -> f32 {
    0.2989 * p[0] + 0.587 * p[1] + 0.114 * p[2]
}

/// Rotate the hue of one RGB pixel (0..255 floats) by `turns` (HSV hexcone; value and
/// saturation kept: with v = max, d = max − min the new pixel is a mix of min, max and min + d·f).
#[inline]
fn shift_hue(p: &mut [f32], turns: f32) {
    let (r, g, b) = (p[0], p[1], p[2]);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    if d <= 0.0 {
        return;
    }
    let inv = 1.0 / d;
    // hue in sextants [0, 6)
    let mut h = if max == r {
        (g - b) * inv
    } else if max == g {
        (b - r) * inv + 2.0
    } else {
        (r - g) * inv + 4.0
    } + 6.0 * turns;
    while h < 0.0 {
        h += 6.0;
    }
    while h >= 6.0 {
        h -= 6.0;
    }
    let i = h as i32; // h ≥ 0: truncation = floor
    let f = h - i as f32;
    let (rise, fall) = (min + d * f, max - d * f);
    let (r, g, b) = match i {
        0 => (max, rise, min),
        1 => (fall, max, min),
        2 => (min, max, rise),
        3 => (min, fall, max),
        4 => (rise, min, max),
        _ => (max, min, fall),
    };
    p[0] = r;
    p[1] = g;
    p[2] = b;
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn resize_keeps_constants_and_halves_exactly() {
        let img = vec![77u8; 6 * 8 * 3];
        assert_eq!(resize_image(&img, (6, 8), 3, (3, 4)), vec![77u8; 3 * 4 * 3]);
        // 2× downsample: triangle of radius 2 (weights ¼ ¾ ¾ ¼), renormalised at the borders
        let row: Vec<u8> = (0..8).map(|i| i * 10).collect();
        assert_eq!(resize_image(&row, (1, 8), 1, (1, 4)), vec![7, 25, 45, 63]);
        let lab: Vec<u8> = (0..8).collect();
        assert_eq!(resize_nearest(&lab, (1, 8), (1, 4)), vec![1, 3, 5, 7]);
        assert_eq!(resize_nearest(&lab, (1, 8), (1, 16))[..4], [0, 0, 1, 1]);
    }

    #[test]
    fn intrinsics_follow_pixel_centres() {
        // pixel centre 3 of an 8-wide image lies at (3+0.5)/2-0.5 = 1.25 after halving
        let k = scale_intrinsics([10.0, 10.0, 3.0, 3.0], (8, 8), (4, 4));
        assert_eq!(k, [5.0, 5.0, 1.25, 1.25]);
        let k = flip_intrinsics(k, 4);
        assert_eq!(flip_intrinsics(k, 4), [5.0, 5.0, 1.25, 1.25]);
        assert_eq!(k[2], 1.75);
        let c = Crop {
            y0: 1,
            x0: 2,
            h: 2,
            w: 2,
        };
        assert_eq!(c.intrinsics([1.0, 1.0, 5.0, 5.0]), [1.0, 1.0, 3.0, 4.0]);
        let m: Vec<u8> = (0..16).collect();
        assert_eq!(c.apply(&m, 4, 1), vec![6, 7, 10, 11]);
    }

    #[test]
    fn flip_twice_is_identity_and_keeps_pixels_whole() {
        let orig: Vec<u8> = (0..2 * 3 * 3).collect();
        let mut img = orig.clone();
        flip_rows(&mut img, 3, 3);
        assert_eq!(&img[..3], &orig[6..9]);
        flip_rows(&mut img, 3, 3);
        assert_eq!(img, orig);
    }

    /// The four ops one after the other over the whole image (torchvision order of work).
    fn sequential(j: &Jitter, rgb: &[u8]) -> Vec<u8> {
        let mut px: Vec<f32> = rgb.iter().map(|&v| v as f32).collect();
        for op in j.order {
            match op {
                0 => px
                    .iter_mut()
                    .for_each(|v| *v = (*v * j.brightness).clamp(0.0, 255.0)),
                1 => {
                    let mean = px.chunks_exact(3).map(gray).sum::<f32>() / (px.len() / 3) as f32;
                    px.iter_mut()
                        .for_each(|v| *v = (mean + j.contrast * (*v - mean)).clamp(0.0, 255.0));
                }
                2 => px.chunks_exact_mut(3).for_each(|p| {
                    let g = gray(p);
                    p.iter_mut()
                        .for_each(|v| *v = (g + j.saturation * (*v - g)).clamp(0.0, 255.0));
                }),
                _ => px.chunks_exact_mut(3).for_each(|p| shift_hue(p, j.hue)),
            }
        }
        px.iter()
            .map(|v| v.round().clamp(0.0, 255.0) as u8)
            .collect()
    }

    #[test]
    fn fused_jitter_equals_the_sequential_ops() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let img: Vec<u8> = (0..16 * 16 * 3).map(|_| rng.random()).collect();
        for seed in 0..20 {
            let j = Jitter::draw(
                &ColorJitterConfig::default(),
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            );
            let mut fused = img.clone();
            j.apply(&mut fused);
            let want = sequential(&j, &img);
            assert!(
                fused.iter().zip(&want).all(|(a, b)| a.abs_diff(*b) <= 1),
                "order {:?}",
                j.order
            );
        }
    }

    #[test]
    fn jitter_is_seeded_and_hue_round_trips() {
        let cfg = ColorJitterConfig::default();
        let a = Jitter::draw(&cfg, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        let b = Jitter::draw(&cfg, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        assert!((0.8..=1.2).contains(&a.brightness) && (-0.1..=0.1).contains(&a.hue));
        let mut p = [200.0f32, 40.0, 90.0];
        shift_hue(&mut p, 0.25);
        shift_hue(&mut p, -0.25);
        assert!(
            (p[0] - 200.0).abs() < 1e-3 && (p[1] - 40.0).abs() < 1e-3 && (p[2] - 90.0).abs() < 1e-3
        );
        let mut red = [255.0f32, 0.0, 0.0];
        shift_hue(&mut red, 1.0 / 3.0);
        assert!(
            (red[0] - 0.0).abs() < 1e-3 && (red[1] - 255.0).abs() < 1e-3 && red[2].abs() < 1e-3
        );
        let mut img = vec![100u8, 150, 200];
        Jitter {
            brightness: 1.0,
            contrast: 1.0,
            saturation: 1.0,
            hue: 0.0,
            order: [0, 1, 2, 3],
        }
        .apply(&mut img);
        assert_eq!(img, vec![100, 150, 200]);
    }
}
