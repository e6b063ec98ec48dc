//! File access shared by the readers: strict PNG decoding (bit depth and channels checked),
//! velodyne `.bin` scans, frame listings and a stable hash for cache keys.
//! Every error names the file.
use anyhow::{anyhow, bail, Context, Result};
use image::{DynamicImage, ImageReader};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// A decoded single-channel or RGB image, row-major (HWC for RGB).
#[derive(Debug, Clone, PartialEq)]
pub struct Plane<T> {
    pub height: usize,
    pub width: usize,
    pub data: Vec<T>,
}

fn decode(path: &Path, allow_jpeg: bool) -> Result<DynamicImage> {
    let reader = ImageReader::open(path)
        .with_context(|| format!("{}: cannot open", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let format = reader.format();
    let ok = format == Some(image::ImageFormat::Png)
        || (allow_jpeg && format == Some(image::ImageFormat::Jpeg));
    if !ok {
        bail!("{}: not a PNG file", path.display());
    }
    reader
        .decode()
        .map_err(|e| anyhow!("{}: unreadable or truncated image: {e}", path.display()))
}

fn kind_name(img: &DynamicImage) -> String {
    format!("{:?}", img.color())
}

/// 8-bit RGB (an alpha channel is dropped; JPEG accepted for KITTI raw). HWC u8.
pub fn read_rgb8(path: &Path) -> Result<Plane<u8>> {
    let img = decode(path, true)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = match img {
        DynamicImage::ImageRgb8(b) => b.into_raw(),
        DynamicImage::ImageRgba8(b) => b
            .into_raw()
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        other => bail!(
            "{}: wrong PNG format {}: expected 8-bit RGB",
            path.display(),
            kind_name(&other)
        ),
    };
    Ok(Plane {
        height: h,
        width: w,
        data,
    })
}

/// 8-bit single-channel (e.g. KITTI-360 `semantic/*.png`).
pub fn read_gray8(path: &Path) -> Result<Plane<u8>> {
    match decode(path, false)? {
        DynamicImage::ImageLuma8(b) => Ok(Plane {
            height: b.height() as usize,
            width: b.width() as usize,
            data: b.into_raw(),
        }),
        other => bail!(
            "{}: wrong bit depth / channels {}: expected 8-bit grey",
            path.display(),
            kind_name(&other)
        ),
    }
}

/// 16-bit single-channel (instance, panoptic and depth PNGs).
pub fn read_gray16(path: &Path) -> Result<Plane<u16>> {
    match decode(path, false)? {
        DynamicImage::ImageLuma16(b) => Ok(Plane {
            height: b.height() as usize,
            width: b.width() as usize,
            data: b.into_raw(),
        }),
        other => bail!(
            "{}: wrong bit depth / channels {}: expected 16-bit grey",
            path.display(),
            kind_name(&other)
        ),
    }
}

/// What a PNG must be, for [`check_png`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PngKind {
    Rgb8,
    Gray8,
    Gray16,
}

/// Fully decode a PNG of the expected kind and return its size (H, W).
pub fn check_png(path: &Path, kind: PngKind) -> Result<(usize, usize)> {
    match kind {
        PngKind::Rgb8 => read_rgb8(path).map(|p| (p.height, p.width)),
        PngKind::Gray8 => read_gray8(path).map(|p| (p.height, p.width)),
        PngKind::Gray16 => read_gray16(path).map(|p| (p.height, p.width)),
    }
}

/// A velodyne scan: float32 x, y, z, reflectance per point. Non-finite points are dropped.
pub fn read_velodyne(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("{}: cannot read LiDAR scan", path.display()))?;
    if bytes.len() % 16 != 0 {
        bail!(
            "{}: truncated LiDAR scan: {} bytes is not a multiple of 16 (x, y, z, r float32)",
            path.display(),
            bytes.len()
        );
    }
    let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    Ok(bytes
        .chunks_exact(16)
        .map(|p| [f(&p[0..4]), f(&p[4..8]), f(&p[8..12]), f(&p[12..16])])
        .filter(|p| p[..3].iter().all(|v| v.is_finite()))
        .collect())
}

/// Numbered files `<number>.<ext>` in `dir` (e.g. `0000000250.png`); an absent folder is empty.
pub fn list_frames(dir: &Path, ext: &str) -> Result<BTreeSet<i64>> {
    let mut out = BTreeSet::new();
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e).with_context(|| format!("{}: cannot list", dir.display())),
    };
    for entry in rd {
        let entry = entry.with_context(|| format!("{}: cannot list", dir.display()))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if let Some(stem) = name.strip_suffix(ext).and_then(|s| s.strip_suffix('.')) {
            if !stem.is_empty() && stem.bytes().all(|b| b.is_ascii_digit()) {
                if let Ok(n) = stem.parse() {
                    out.insert(n);
                }
            }
        }
    }
    Ok(out)
}

/// `{frame:010}.{ext}` inside `dir`.
/// A reader's warning for the frames missing inside the numbering range of an image folder
/// (what `pdcast check-data` reports as problems): the samples that need them are skipped, and
/// the warning names the first missing file and the count.
pub fn warn_gaps(dir: &Path, frames: &BTreeSet<i64>, ext: &str) {
    let (Some(&lo), Some(&hi)) = (frames.first(), frames.last()) else {
        return;
    };
    let missing: Vec<i64> = (lo..=hi).filter(|f| !frames.contains(f)).collect();
    if let Some(&first) = missing.first() {
        eprintln!(
            "warning: {}: missing frame {first} ({} missing between {lo} and {hi}); the samples \
             that need them are skipped (pdcast check-data lists every problem)",
            frame_path(dir, first, ext).display(),
            missing.len()
        );
    }
}

pub fn frame_path(dir: &Path, frame: i64, ext: &str) -> PathBuf {
    dir.join(format!("{frame:010}.{ext}"))
}

/// Read a text file, naming it on failure.
/// An error naming `path` when a decoded plane of (h, w) is not the split's `native` size.
pub fn check_size(path: &Path, (h, w): (usize, usize), native: (usize, usize)) -> Result<()> {
    if (h, w) != native {
        bail!(
            "{}: is {w}x{h}, the split's images are {}x{}",
            path.display(),
            native.1,
            native.0
        );
    }
    Ok(())
}

pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))
}

/// FNV-1a 64-bit: a stable (Rust-version independent) hash for cache file names.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Length and modification time (ns since the epoch) of a file, for cache keys.
pub fn file_stamp(path: &Path) -> Result<(u64, u128)> {
    let m = std::fs::metadata(path).with_context(|| format!("{}: missing", path.display()))?;
    let t = m
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    Ok((m.len(), t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pdcast_io_{}_{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn png_kinds_are_checked_and_truncation_reported() {
        let d = tmp("png");
        let p16 = d.join("a.png");
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(3, 2, vec![0u16, 1, 2, 3, 4, 65535])
            .unwrap()
            .save(&p16)
            .unwrap();
        let got = read_gray16(&p16).unwrap();
        assert_eq!((got.height, got.width, got.data[5]), (2, 3, 65535));
        assert!(read_gray8(&p16)
            .unwrap_err()
            .to_string()
            .contains("expected 8-bit grey"));
        let bytes = std::fs::read(&p16).unwrap();
        std::fs::write(&p16, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_gray16(&p16).unwrap_err().to_string();
        assert!(e.contains("a.png"), "{e}");
        assert!(read_rgb8(&d.join("missing.png"))
            .unwrap_err()
            .to_string()
            .contains("missing.png"));
    }

    #[test]
    fn velodyne_truncation_and_listing() {
        let d = tmp("velo");
        let p = d.join("0000000001.bin");
        let pts: Vec<u8> = [1.0f32, 2.0, 3.0, 0.5, f32::NAN, 0.0, 0.0, 0.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(&p, &pts).unwrap();
        assert_eq!(read_velodyne(&p).unwrap(), vec![[1.0, 2.0, 3.0, 0.5]]);
        std::fs::write(&p, &pts[..20]).unwrap();
        assert!(read_velodyne(&p)
            .unwrap_err()
            .to_string()
            .contains("truncated"));
        std::fs::write(d.join("x.bin"), b"").unwrap();
        assert_eq!(
            list_frames(&d, "bin")
                .unwrap()
                .into_iter()
                .collect::<Vec<_>>(),
            vec![1]
        );
        assert!(list_frames(&d.join("absent"), "bin").unwrap().is_empty());
    }
}
