//! The photometric signal of the *exact* geometry of a synthetic KITTI-360 tree against wrong
//! geometry: each horizon target's depth from the generator's `synthetic_exact_depth/` sidecar
//! (cut, zoomed and flipped as the sample was) and T_{target→source} = inv(C_s)·C_t from the
//! batch's `cam_to_world`, fed through pdcast's own batch pipeline (training role, with and
//! without crops / zoom / flips / jitter) into `BackprojectDepth` → `Project3D` → `warp` →
//! `reprojection_loss` and `multiscale_photometric_loss`, with the batch's K / inv_K and the
//! clean frames and sources that `ForecastTask::losses` uses.
//!
//! The warped/unwarped L1 ratio (and pe, min pe, automask share, photo loss) of exact depth +
//! exact pose is tabled with wrong poses (inverted, rotation transposed, sources swapped,
//! un-mirrored on flipped samples, identity, a randomly initialised PoseNet, a world-frame
//! mix-up), wrong depth (far plane, ×2) and wrong K (cx + 2 px, the uncropped K). Checked: the
//! exact ratio is below a per-tree limit; inverted, swapped, world mix-up and identity poses are
//! ≥ 1.4× worse; the uncropped K ≥ 1.3× worse on cropped samples; the inverted pose is
//! geometrically (plain f64) much less consistent; the exact warp beats the identity for most
//! pixels. That the exact geometry itself is right is `photometric_geometry`'s.
//! Trees: rendered at 64×192; rendered at 256×768 and resized to 64×192 by the reader
//! (antialiased); 192×704 with `PDCAST_PHOTO_FULL=1`.
//! Run: `make test-one T=photometric_wrong_geometry F=--nocapture` (about 2 min on 2
//! cores; 3 min more with `PDCAST_PHOTO_FULL=1`).
// index loops over (sample, source, row, column) read more plainly than iterator chains here
#![allow(clippy::needless_range_loop)]
mod common;
mod photometric;

use pdcast::model::pose::PoseNet;
use photometric::*;
use std::collections::BTreeMap;
use tch::{nn, Device, Kind, Tensor};

const EXACT: &str = "exact depth + exact pose";
const INVERTED: &str = "exact depth, pose inverted";
const TRANSPOSED: &str = "exact depth, rotation transposed";
const SWAPPED: &str = "exact depth, sources swapped";
const IDENTITY_POSE: &str = "exact depth, identity pose";
const UNMIRRORED: &str = "exact depth, flip not mirrored";
const RANDOM_POSENET: &str = "exact depth, random PoseNet";
const FAR: &str = "far plane (100 m) + exact pose";
const DEPTH_X2: &str = "exact depth x2 + exact pose";
const CX_PLUS_2: &str = "exact depth + exact pose, cx+2px";
const UNCROPPED_K: &str = "exact depth + exact pose, K of uncropped";
const WORLD_MIX: &str = "exact depth, pose from world mix-up";

/// The variants in the order they are run (the automask noise is drawn in this order) and tabled.
const VARIANTS: [&str; 12] = [
    EXACT,
    INVERTED,
    TRANSPOSED,
    SWAPPED,
    IDENTITY_POSE,
    UNMIRRORED,
    RANDOM_POSENET,
    FAR,
    DEPTH_X2,
    CX_PLUS_2,
    UNCROPPED_K,
    WORLD_MIX,
];

/// The sums of one case.
#[derive(Default)]
struct CaseResult {
    accs: BTreeMap<&'static str, Acc>,
    geo: BTreeMap<&'static str, Geo>,
    /// |t| of the exact T_{target→source} and of the random PoseNet's
    trans: Vec<f64>,
    rand_trans: Vec<f64>,
}

/// The wrong poses of one horizon (per source, per sample), all from the exact ones.
struct WrongPoses {
    inverted: Vec<Vec<M4>>,
    transposed: Vec<Vec<M4>>,
    swapped: Vec<Vec<M4>>,
    identity: Vec<Vec<M4>>,
    unmirrored: Vec<Vec<M4>>,
    world_mix: Vec<Vec<M4>>,
}

fn wrong_poses(step: &Step, k: usize, exact: &[Vec<M4>]) -> WrongPoses {
    let each = |f: &dyn Fn(usize, &M4) -> M4| -> Vec<Vec<M4>> {
        exact
            .iter()
            .map(|v| v.iter().enumerate().map(|(j, m)| f(j, m)).collect())
            .collect()
    };
    let transpose = |m: &M4| {
        let mut o = *m;
        for r in 0..3 {
            for c in 0..3 {
                o[r][c] = m[c][r];
            }
        }
        o
    };
    let tg = &step.batch.targets[k];
    let c2w = |j: usize, fi: i64| c2w(&step.samples[j], fi as usize);
    WrongPoses {
        inverted: each(&|_, m| inv_rigid(m)),
        transposed: each(&|_, m| transpose(m)),
        swapped: exact.iter().rev().cloned().collect(),
        identity: each(&|_, _| IDENTITY),
        unmirrored: each(&|j, m| {
            if step.samples[j].flipped {
                mul(&MIRROR, &mul(m, &MIRROR))
            } else {
                *m
            }
        }),
        // world mix-up: inv(C_t)·C_s (source -> target written as target -> source) is the
        // inverse; C_t·inv(C_s) is a frame mix-up (world-frame relative motion)
        world_mix: tg
            .sources
            .iter()
            .map(|&si| {
                (0..step.b)
                    .map(|j| mul(&c2w(j, tg.frame), &inv_rigid(&c2w(j, si))))
                    .collect()
            })
            .collect(),
    }
}

/// A randomly initialised PoseNet's T_{target→source}, one `[B, 4, 4]` per source.
fn random_poses(posenet: &PoseNet, step: &Step, hz: &Horizon) -> Vec<Tensor> {
    let (batch, tg) = (&step.batch, &step.batch.targets[hz.k]);
    tch::no_grad(|| {
        let norm = |x: &Tensor| (x - 0.45) / 0.225;
        let target = norm(&batch.frames.select(1, tg.frame));
        tg.sources
            .iter()
            .map(|&si| {
                let src = norm(&batch.frames.select(1, si));
                let past = batch.frame_offsets[si as usize] < hz.to;
                posenet.predict_pose(&target, &src, past, true)
            })
            .collect()
    })
}

/// K (or inv_K, `inverse`) of the batch with each sample's cx moved by `dcx[j]` pixels.
fn shifted_k(step: &Step, m: &Tensor, dcx: &[f64], inverse: bool) -> Tensor {
    let mut v = to_vec(m);
    for j in 0..step.b {
        let kj = step.samples[j].intrinsics;
        let cx = kj[2] + dcx[j];
        if inverse {
            v[j * 16 + 2] = (-cx / kj[0]) as f32;
        } else {
            v[j * 16 + 2] = cx as f32;
        }
    }
    Tensor::from_slice(&v).view([step.b as i64, 4, 4])
}

/// Every variant of one horizon through pdcast's reprojection and multiscale loss, and the
/// plain f64 consistency of the pose variants.
fn run_variants(step: &Step, hz: &Horizon, posenet: &PoseNet, r: &mut CaseResult) {
    let (batch, (b, h, w)) = (&step.batch, (step.b, step.h, step.w));
    let wrong = wrong_poses(step, hz.k, &hz.exact);
    let random = random_poses(posenet, step, hz);
    for t in &random {
        let tv = to_vec(t);
        for j in 0..b {
            let o = j * 16;
            let sq = |i: usize| (tv[o + i] as f64).powi(2);
            r.rand_trans.push((sq(3) + sq(7) + sq(11)).sqrt());
        }
    }
    r.trans
        .extend(hz.exact.iter().flatten().map(translation_norm));
    let far = Tensor::zeros(
        [b as i64, 1, h as i64, w as i64],
        (Kind::Float, Device::Cpu),
    );
    let x2: Vec<f32> = hz
        .disp_v
        .iter()
        .map(|&d| depth_to_disp(disp_depth(d as f64) * 2.0) as f32)
        .collect();
    let disp_x2 = Tensor::from_slice(&x2).view([b as i64, 1, h as i64, w as i64]);
    let two = vec![2.0; b];
    let uncropped: Vec<f64> = step
        .samples
        .iter()
        .map(|s| s.crop.x0 as f64 * if s.flipped { -1.0 } else { 1.0 })
        .collect();
    let (k2, ik2) = (
        shifted_k(step, &batch.k, &two, false),
        shifted_k(step, &batch.inv_k, &two, true),
    );
    let (ku, iku) = (
        shifted_k(step, &batch.k, &uncropped, false),
        shifted_k(step, &batch.inv_k, &uncropped, true),
    );
    let (kk, ik) = (&batch.k, &batch.inv_k);
    let with = |disp, poses: &[Vec<M4>], k, inv_k| Warp {
        disp,
        poses: poses_tensor(poses),
        k,
        inv_k,
    };
    let runs: Vec<(&'static str, Warp)> = vec![
        (EXACT, with(&hz.disp, &hz.exact, kk, ik)),
        (INVERTED, with(&hz.disp, &wrong.inverted, kk, ik)),
        (TRANSPOSED, with(&hz.disp, &wrong.transposed, kk, ik)),
        (SWAPPED, with(&hz.disp, &wrong.swapped, kk, ik)),
        (IDENTITY_POSE, with(&hz.disp, &wrong.identity, kk, ik)),
        (UNMIRRORED, with(&hz.disp, &wrong.unmirrored, kk, ik)),
        (
            RANDOM_POSENET,
            Warp {
                disp: &hz.disp,
                poses: random,
                k: kk,
                inv_k: ik,
            },
        ),
        (FAR, with(&far, &hz.exact, kk, ik)),
        (DEPTH_X2, with(&disp_x2, &hz.exact, kk, ik)),
        (CX_PLUS_2, with(&hz.disp, &hz.exact, &k2, &ik2)),
        (UNCROPPED_K, with(&hz.disp, &hz.exact, &ku, &iku)),
        (WORLD_MIX, with(&hz.disp, &wrong.world_mix, kk, ik)),
    ];
    assert!(runs.iter().map(|r| r.0).eq(VARIANTS));
    tch::manual_seed(1);
    for (name, wp) in &runs {
        let acc = r.accs.entry(name).or_default();
        tch::no_grad(|| {
            reprojection_terms(batch, hz.k, wp, acc);
            multiscale_terms(batch, hz.k, wp, acc);
        });
    }
    // geometric consistency (plain f64) for the pose variants
    for (name, ms) in [
        (EXACT, &hz.exact),
        (INVERTED, &wrong.inverted),
        (SWAPPED, &wrong.swapped),
        (UNMIRRORED, &wrong.unmirrored),
        (WORLD_MIX, &wrong.world_mix),
    ] {
        geo_horizon(step, hz, ms, r.geo.entry(name).or_default());
    }
}

fn wrong_geometry_case(case: &Case) -> CaseResult {
    let mut r = CaseResult::default();
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let posenet = PoseNet::new(vs.root() / "pose");
    case.for_each_batch(|step| {
        for k in 0..step.batch.targets.len() {
            let hz = case.horizon(step, k);
            run_variants(step, &hz, &posenet, &mut r);
        }
    });
    print_case(case, &mut r);
    r
}

fn print_case(case: &Case, r: &mut CaseResult) {
    r.trans.sort_by(|a, b| a.total_cmp(b));
    r.rand_trans.sort_by(|a, b| a.total_cmp(b));
    let (tr, rt) = (&r.trans, &r.rand_trans);
    println!(
        "\n=== {} ===\n|t| of exact T_target->source: median {:.3} m (min {:.3}, max {:.3}); random PoseNet |t| median {:.4} (max {:.4})",
        case.title(),
        tr[tr.len() / 2], tr[0], tr[tr.len() - 1],
        rt[rt.len() / 2], rt[rt.len() - 1],
    );
    println!(
        "{:<42} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "variant",
        "L1w/L1i",
        "in-view",
        "pe_w",
        "pe_id",
        "minpe_w",
        "minpe_i",
        "warpwin",
        "photo",
        "sel0"
    );
    for name in VARIANTS {
        let a = &r.accs[name];
        println!(
            "{:<42} {:>7.3} {:>7.3} {:>7.4} {:>7.4} {:>7.4} {:>7.4} {:>6.1}% {:>7.4} {:>6.1}%",
            name,
            a.ratio(),
            a.ratio_in(),
            a.pe_warp / a.n,
            a.pe_id / a.n,
            a.min_warp / a.n_min,
            a.min_id / a.n_min,
            100.0 * a.warp_wins / a.n_min,
            a.photo / a.calls,
            100.0 * a.sel0 / a.calls,
        );
    }
    let e = &r.accs[EXACT];
    println!(
        "(photo with everything identity-selected = mean min identity pe {:.4}; smoothness of the exact disparity {:.4} (x1e-3 = {:.2e}); in-view fraction of the exact warp {:.1} %)",
        e.min_id / e.n_min,
        e.smooth / e.calls,
        1e-3 * e.smooth / e.calls,
        100.0 * e.n_in / e.n
    );
    for (name, g) in &r.geo {
        g.print(name);
    }
}

/// The exact geometry's ratio is below `max_ratio` and well below the wrong geometry's.
fn check(r: &CaseResult, aug: &Aug, max_ratio: f64) {
    let exact = &r.accs[EXACT];
    let g = r.geo[EXACT];
    let ratio = exact.ratio();
    assert!(
        ratio < max_ratio,
        "{}: exact depth + pose warp L1 is {ratio:.3} of the unwarped L1",
        aug.name
    );
    // the test tells a sign / frame mix-up
    for bad in [INVERTED, SWAPPED, WORLD_MIX, IDENTITY_POSE] {
        let rb = r.accs[bad].ratio();
        assert!(
            rb > ratio * 1.4,
            "{}: {bad} gives {rb:.3}, exact {ratio:.3}",
            aug.name
        );
    }
    let gi = r.geo[INVERTED];
    assert!(gi.consistent_share() < 0.75 * g.consistent_share());
    // and intrinsics that miss the crop offset (only distinguishable when samples are cropped);
    // a pose not mirrored with a flipped image is NOT distinguishable on this scene (straight
    // driving: no lateral translation or yaw for the mirror to change), so it is only printed
    if aug.crop_scale[0] < 1.0 && !aug.crop_resize {
        let ru = r.accs[UNCROPPED_K].ratio();
        assert!(
            ru > ratio * 1.3,
            "{}: uncropped K gives {ru:.3}, exact {ratio:.3}",
            aug.name
        );
    }
    // exact geometry beats the identity for most pixels (the automask keeps them)
    assert!(exact.warp_wins / exact.n_min > 0.5);
    assert!(exact.min_warp < exact.min_id);
}

/// Every case of the tree, each ratio checked against `max_ratio`.
fn wrong_geometry(spec: &'static TreeSpec, max_ratio: f64) {
    let tree = spec.generate();
    for case in tree.cases() {
        let r = wrong_geometry_case(&case);
        check(&r, case.aug, max_ratio);
    }
    tree.remove();
}

#[test]
fn exact_beats_wrong_geometry_64x192() {
    wrong_geometry(&RENDERED_64X192, 0.7);
}

/// The same scene rendered at 4× and resized to 64×192 by the reader (antialiased images, the
/// intrinsics through the pixel-centre rule): the exact warp matches much better.
#[test]
fn exact_beats_wrong_geometry_64x192_from_4x_render() {
    wrong_geometry(&FROM_4X_256X768, 0.55);
}

#[test]
fn exact_beats_wrong_geometry_192x704() {
    if full_requested() {
        wrong_geometry(&FULL_192X704, 0.7);
    }
}
