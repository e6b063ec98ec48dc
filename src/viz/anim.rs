//! Animated GIFs of pictures: a 256-colour palette per frame (NeuQuant, `color_quant`) and
//! Floyd–Steinberg error diffusion onto it, so that smooth ramps (the depth colour bar, depth
//! maps) do not band; encoded with `gif`.
use super::Picture;
use crate::util::atomic_write;
use anyhow::{bail, ensure, Context, Result};
use color_quant::NeuQuant;
use std::path::Path;

/// NeuQuant sampling, 1 (best, slowest) ..= 30; 10 is gif's default.
const QUANT_SPEED: i32 = 10;

/// Write `frames` as an animated GIF that loops forever, each frame shown `delay_ms`
/// milliseconds (GIF stores centiseconds: the delay is rounded down to a multiple of 10 ms).
/// All frames must have one size (the error names the first that differs) and at most 65535
/// pixels a side. Encoded in memory, then written atomically (`util::atomic_write`).
pub fn write_gif(path: &Path, frames: &[Picture], delay_ms: u32) -> Result<()> {
    let Some(first) = frames.first() else {
        bail!("{}: no frames to write", path.display())
    };
    let (h, w) = (first.height, first.width);
    for (i, f) in frames.iter().enumerate() {
        ensure!(
            (f.height, f.width) == (h, w),
            "{}: frame {i} ({}) is {}x{}, frame 0 ({}) is {}x{}; a GIF's frames share one size",
            path.display(),
            f.tag,
            f.width,
            f.height,
            first.tag,
            w,
            h
        );
        ensure!(
            f.rgb.len() == h * w * 3,
            "{}: frame {i} ({}) has {} bytes, {}x{} RGB needs {}",
            path.display(),
            f.tag,
            f.rgb.len(),
            w,
            h,
            h * w * 3
        );
    }
    ensure!(
        (1..=u16::MAX as usize).contains(&w) && (1..=u16::MAX as usize).contains(&h),
        "{}: {w}x{h} pictures do not fit a GIF (1..=65535 pixels a side)",
        path.display()
    );
    let delay = (delay_ms / 10).min(u16::MAX as u32) as u16;
    let mut bytes = Vec::new();
    {
        let mut enc = gif::Encoder::new(&mut bytes, w as u16, h as u16, &[])
            .with_context(|| format!("{}: GIF header", path.display()))?;
        enc.set_repeat(gif::Repeat::Infinite)
            .context("GIF: setting the loop")?;
        for (i, f) in frames.iter().enumerate() {
            let (palette, indices) = quantise(&f.rgb, h, w);
            let frame = gif::Frame {
                delay,
                width: w as u16,
                height: h as u16,
                palette: Some(palette),
                buffer: indices.into(),
                ..Default::default()
            };
            enc.write_frame(&frame)
                .with_context(|| format!("{}: encoding frame {i}", path.display()))?;
        }
    } // the encoder writes the GIF trailer when dropped
    atomic_write(path, &bytes)
}

/// A 256-colour palette of `rgb` (`h`×`w`, RGB8) and the palette index of every pixel, with
/// Floyd–Steinberg error diffusion (7/16 right, 3/16, 5/16, 1/16 below-left, below,
/// below-right). A colour the palette holds exactly leaves no error, so flat regions stay flat.
/// A per-pixel loop: error diffusion is sequential by nature (pictures only, not a hot path).
pub fn quantise(rgb: &[u8], h: usize, w: usize) -> (Vec<u8>, Vec<u8>) {
    let rgba: Vec<u8> = rgb
        .chunks_exact(3)
        .flat_map(|p| [p[0], p[1], p[2], 255])
        .collect();
    let nq = NeuQuant::new(QUANT_SPEED, 256, &rgba);
    let palette = nq.color_map_rgb();
    // the error carried into this row and the next, per pixel and channel
    let mut here = vec![0f32; (w + 2) * 3];
    let mut below = vec![0f32; (w + 2) * 3];
    let mut out = Vec::with_capacity(h * w);
    for y in 0..h {
        for x in 0..w {
            let (i, e) = (3 * (y * w + x), 3 * (x + 1));
            let want: [f32; 3] =
                std::array::from_fn(|c| (rgb[i + c] as f32 + here[e + c]).clamp(0.0, 255.0));
            let px = want.map(|v| v.round() as u8);
            let k = nq.index_of(&[px[0], px[1], px[2], 255]);
            out.push(k as u8);
            for c in 0..3 {
                let err = want[c] - palette[3 * k + c] as f32;
                here[e + 3 + c] += err * 7.0 / 16.0;
                below[e - 3 + c] += err * 3.0 / 16.0;
                below[e + c] += err * 5.0 / 16.0;
                below[e + 3 + c] += err / 16.0;
            }
        }
        std::mem::swap(&mut here, &mut below);
        below.iter_mut().for_each(|v| *v = 0.0);
    }
    (palette, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::AnimationDecoder;

    fn picture(i: usize, h: usize, w: usize) -> Picture {
        let rgb = (0..h * w)
            .flat_map(|p| [(p % 256) as u8, (40 * i) as u8, 255 - (p % 200) as u8])
            .collect();
        Picture {
            tag: format!("f{i}"),
            height: h,
            width: w,
            rgb,
        }
    }

    /// Mean absolute difference between 8×8 block means of two RGB8 images: what the eye sees
    /// of a smooth ramp (bands move block means, dither noise averages out).
    fn block_error(a: &[u8], b: &[u8], h: usize, w: usize) -> f64 {
        let mut total = 0.0;
        let mut n = 0.0;
        for by in (0..h - 7).step_by(8) {
            for bx in (0..w - 7).step_by(8) {
                for c in 0..3 {
                    let mean = |img: &[u8]| {
                        let mut s = 0.0;
                        for y in by..by + 8 {
                            for x in bx..bx + 8 {
                                s += img[3 * (y * w + x) + c] as f64;
                            }
                        }
                        s / 64.0
                    };
                    total += (mean(a) - mean(b)).abs();
                    n += 1.0;
                }
            }
        }
        total / n
    }

    #[test]
    fn dithering_keeps_a_smooth_ramp_smooth_and_a_flat_colour_flat() {
        // a two-channel ramp (more colours than a palette holds) above a flat block
        let (h, w) = (64, 512);
        let rgb: Vec<u8> = (0..h * w)
            .flat_map(|p| {
                let (y, x) = (p / w, p % w);
                if y >= 48 {
                    [70, 130, 180]
                } else {
                    [(x / 2) as u8, (255 - x / 3) as u8, (y * 4) as u8]
                }
            })
            .collect();
        let (palette, idx) = quantise(&rgb, h, w);
        let back: Vec<u8> = idx
            .iter()
            .flat_map(|&k| palette[3 * k as usize..3 * k as usize + 3].to_vec())
            .collect();
        // the nearest palette colour without error diffusion, for comparison
        let rgba: Vec<u8> = rgb
            .chunks_exact(3)
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect();
        let nq = NeuQuant::new(QUANT_SPEED, 256, &rgba);
        let nearest: Vec<u8> = rgb
            .chunks_exact(3)
            .flat_map(|p| {
                let k = nq.index_of(&[p[0], p[1], p[2], 255]);
                palette[3 * k..3 * k + 3].to_vec()
            })
            .collect();
        let ramp = 3 * 48 * w;
        let dithered = block_error(&rgb[..ramp], &back[..ramp], 48, w);
        let banded = block_error(&rgb[..ramp], &nearest[..ramp], 48, w);
        eprintln!("measured: gif_block_error dithered {dithered:.3} nearest {banded:.3}");
        assert!(
            dithered < 0.6 * banded,
            "dithered {dithered} vs nearest {banded}"
        );
        // the flat block keeps its colour (below the ramp's carried-in error)
        let flat = block_error(&rgb[ramp..], &back[ramp..], 16, w);
        assert!(flat < 1.5, "flat block moved by {flat}");
    }

    #[test]
    fn write_gif_round_trips_frames_and_rejects_mixed_sizes() {
        let dir = std::env::temp_dir().join(format!("pdcast-viz-gif-{}", std::process::id()));
        let path = dir.join("a.gif");
        let frames: Vec<Picture> = (0..3).map(|i| picture(i, 30, 41)).collect();
        write_gif(&path, &frames, 200).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..6], b"GIF89a");
        let dec = image::codecs::gif::GifDecoder::new(std::io::Cursor::new(bytes)).unwrap();
        let got = dec.into_frames().collect_frames().unwrap();
        assert_eq!(got.len(), 3);
        for f in &got {
            assert_eq!(f.buffer().dimensions(), (41, 30));
            assert_eq!(f.delay().numer_denom_ms(), (200, 1));
        }
        let mut bad = frames;
        bad.push(picture(3, 30, 40));
        let e = write_gif(&dir.join("b.gif"), &bad, 100).unwrap_err();
        assert!(e.to_string().contains("frame 3"), "{e}");
        assert!(!dir.join("b.gif").exists());
        assert!(write_gif(&dir.join("c.gif"), &[], 100).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
