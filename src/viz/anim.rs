//! Animated GIFs of pictures (`image`'s GIF encoder: a 256-colour palette per frame, NeuQuant).
use crate::train::log::Picture;
use crate::util::atomic_write;
use anyhow::{bail, ensure, Context, Result};
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, RgbaImage};
use std::path::Path;

/// NeuQuant sampling of `image`'s encoder, 1 (best, slowest) ..= 30; 10 is gif's default.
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
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, QUANT_SPEED);
        enc.set_repeat(Repeat::Infinite)
            .context("GIF: setting the loop")?;
        for (i, f) in frames.iter().enumerate() {
            let rgba: Vec<u8> = f
                .rgb
                .chunks_exact(3)
                .flat_map(|p| [p[0], p[1], p[2], 255])
                .collect();
            let img = RgbaImage::from_raw(w as u32, h as u32, rgba)
                .with_context(|| format!("frame {i}: RGBA buffer of the wrong size"))?;
            let frame = Frame::from_parts(img, 0, 0, Delay::from_numer_denom_ms(delay_ms, 1));
            enc.encode_frame(frame)
                .with_context(|| format!("{}: encoding frame {i}", path.display()))?;
        }
    } // the encoder writes the GIF trailer when dropped
    atomic_write(path, &bytes)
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
