//! LiDAR scan → sparse depth map by projection, and its on-disk cache.
//!
//! Conventions (kitti360Scripts `viewer/kitti360Viewer3DRaw.py` `projectVeloToImage`; Monodepth2
//! `kitti_utils.generate_depth_map`; CoDEPS `datasets/kitti_360.py`): a point is projected at the
//! *native* image size with the dataset's rounding rule, then its native pixel (u, v) goes to the
//! feed pixel (⌊(u+½)·W/Wn⌋, ⌊(v+½)·H/Hn⌋), the same centre-aligned mapping the label resize uses.
//! Where several points land on one feed pixel the **closest** wins (the KITTI-360 viewer and
//! CoDEPS let the last write win; see docs/datasets.md). Depth maps are cached per (scan file
//! length + mtime, projection, sizes, rule, cap).
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

use super::calib::Mat4;
use super::io::{file_stamp, fnv1a64, read_velodyne};
use crate::util::atomic_write_shared;

/// Pixel rule of a dataset's reference depth generator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelRule {
    /// KITTI-360 official viewer / CoDEPS: u = round(px/z), depth = camera z, keep z > 0
    Kitti360,
    /// Monodepth2 `generate_depth_map`: keep velodyne x ≥ 0, u = round(px/pz) − 1
    /// (MATLAB devkit offset); depth = velodyne x if `velodyne_x_depth` else camera z
    Monodepth2 { velodyne_x_depth: bool },
}

/// Projection of one camera at one feed size.
#[derive(Debug, Clone, PartialEq)]
pub struct Projector {
    /// velodyne → image, rows 0..3 used (P · R_rect · T_velo→cam)
    pub velo_to_image: Mat4,
    /// native image size (H, W) the calibration refers to
    pub native: (usize, usize),
    /// output depth map size (H, W)
    pub feed: (usize, usize),
    pub rule: PixelRule,
    /// points are kept when 0 < depth < max_depth (metres)
    pub max_depth: f64,
}

impl Projector {
    /// Sparse depth map [H_feed × W_feed] in metres, 0 = no point.
    pub fn project(&self, points: &[[f32; 4]]) -> Vec<f32> {
        let (hn, wn) = self.native;
        let (hf, wf) = self.feed;
        let mut depth = vec![f32::INFINITY; hf * wf];
        let p = &self.velo_to_image;
        let (sx, sy) = (wf as f64 / wn as f64, hf as f64 / hn as f64);
        for pt in points {
            let (x, y, z) = (pt[0] as f64, pt[1] as f64, pt[2] as f64);
            let px = p[0][0] * x + p[0][1] * y + p[0][2] * z + p[0][3];
            let py = p[1][0] * x + p[1][1] * y + p[1][2] * z + p[1][3];
            let pz = p[2][0] * x + p[2][1] * y + p[2][2] * z + p[2][3];
            if pz <= 0.0 {
                continue;
            }
            let (u, v, d) = match self.rule {
                PixelRule::Kitti360 => {
                    ((px / pz).round_ties_even(), (py / pz).round_ties_even(), pz)
                }
                PixelRule::Monodepth2 { velodyne_x_depth } => {
                    if x < 0.0 {
                        continue;
                    }
                    let d = if velodyne_x_depth { x } else { pz };
                    (
                        (px / pz).round_ties_even() - 1.0,
                        (py / pz).round_ties_even() - 1.0,
                        d,
                    )
                }
            };
            if !(d > 0.0 && d < self.max_depth)
                || u < 0.0
                || v < 0.0
                || u >= wn as f64
                || v >= hn as f64
            {
                continue;
            }
            let fu = (((u + 0.5) * sx) as usize).min(wf - 1);
            let fv = (((v + 0.5) * sy) as usize).min(hf - 1);
            let slot = &mut depth[fv * wf + fu];
            *slot = slot.min(d as f32);
        }
        for d in &mut depth {
            if !d.is_finite() {
                *d = 0.0;
            }
        }
        depth
    }

    /// The same projection with the output at the native size (one point per native pixel,
    /// the closest, as Monodepth2's `generate_depth_map` keeps it).
    pub fn at_native(&self) -> Projector {
        Projector {
            feed: self.native,
            ..self.clone()
        }
    }

    /// Everything the depth map depends on besides the scan itself.
    fn key_text(&self) -> String {
        let p: Vec<String> = self
            .velo_to_image
            .iter()
            .take(3)
            .flatten()
            .map(|v| format!("{v:e}"))
            .collect();
        format!(
            "rule={:?};native={:?};feed={:?};max={:e};P={}",
            self.rule,
            self.native,
            self.feed,
            self.max_depth,
            p.join(",")
        )
    }
}

/// Disk cache of projected depth maps: `<dir>/<hash>.depth`, written atomically. A corrupt or
/// mismatching entry is recomputed, never trusted (the full key is stored and compared).
#[derive(Debug, Clone)]
pub struct DepthCache {
    dir: Option<PathBuf>,
}

const MAGIC: &[u8; 8] = b"PDDEPTH1";

impl DepthCache {
    /// `None` disables caching. The temporary files of killed writers in `dir` are removed
    /// ([`crate::temps::remove_stale_temps`]; the entries of live ones stay).
    pub fn new(dir: Option<PathBuf>) -> Result<Self> {
        if let Some(d) = &dir {
            crate::temps::remove_stale_temps(d).context("depth cache (data.cache_dir)")?;
        }
        Ok(Self { dir })
    }

    /// The depth map of `scan` under `proj`, from the cache when valid.
    pub fn depth(&self, scan: &Path, proj: &Projector) -> Result<Vec<f32>> {
        let Some(dir) = &self.dir else {
            return Ok(proj.project(&read_velodyne(scan)?));
        };
        let (len, mtime) = file_stamp(scan)?;
        let abs = std::fs::canonicalize(scan).unwrap_or_else(|_| scan.to_path_buf());
        let key = format!(
            "v1;scan={};len={len};mtime={mtime};{}",
            abs.display(),
            proj.key_text()
        );
        let file = dir.join(format!("{:016x}.depth", fnv1a64(key.as_bytes())));
        if let Ok(bytes) = std::fs::read(&file) {
            if let Some(map) = decode_entry(&bytes, &key, proj.feed) {
                return Ok(map);
            }
        }
        let map = proj.project(&read_velodyne(scan)?);
        atomic_write_shared(&file, &encode_entry(&key, proj.feed, &map)).with_context(|| {
            format!(
                "depth cache (set data.cache_dir to a writable folder) for {}",
                scan.display()
            )
        })?;
        Ok(map)
    }
}

fn encode_entry(key: &str, (h, w): (usize, usize), map: &[f32]) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    let nz: Vec<(u32, f32)> = map
        .iter()
        .enumerate()
        .filter(|(_, d)| **d > 0.0)
        .map(|(i, d)| (i as u32, *d))
        .collect();
    for v in [key.len() as u32, h as u32, w as u32, nz.len() as u32] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(key.as_bytes());
    for (i, d) in nz {
        out.extend_from_slice(&i.to_le_bytes());
        out.extend_from_slice(&d.to_le_bytes());
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

fn decode_entry(bytes: &[u8], key: &str, (h, w): (usize, usize)) -> Option<Vec<f32>> {
    let u32_at = |o: usize| {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let body = bytes.len().checked_sub(4)?;
    if !bytes.starts_with(MAGIC) || crc32fast::hash(&bytes[..body]) != u32_at(body)? {
        return None;
    }
    let (klen, eh, ew, n) = (
        u32_at(8)? as usize,
        u32_at(12)? as usize,
        u32_at(16)? as usize,
        u32_at(20)? as usize,
    );
    let kend = 24 + klen;
    if (eh, ew) != (h, w) || bytes.get(24..kend)? != key.as_bytes() || kend + n * 8 != body {
        return None;
    }
    let mut map = vec![0.0f32; h * w];
    for j in 0..n {
        let o = kend + j * 8;
        let i = u32_at(o)? as usize;
        *map.get_mut(i)? = f32::from_bits(u32_at(o + 4)?);
    }
    Some(map)
}

/// Cache folder for a dataset: `cache_dir` if set, else `<root>/.pdcast_cache`; `<kind>` below it.
pub fn cache_folder(cache_dir: &str, root: &Path, kind: &str) -> PathBuf {
    let base = if cache_dir.is_empty() {
        root.join(".pdcast_cache")
    } else {
        PathBuf::from(cache_dir)
    };
    base.join("depth").join(kind)
}

/// Refuse a projection whose sizes are zero (a garbled S_rect).
pub fn check_sizes(native: (usize, usize), feed: (usize, usize), what: &str) -> Result<()> {
    if native.0 == 0 || native.1 == 0 || feed.0 == 0 || feed.1 == 0 {
        bail!("{what}: image size must be positive (native {native:?}, feed {feed:?})");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::calib::IDENTITY;

    fn pinhole(f: f64, cx: f64, cy: f64) -> Mat4 {
        // points already in camera coordinates
        let mut m = IDENTITY;
        m[0] = [f, 0.0, cx, 0.0];
        m[1] = [0.0, f, cy, 0.0];
        m
    }

    #[test]
    fn closest_point_wins_and_cap_applies() {
        let proj = Projector {
            velo_to_image: pinhole(10.0, 4.0, 3.0),
            native: (6, 8),
            feed: (6, 8),
            rule: PixelRule::Kitti360,
            max_depth: 80.0,
        };
        // (0,0,z) lands on the principal point (4, 3)
        let pts = [
            [0.0, 0.0, 5.0, 0.0],
            [0.0, 0.0, 2.0, 0.0],
            [0.0, 0.0, 90.0, 0.0],
            [0.0, 0.0, -1.0, 0.0],
            [100.0, 0.0, 1.0, 0.0],
        ];
        let d = proj.project(&pts);
        assert_eq!(d[3 * 8 + 4], 2.0);
        assert_eq!(d.iter().filter(|v| **v > 0.0).count(), 1);
        // half-way ties round to even: u = 4.5 -> 4, v = 2.5 -> 2
        let proj = Projector {
            velo_to_image: pinhole(8.0, 4.0, 3.0),
            ..proj
        };
        let d = proj.project(&[[0.0625, -0.0625, 1.0, 0.0]]);
        assert_eq!(d[2 * 8 + 4], 1.0);
    }

    #[test]
    fn monodepth2_rule_and_downsampling() {
        let proj = Projector {
            velo_to_image: pinhole(10.0, 4.0, 3.0),
            native: (6, 8),
            feed: (3, 4),
            rule: PixelRule::Monodepth2 {
                velodyne_x_depth: true,
            },
            max_depth: 80.0,
        };
        // native pixel (4-1, 3-1) = (3, 2) -> feed (1, 1); depth = x = 0 is not > 0, so use x = 0.1
        let d = proj.project(&[[0.1, 0.0, 10.0, 0.0], [-0.1, 0.0, 10.0, 0.0]]);
        let (u, v) = (
            ((10.0f64 * 0.1 / 10.0 + 4.0).round_ties_even() - 1.0) as usize,
            2usize,
        );
        assert_eq!(d[(v / 2) * 4 + u / 2], 0.1f32);
        assert_eq!(d.iter().filter(|x| **x > 0.0).count(), 1);
    }

    #[test]
    fn cache_round_trip_and_corruption() {
        let dir = std::env::temp_dir().join(format!("pdcast_lidar_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let scan = dir.join("0000000000.bin");
        let pts: Vec<u8> = [0.0f32, 0.0, 5.0, 0.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(&scan, pts).unwrap();
        let proj = Projector {
            velo_to_image: pinhole(10.0, 4.0, 3.0),
            native: (6, 8),
            feed: (6, 8),
            rule: PixelRule::Kitti360,
            max_depth: 80.0,
        };
        let cache = DepthCache::new(Some(dir.join("cache"))).unwrap();
        let a = cache.depth(&scan, &proj).unwrap();
        let entries: Vec<_> = std::fs::read_dir(dir.join("cache"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(entries.len(), 1);
        assert_eq!(cache.depth(&scan, &proj).unwrap(), a);
        std::fs::write(&entries[0], b"PDDEPTH1garbage").unwrap();
        assert_eq!(cache.depth(&scan, &proj).unwrap(), a);
        assert_eq!(a[3 * 8 + 4], 5.0);
        // what a killed writer left goes when the cache is opened again
        let stale = dir
            .join("cache")
            .join(format!(".x.depth.0.tmp-{}", 0x7fff_fff0));
        std::fs::write(&stale, b"half").unwrap();
        DepthCache::new(Some(dir.join("cache"))).unwrap();
        assert!(!stale.exists() && entries[0].is_file());
    }
}
