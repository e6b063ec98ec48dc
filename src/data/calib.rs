//! Calibration and pose files of KITTI-360 and KITTI raw (kitti360Scripts `helpers/project.py`;
//! Monodepth2 `kitti_utils.py`), parsed strictly: a missing key or a wrong count is an error that
//! names the file and the key. Matrices are row-major f64.
use anyhow::{anyhow, bail, Result};
use std::collections::BTreeMap;
use std::path::Path;

use super::io::read_text;

/// 4×4 row-major matrix.
pub type Mat4 = [[f64; 4]; 4];

pub const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

pub fn mat_mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// General 4×4 inverse (Gauss-Jordan with partial pivoting); None when singular.
pub fn mat_inv(m: &Mat4) -> Option<Mat4> {
    let mut a = *m;
    let mut inv = IDENTITY;
    for col in 0..4 {
        let pivot = (col..4).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, pivot);
        inv.swap(col, pivot);
        let p = a[col][col];
        for j in 0..4 {
            a[col][j] /= p;
            inv[col][j] /= p;
        }
        for i in 0..4 {
            if i != col {
                let f = a[i][col];
                for j in 0..4 {
                    a[i][j] -= f * a[col][j];
                    inv[i][j] -= f * inv[col][j];
                }
            }
        }
    }
    Some(inv)
}

/// 12 values (3×4 row-major) → 4×4 with a last row 0 0 0 1.
pub fn mat_from_3x4(v: &[f64]) -> Mat4 {
    let mut m = IDENTITY;
    for (i, row) in m.iter_mut().take(3).enumerate() {
        row.copy_from_slice(&v[i * 4..i * 4 + 4]);
    }
    m
}

/// 9 values (3×3 row-major) embedded in a 4×4 identity.
pub fn mat_from_3x3(v: &[f64]) -> Mat4 {
    let mut m = IDENTITY;
    for (i, row) in m.iter_mut().take(3).enumerate() {
        row[..3].copy_from_slice(&v[i * 3..i * 3 + 3]);
    }
    m
}

/// Intrinsics [fx, fy, cx, cy] a pinhole model can use: finite, focal lengths > 0, and the
/// principal point inside the image when its size (H, W) is known. Errors say which value.
pub fn check_intrinsics(k: [f64; 4], size: Option<(usize, usize)>) -> Result<()> {
    let [fx, fy, cx, cy] = k;
    if k.iter().any(|v| !v.is_finite()) {
        bail!("intrinsics [fx, fy, cx, cy] = {k:?} are not all finite");
    }
    if !(fx > 0.0 && fy > 0.0) {
        bail!("focal lengths must be > 0 (fx = {fx}, fy = {fy})");
    }
    if let Some((h, w)) = size {
        if !(cx >= 0.0 && cx <= w as f64 && cy >= 0.0 && cy <= h as f64) {
            bail!("principal point ({cx}, {cy}) lies outside the {w}x{h} image");
        }
    }
    Ok(())
}

/// Tolerance of [`check_rotation`] on RᵀR − I and det R − 1 (calibration files carry about 7
/// significant digits).
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// The upper-left 3×3 block of `m` is a rotation: finite, orthonormal and det +1 within
/// [`ROTATION_TOLERANCE`].
pub fn check_rotation(m: &Mat4) -> Result<()> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        bail!("matrix has non-finite entries");
    }
    let mut worst: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| m[k][i] * m[k][j]).sum();
            worst = worst.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if worst > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
        bail!(
            "rotation is not orthonormal (largest |RᵀR − I| entry {worst:.2e}, det {det:.6}; \
             tolerance {ROTATION_TOLERANCE:e})"
        );
    }
    Ok(())
}

/// `KEY: v1 v2 ...` lines. Values stay text until a key is asked for.
pub struct KeyValues {
    file: String,
    map: BTreeMap<String, String>,
}

impl KeyValues {
    pub fn parse(file: &Path, text: &str) -> Self {
        let map = text
            .lines()
            .filter_map(|l| l.split_once(':'))
            .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
            .collect();
        Self {
            file: file.display().to_string(),
            map,
        }
    }

    pub fn load(file: &Path) -> Result<Self> {
        Ok(Self::parse(file, &read_text(file)?))
    }

    pub fn has(&self, key: &str) -> bool {
        self.map.contains_key(key)
    }

    /// Exactly `n` finite numbers under `key`.
    pub fn floats(&self, key: &str, n: usize) -> Result<Vec<f64>> {
        let text = self
            .map
            .get(key)
            .ok_or_else(|| anyhow!("calibration {}: missing key {key}", self.file))?;
        parse_floats(text, n).map_err(|e| anyhow!("calibration {}: key {key}: {e}", self.file))
    }
}

/// Exactly `n` whitespace-separated finite numbers.
pub fn parse_floats(text: &str, n: usize) -> Result<Vec<f64>> {
    let vals: Vec<f64> = text
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow!("not a number: {t:?}"))
        })
        .collect::<Result<_>>()?;
    if vals.len() != n {
        bail!("expected {n} numbers, found {}", vals.len());
    }
    Ok(vals)
}

/// KITTI-360 perspective camera 00 and LiDAR calibration (`calibration/`).
#[derive(Debug, Clone, PartialEq)]
pub struct Kitti360Calib {
    /// P_rect_00 as 4×4 (last row 0 0 0 1)
    pub p_rect: Mat4,
    /// R_rect_00 embedded in a 4×4 identity
    pub r_rect: Mat4,
    /// S_rect_00 as (H, W) when present
    pub size: Option<(usize, usize)>,
    /// unrectified cam0 → velodyne (calib_cam_to_velo.txt)
    pub cam_to_velo: Mat4,
    /// cam0 → GPS/IMU pose frame (calib_cam_to_pose.txt, image_00), when the file exists
    pub cam_to_pose: Option<Mat4>,
}

impl Kitti360Calib {
    /// Parse `perspective.txt`, `calib_cam_to_velo.txt` and (if present) `calib_cam_to_pose.txt`.
    pub fn load(dir: &Path) -> Result<Self> {
        let persp_file = dir.join("perspective.txt");
        let persp = KeyValues::load(&persp_file)?;
        let p_rect = mat_from_3x4(&persp.floats("P_rect_00", 12)?);
        let r_rect = mat_from_3x3(&persp.floats("R_rect_00", 9)?);
        let size = if persp.has("S_rect_00") {
            Some(wh_to_hw(&persp.floats("S_rect_00", 2)?, &persp_file)?)
        } else {
            None
        };
        let bad = |key: &str, e: anyhow::Error| {
            anyhow!("calibration {}: key {key}: {e}", persp_file.display())
        };
        check_intrinsics(intrinsics_of(&p_rect), size).map_err(|e| bad("P_rect_00", e))?;
        check_rotation(&r_rect).map_err(|e| bad("R_rect_00", e))?;
        let velo_file = dir.join("calib_cam_to_velo.txt");
        let cam_to_velo = mat_from_3x4(
            &parse_floats(&read_text(&velo_file)?, 12)
                .map_err(|e| anyhow!("calibration {}: {e}", velo_file.display()))?,
        );
        if mat_inv(&cam_to_velo).is_none() {
            bail!(
                "calibration {}: singular cam0 → velodyne transform",
                velo_file.display()
            );
        }
        check_rotation(&cam_to_velo)
            .map_err(|e| anyhow!("calibration {}: {e}", velo_file.display()))?;
        let pose_file = dir.join("calib_cam_to_pose.txt");
        let cam_to_pose = if pose_file.exists() {
            let m = mat_from_3x4(&KeyValues::load(&pose_file)?.floats("image_00", 12)?);
            check_rotation(&m)
                .map_err(|e| anyhow!("calibration {}: key image_00: {e}", pose_file.display()))?;
            Some(m)
        } else {
            None
        };
        Ok(Self {
            p_rect,
            r_rect,
            size,
            cam_to_velo,
            cam_to_pose,
        })
    }

    /// velodyne → image: P_rect_00 · R_rect_00 · inv(cam0 → velo) (official viewer and CoDEPS).
    pub fn velo_to_image(&self) -> Mat4 {
        // invertibility was checked in `load`
        let velo_to_cam = mat_inv(&self.cam_to_velo).unwrap_or(IDENTITY);
        mat_mul(&self.p_rect, &mat_mul(&self.r_rect, &velo_to_cam))
    }

    /// Native intrinsics [fx, fy, cx, cy] of the rectified camera 00.
    pub fn intrinsics(&self) -> [f64; 4] {
        intrinsics_of(&self.p_rect)
    }
}

/// [fx, fy, cx, cy] of a projection matrix.
fn intrinsics_of(p: &Mat4) -> [f64; 4] {
    [p[0][0], p[1][1], p[0][2], p[1][2]]
}

fn wh_to_hw(v: &[f64], file: &Path) -> Result<(usize, usize)> {
    let (w, h) = (v[0], v[1]);
    if w < 1.0 || h < 1.0 || w.fract() != 0.0 || h.fract() != 0.0 {
        bail!(
            "calibration {}: image size must be two positive integers, got {w} {h}",
            file.display()
        );
    }
    Ok((h as usize, w as usize))
}

/// KITTI raw per-date calibration for one colour camera (02 left, 03 right).
#[derive(Debug, Clone, PartialEq)]
pub struct KittiRawCalib {
    pub p_rect: Mat4,
    pub r_rect_00: Mat4,
    /// S_rect_0X as (H, W)
    pub size: (usize, usize),
    pub velo_to_cam: Mat4,
}

impl KittiRawCalib {
    /// `calib_cam_to_cam.txt` + `calib_velo_to_cam.txt` in the date folder; `cam` = 2 or 3.
    pub fn load(date_dir: &Path, cam: u8) -> Result<Self> {
        let c2c_file = date_dir.join("calib_cam_to_cam.txt");
        let c2c = KeyValues::load(&c2c_file)?;
        let p_rect = mat_from_3x4(&c2c.floats(&format!("P_rect_0{cam}"), 12)?);
        let r_rect_00 = mat_from_3x3(&c2c.floats("R_rect_00", 9)?);
        let size = wh_to_hw(&c2c.floats(&format!("S_rect_0{cam}"), 2)?, &c2c_file)?;
        let v2c = KeyValues::load(&date_dir.join("calib_velo_to_cam.txt"))?;
        let (r, t) = (v2c.floats("R", 9)?, v2c.floats("T", 3)?);
        let mut velo_to_cam = mat_from_3x3(&r);
        for i in 0..3 {
            velo_to_cam[i][3] = t[i];
        }
        let bad = |file: &str, key: &str, e: anyhow::Error| {
            anyhow!(
                "calibration {}: key {key}: {e}",
                date_dir.join(file).display()
            )
        };
        check_intrinsics(intrinsics_of(&p_rect), Some(size))
            .map_err(|e| bad("calib_cam_to_cam.txt", &format!("P_rect_0{cam}"), e))?;
        check_rotation(&r_rect_00).map_err(|e| bad("calib_cam_to_cam.txt", "R_rect_00", e))?;
        check_rotation(&velo_to_cam).map_err(|e| bad("calib_velo_to_cam.txt", "R", e))?;
        Ok(Self {
            p_rect,
            r_rect_00,
            size,
            velo_to_cam,
        })
    }

    /// velodyne → image: P_rect_0X · R_rect_00 · [R|T]_velo→cam (Monodepth2 generate_depth_map).
    pub fn velo_to_image(&self) -> Mat4 {
        mat_mul(&self.p_rect, &mat_mul(&self.r_rect_00, &self.velo_to_cam))
    }

    pub fn intrinsics(&self) -> [f64; 4] {
        intrinsics_of(&self.p_rect)
    }
}

/// KITTI-360 `poses.txt`: `frame` + 12 numbers (GPS/IMU → world) per line. Errors name the line.
pub fn parse_poses(file: &Path, text: &str) -> Result<BTreeMap<i64, Mat4>> {
    let mut out = BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let (frame, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let frame: i64 = frame.parse().map_err(|_| {
            anyhow!(
                "poses {} line {}: bad frame number {frame:?}",
                file.display(),
                n + 1
            )
        })?;
        // 12 numbers (3×4) or 16 (4×4, cam0_to_world.txt style)
        let count = rest.split_whitespace().count();
        let want = if count == 16 { 16 } else { 12 };
        let v = parse_floats(rest, want)
            .map_err(|e| anyhow!("poses {} line {}: {e}", file.display(), n + 1))?;
        let m = mat_from_3x4(&v[..12]);
        check_rotation(&m).map_err(|e| {
            anyhow!(
                "poses {} line {} (frame {frame}): {e}",
                file.display(),
                n + 1
            )
        })?;
        if out.insert(frame, m).is_some() {
            bail!(
                "poses {} line {}: frame {frame} is listed twice",
                file.display(),
                n + 1
            );
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_and_parsing() {
        let m = mat_from_3x4(&[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, -1.0, 2.0, 1.0, 0.0, 0.0, 3.0]);
        let i = mat_inv(&m).unwrap();
        let p = mat_mul(&m, &i);
        for (r, row) in p.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                assert!((v - IDENTITY[r][c]).abs() < 1e-12);
            }
        }
        assert!(mat_inv(&[[0.0; 4]; 4]).is_none());
        let kv = KeyValues::parse(Path::new("p.txt"), "P_rect_00: 1 2 3\nS_rect_00: 1408 x\n");
        assert_eq!(kv.floats("P_rect_00", 3).unwrap(), vec![1.0, 2.0, 3.0]);
        assert!(kv
            .floats("P_rect_00", 12)
            .unwrap_err()
            .to_string()
            .contains("expected 12 numbers, found 3"));
        assert!(kv
            .floats("S_rect_00", 2)
            .unwrap_err()
            .to_string()
            .contains("not a number"));
        assert!(kv
            .floats("R_rect_00", 9)
            .unwrap_err()
            .to_string()
            .contains("missing key R_rect_00"));
        // intrinsics and rotations a camera model can use
        assert!(check_intrinsics([40.0, 40.0, 31.5, 23.5], Some((48, 64))).is_ok());
        for k in [
            [0.0, 40.0, 31.5, 23.5],
            [40.0, -1.0, 31.5, 23.5],
            [40.0, 40.0, 70.0, 23.5],
            [40.0, f64::NAN, 31.5, 23.5],
        ] {
            assert!(check_intrinsics(k, Some((48, 64))).is_err(), "{k:?}");
        }
        assert!(check_rotation(&m).is_ok());
        let mut skew = m;
        skew[0][1] = -1.1;
        assert!(check_rotation(&skew)
            .unwrap_err()
            .to_string()
            .contains("not orthonormal"));
        let mut mirror = IDENTITY;
        mirror[2][2] = -1.0;
        assert!(check_rotation(&mirror).is_err(), "det -1 is a reflection");
        let e = parse_poses(Path::new("p.txt"), "3 2 0 0 0 0 1 0 0 0 0 1 5\n").unwrap_err();
        assert!(e.to_string().contains("frame 3"), "{e}");
        let twice = "3 1 0 0 0 0 1 0 0 0 0 1 5\n3 1 0 0 0 0 1 0 0 0 0 1 5\n";
        let e = parse_poses(Path::new("p.txt"), twice).unwrap_err();
        assert!(e.to_string().contains("listed twice"), "{e}");
        let poses = parse_poses(Path::new("poses.txt"), "3 1 0 0 0 0 1 0 0 0 0 1 5\n").unwrap();
        assert_eq!(poses[&3][2][3], 5.0);
        assert!(parse_poses(Path::new("poses.txt"), "3 1 0 0\n")
            .unwrap_err()
            .to_string()
            .contains("line 1"));
    }
}
