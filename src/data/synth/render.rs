//! CPU ray caster: one ray through each pixel centre, analytic ray–plane / ray–box / ray–sphere
//! intersections, and screen tiles that list only the primitives whose projected bounds cover
//! them (so a pixel tests a handful of primitives, not the whole street).
//!
//! Depth is the z-coordinate of the hit in the camera frame (what LiDAR projection yields), the
//! ray direction in camera coordinates being `K⁻¹·(u, v, 1)` with z = 1, so the ray parameter is
//! the depth itself.
use super::classes::Class;
use super::math::{add, dot, normalize, scale, sub, Affine, V3};
use super::scene::{Prim, Scene, Shape};
use super::shade;

/// Nothing farther than this (metres along the ray parameter) is hit; beyond is sky. Below the
/// 255.99 m that the uint16 metres×256 encoding can hold, so every non-sky pixel has a depth.
pub const FAR: f64 = 250.0;
const NEAR: f64 = 0.05;
const TILE: usize = 16;

/// A pinhole camera placed in the world.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// projected coordinate of pixel index 0: 0 for KITTI-360 / Cityscapes (round(u) = index),
    /// 1 for KITTI raw (monodepth2 uses round(u) − 1 = index)
    pub pix_off: f64,
    pub cam_to_world: Affine,
}

impl Camera {
    /// Ray direction in camera coordinates through the centre of pixel (row, col); z = 1.
    pub fn ray_cam(&self, row: usize, col: usize) -> V3 {
        self.ray_cam_at(row as f64, col as f64)
    }

    /// Ray direction through the continuous pixel-index position (row, col); z = 1.
    pub fn ray_cam_at(&self, row: f64, col: f64) -> V3 {
        [
            (col + self.pix_off - self.cx) / self.fx,
            (row + self.pix_off - self.cy) / self.fy,
            1.0,
        ]
    }

    /// Continuous pixel-index coordinates (col, row) of a camera-frame point with z > 0.
    pub fn project(&self, p: V3) -> (f64, f64) {
        (
            self.fx * p[0] / p[2] + self.cx - self.pix_off,
            self.fy * p[1] / p[2] + self.cy - self.pix_off,
        )
    }
}

/// One rendered frame, row-major.
#[derive(Debug, Clone)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub class: Vec<Class>,
    /// instance number within the class, 0 = none
    pub inst: Vec<u16>,
    /// camera-frame z of the hit in metres, 0 = sky (no hit)
    pub depth: Vec<f64>,
}

/// A ray hit.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// ray parameter
    pub s: f64,
    /// world point
    pub p: V3,
    pub class: Class,
    pub inst: u16,
}

fn hit_shape(shape: &Shape, o: V3, d: V3, inv: V3, s_max: f64) -> Option<(f64, V3)> {
    match *shape {
        Shape::Aabb { lo, hi } => {
            let (mut t0, mut t1, mut axis) = (NEAR * 0.1, s_max, usize::MAX);
            for a in 0..3 {
                let ta = (lo[a] - o[a]) * inv[a];
                let tb = (hi[a] - o[a]) * inv[a];
                let (tn, tf) = if ta < tb { (ta, tb) } else { (tb, ta) };
                if tn > t0 {
                    t0 = tn;
                    axis = a;
                }
                t1 = t1.min(tf);
                if t0 > t1 {
                    return None;
                }
            }
            // axis == MAX: the origin is inside the box; treat as no hit
            (axis != usize::MAX).then(|| {
                let mut n = [0.0; 3];
                n[axis] = -d[axis].signum();
                (t0, n)
            })
        }
        Shape::Sphere { c, r } => {
            let oc = sub(o, c);
            let a = dot(d, d);
            let b = dot(oc, d);
            let disc = b * b - a * (dot(oc, oc) - r * r);
            if disc < 0.0 {
                return None;
            }
            let s = (-b - disc.sqrt()) / a;
            (s > NEAR * 0.1 && s < s_max).then(|| (s, scale(sub(add(o, scale(d, s)), c), 1.0 / r)))
        }
    }
}

/// Nearest hit of the ray o + s·d among the ground plane and `prims[idx]`: the ray parameter and,
/// for a primitive, its index and the surface normal (None = ground).
fn nearest(prims: &[Prim], idx: &[u32], o: V3, d: V3) -> Option<(f64, Option<(usize, V3)>)> {
    let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
    let mut best = None;
    let mut s_max = FAR;
    if d[2] < 0.0 && o[2] > 0.0 {
        let s = -o[2] / d[2];
        if s < s_max {
            s_max = s;
            best = Some((s, None));
        }
    }
    for &i in idx {
        if let Some((s, n)) = hit_shape(&prims[i as usize].shape, o, d, inv, s_max) {
            s_max = s;
            best = Some((s, Some((i as usize, n))));
        }
    }
    best
}

/// The hit record of a `nearest` result.
fn hit_of(prims: &[Prim], scene: &Scene, o: V3, d: V3, s: f64, what: Option<(usize, V3)>) -> Hit {
    let p = add(o, scale(d, s));
    match what {
        None => Hit {
            s,
            p,
            class: scene.street.ground_class(p[0], p[1]),
            inst: 0,
        },
        Some((i, _)) => Hit {
            s,
            p,
            class: prims[i].class,
            inst: prims[i].inst,
        },
    }
}

/// Screen-space bounds (col0, col1, row0, row1), inclusive, of a primitive, or None if unseen.
fn screen_rect(prim: &Prim, w2c: &Affine, cam: &Camera) -> Option<(usize, usize, usize, usize)> {
    let (lo, hi) = prim.shape.bounds();
    let corners: Vec<V3> = (0..8)
        .map(|k| {
            w2c.apply([
                if k & 1 == 0 { lo[0] } else { hi[0] },
                if k & 2 == 0 { lo[1] } else { hi[1] },
                if k & 4 == 0 { lo[2] } else { hi[2] },
            ])
        })
        .collect();
    if corners.iter().all(|c| c[2] < NEAR) || corners.iter().all(|c| c[2] > FAR) {
        return None;
    }
    let mut pts: Vec<V3> = corners.iter().copied().filter(|c| c[2] >= NEAR).collect();
    // edges crossing the near plane contribute their crossing point
    for a in 0..8usize {
        for bit in [1usize, 2, 4] {
            let b = a | bit;
            if b == a {
                continue;
            }
            let (pa, pb) = (corners[a], corners[b]);
            if (pa[2] < NEAR) != (pb[2] < NEAR) {
                let t = (NEAR - pa[2]) / (pb[2] - pa[2]);
                pts.push(add(pa, scale(sub(pb, pa), t)));
            }
        }
    }
    let (mut u0, mut u1, mut v0, mut v1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in &pts {
        let (u, v) = cam.project(*p);
        u0 = u0.min(u);
        u1 = u1.max(u);
        v0 = v0.min(v);
        v1 = v1.max(v);
    }
    let (w, h) = (cam.width as f64, cam.height as f64);
    if u1 < -1.0 || v1 < -1.0 || u0 > w || v0 > h {
        return None;
    }
    let c = |x: f64, m: f64| x.clamp(0.0, m - 1.0) as usize;
    Some((
        c(u0.floor() - 1.0, w),
        c(u1.ceil() + 1.0, w),
        c(v0.floor() - 1.0, h),
        c(v1.ceil() + 1.0, h),
    ))
}

/// Renders the scene at time `t` through `cam`. The colour of a pixel is the mean of
/// `supersample`² rays on a regular grid inside it (1: the centre ray alone); class, instance
/// and depth are the centre ray's.
pub fn render(scene: &Scene, t: f64, cam: &Camera, supersample: usize) -> Frame {
    let (w, h) = (cam.width, cam.height);
    let o = cam.cam_to_world.t;
    let prims = scene.prims_at(t, o[0] - 40.0, o[0] + FAR);
    let w2c = cam.cam_to_world.inverse();
    let (tw, th) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let mut tiles: Vec<Vec<u32>> = vec![Vec::new(); tw * th];
    for (i, p) in prims.iter().enumerate() {
        if let Some((c0, c1, r0, r1)) = screen_rect(p, &w2c, cam) {
            for ty in r0 / TILE..=r1 / TILE {
                for tx in c0 / TILE..=c1 / TILE {
                    tiles[ty * tw + tx].push(i as u32);
                }
            }
        }
    }
    let n = w * h;
    let mut f = Frame {
        width: w,
        height: h,
        rgb: vec![0; 3 * n],
        class: vec![Class::Sky; n],
        inst: vec![0; n],
        depth: vec![0.0; n],
    };
    let rot = cam.cam_to_world.r;
    for ty in 0..th {
        for tx in 0..tw {
            let idx = &tiles[ty * tw + tx];
            for row in ty * TILE..((ty + 1) * TILE).min(h) {
                for col in tx * TILE..((tx + 1) * TILE).min(w) {
                    let d = rot.apply(cam.ray_cam(row, col));
                    let k = row * w + col;
                    let shade_ray = |d: V3, hit: Option<(f64, Option<(usize, V3)>)>| match hit {
                        Some((s, what)) => {
                            let p = add(o, scale(d, s));
                            let dist = s * dot(d, d).sqrt();
                            match what {
                                None => {
                                    let class = hit_of(&prims, scene, o, d, s, what).class;
                                    shade::shade_ground(p, class, dist, d)
                                }
                                Some((i, n)) => shade::shade_prim(&prims[i], p, n, dist, d),
                            }
                        }
                        None => shade::sky(d),
                    };
                    let centre = nearest(&prims, idx, o, d);
                    if let Some((s, what)) = centre {
                        let hit = hit_of(&prims, scene, o, d, s, what);
                        f.class[k] = hit.class;
                        f.inst[k] = hit.inst;
                        f.depth[k] = s;
                    }
                    let rgb = if supersample <= 1 {
                        shade_ray(d, centre)
                    } else {
                        let n = supersample;
                        let mut acc = [0.0f64; 3];
                        for i in 0..n {
                            for j in 0..n {
                                let dy = (i as f64 + 0.5) / n as f64 - 0.5;
                                let dx = (j as f64 + 0.5) / n as f64 - 0.5;
                                let ds =
                                    rot.apply(cam.ray_cam_at(row as f64 + dy, col as f64 + dx));
                                let c = shade_ray(ds, nearest(&prims, idx, o, ds));
                                for (a, v) in acc.iter_mut().zip(c) {
                                    *a += v / (n * n) as f64;
                                }
                            }
                        }
                        acc
                    };
                    for (dst, c) in f.rgb[3 * k..3 * k + 3].iter_mut().zip(rgb) {
                        *dst = shade::to_u8(c);
                    }
                }
            }
        }
    }
    f
}

/// Casts unit-direction rays from `o` (world) against everything within `range` metres of `o`;
/// used for the LiDAR returns outside the camera's view. Returns the hit per ray (or None).
pub fn cast_all(scene: &Scene, t: f64, o: V3, dirs: &[V3], range: f64) -> Vec<Option<Hit>> {
    let prims = scene.prims_at(t, o[0] - range, o[0] + range);
    let all: Vec<u32> = (0..prims.len() as u32).collect();
    dirs.iter()
        .map(|&d| {
            let d = normalize(d);
            nearest(&prims, &all, o, d)
                .map(|(s, what)| hit_of(&prims, scene, o, d, s, what))
                .filter(|h| h.s <= range)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synth::math::M3;

    #[test]
    fn box_and_sphere_hits() {
        let b = Shape::Aabb {
            lo: [5.0, -1.0, -1.0],
            hi: [6.0, 1.0, 1.0],
        };
        let d = [1.0, 0.0, 0.0];
        let inv = [1.0, f64::INFINITY, f64::INFINITY];
        let (s, n) = hit_shape(&b, [0.0; 3], d, inv, 100.0).unwrap();
        assert!((s - 5.0).abs() < 1e-12 && n == [-1.0, 0.0, 0.0]);
        assert!(hit_shape(&b, [0.0, 2.0, 0.0], d, inv, 100.0).is_none());
        assert!(hit_shape(&b, [0.0; 3], d, inv, 4.0).is_none());
        let sp = Shape::Sphere {
            c: [10.0, 0.0, 0.0],
            r: 2.0,
        };
        let (s, n) = hit_shape(&sp, [0.0; 3], d, inv, 100.0).unwrap();
        assert!((s - 8.0).abs() < 1e-12 && (n[0] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn camera_projects_its_own_rays_to_pixel_centres() {
        for pix_off in [0.0, 1.0] {
            let cam = Camera {
                width: 64,
                height: 32,
                fx: 50.0,
                fy: 48.0,
                cx: 31.7,
                cy: 15.2,
                pix_off,
                cam_to_world: Affine::new(M3::identity(), [0.0; 3]),
            };
            let p = scale(cam.ray_cam(7, 40), 12.5);
            let (u, v) = cam.project(p);
            assert!((u - 40.0).abs() < 1e-9 && (v - 7.0).abs() < 1e-9);
        }
    }
}
