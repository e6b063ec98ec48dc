//! The real readers on tiny trees in the published layouts: shapes, encodings, depth at the
//! LiDAR pixels, targets, augmentation consistency, determinism, mixed resolution, collation,
//! and clear errors on malformed files.
mod data_fixtures;

use data_fixtures::*;
use pdcast::data::augment::flip_rows;
use pdcast::data::config::{
    ColorJitterConfig, DataConfig, DatasetConfig, DatasetKind, EntryFrame, CITYSCAPES_INTRINSICS,
};
use pdcast::data::labels::{LabelSet, IGNORE, VOID_PANOPTIC};
use pdcast::data::loader::{Dataset, Draw, Loader, LoaderState};
use pdcast::data::pipeline::{build_dataset, flip_targets, loader_options, open_reader, Role};
use pdcast::data::targets::{panoptic_targets, TargetParams};
use pdcast::data::{collate, Sample};
use std::path::Path;
use std::sync::Arc;

const DRAW: Draw = Draw {
    sample_seed: 11,
    batch_seed: 5,
};

fn k360_cfg(root: &Path) -> DataConfig {
    DataConfig {
        kind: DatasetKind::Kitti360,
        root: root.display().to_string(),
        resize: [H, W],
        size_multiple: 16,
        cache_dir: root.join("cache").display().to_string(),
        ..Default::default()
    }
}

fn no_jitter() -> ColorJitterConfig {
    ColorJitterConfig {
        brightness: 0.0,
        contrast: 0.0,
        saturation: 0.0,
        hue: 0.0,
    }
}

/// Crop window `c` of a row-major `H×W` map with `ch` interleaved channels.
fn window<T: Copy>(v: &[T], c: pdcast::data::augment::Crop, ch: usize) -> Vec<T> {
    (c.y0..c.y0 + c.h)
        .flat_map(|y| {
            v[(y * W + c.x0) * ch..(y * W + c.x0 + c.w) * ch]
                .iter()
                .copied()
        })
        .collect()
}

fn frame_image(s: &Sample, i: usize) -> &[u8] {
    let n = s.height * s.width * 3;
    &s.images[i * n..(i + 1) * n]
}

#[test]
fn kitti360_shapes_labels_and_depth_at_lidar_pixels() {
    let root = tmp_dir("k360_read");
    kitti360(&root);
    let cfg = k360_cfg(&root);
    let train = build_dataset(&cfg, Role::Train).unwrap();
    assert_eq!(train.len(), 2); // anchors t = 3, 4 (t+5 labelled in frames 0..9, t+6 on disk)
    let val = build_dataset(&cfg, Role::Val).unwrap();
    assert_eq!(val.len(), 3);
    let s = val.sample(0, DRAW).unwrap();
    assert_eq!(s.name, format!("kitti360/{SEQ}/0000000003"));
    assert_eq!((s.height, s.width), (H, W));
    assert_eq!(s.frame_offsets, (-3..=6).collect::<Vec<_>>());
    assert_eq!(s.input_frames, vec![0, 1, 2, 3]);
    assert_eq!(s.images.len(), 10 * H * W * 3);
    for (i, o) in s.frame_offsets.iter().enumerate() {
        let img = frame_image(&s, i);
        let px = [0, 1, 2].map(|c| img[c * H * W + 7 * W + 9]);
        assert_eq!(px, [36, 35, ((3 + o) * 20) as u8], "frame offset {o}");
    }
    assert_eq!(s.intrinsics, [FX, FX, CX, CY]);
    let poses = s.cam_to_world.as_ref().unwrap();
    assert_eq!(poses.len(), 10);
    assert_eq!(poses[4][11], 0.5 * 4.0); // frame 4 is 2 m along z
    for (k, t) in s.targets.iter().enumerate() {
        let f = 3 + [0, 1, 3, 5][k];
        assert_eq!(t.horizon, [0, 1, 3, 5][k]);
        assert_eq!(s.frame_offsets[t.frame], f - 3);
        assert_eq!(
            t.sources
                .iter()
                .map(|&i| s.frame_offsets[i])
                .collect::<Vec<_>>(),
            vec![f - 4, f - 2]
        );
        let p = t.panoptic.as_ref().unwrap();
        // codeps14: road 0, sky 8, car 11, person 9, unlabelled id 0 → ignore
        assert_eq!(
            (
                p.semantic[0],
                p.semantic[5 * W + 5],
                p.semantic[40 * W + 5],
                p.semantic[22 * W + car_cols(f).start]
            ),
            (IGNORE, 8, 0, 11)
        );
        let (cx, cy) = (car_cols(f).start as f64 + 5.0, 24.5);
        assert_eq!(p.center[24 * W + cx as usize], 1.0, "car centre, frame {f}");
        assert_eq!(p.center[32 * W + 51], 1.0, "person centre");
        let i = 21 * W + car_cols(f).start + 2;
        assert!((p.offset[i] as f64 - (cy - 21.0)).abs() < 1e-6);
        assert!((p.offset[H * W + i] as f64 - (cx - (car_cols(f).start + 2) as f64)).abs() < 1e-6);
        assert_eq!(p.semantic_weight[i], 3.0); // 110 px < 4096: small instance
        assert_eq!(p.panoptic[i], 11_001);
        assert_eq!(p.panoptic[40 * W + 42], 11_000); // crowd car
        assert_eq!(p.center_weight[40 * W + 42], 0.0);
        assert_eq!(p.panoptic[0], VOID_PANOPTIC);
        // exact depth at every LiDAR pixel; the closer of two points wins; > 80 m is dropped
        let mut want = std::collections::BTreeMap::new();
        for (u, v, z) in lidar_pixels(f).into_iter().filter(|p| p.2 < 80.0) {
            let e = want.entry((u, v)).or_insert(z);
            *e = f64::min(*e, z);
        }
        for ((u, v), z) in &want {
            assert!(
                (t.depth[v * W + u] as f64 - z).abs() < 1e-4,
                "pixel ({u}, {v}) frame {f}: {} vs {z}",
                t.depth[v * W + u]
            );
        }
        assert_eq!(t.depth.iter().filter(|d| **d > 0.0).count(), want.len());
    }
    // the second read comes from the depth cache and is identical
    assert!(
        std::fs::read_dir(root.join("cache/depth/kitti360"))
            .unwrap()
            .count()
            >= 4
    );
    assert_eq!(val.sample(0, DRAW).unwrap(), s);
}

#[test]
fn kitti360_resize_scales_intrinsics_and_keeps_every_lidar_point() {
    let root = tmp_dir("k360_resize");
    kitti360(&root);
    let cfg = DataConfig {
        resize: [H / 2, W / 2],
        size_multiple: 8,
        ..k360_cfg(&root)
    };
    let s = build_dataset(&cfg, Role::Val)
        .unwrap()
        .sample(0, DRAW)
        .unwrap();
    assert_eq!((s.height, s.width), (H / 2, W / 2));
    assert_eq!(
        s.intrinsics,
        [
            FX / 2.0,
            FX / 2.0,
            (CX + 0.5) / 2.0 - 0.5,
            (CY + 0.5) / 2.0 - 0.5
        ]
    );
    let t = &s.targets[0];
    for (u, v, z) in lidar_pixels(3)
        .into_iter()
        .filter(|p| p.2 < 80.0 && !(p.0 == 3 && p.1 == 18 && p.2 > 40.0))
    {
        // native pixel centre (u, v) lies in feed pixel (⌊(u+½)/2⌋, ⌊(v+½)/2⌋)
        let d = t.depth[(v / 2) * (W / 2) + u / 2] as f64;
        assert!((d - z).abs() < 1e-4, "({u}, {v})");
    }
    // small-instance area scales with the resize: 4096/4 = 1024 > car area
    assert_eq!(
        t.panoptic.as_ref().unwrap().semantic_weight[11 * (W / 2) + 5],
        3.0
    );
}

fn dvps_cfg(root: &Path, labels: LabelSet) -> DataConfig {
    DataConfig {
        kind: DatasetKind::CityscapesDvps,
        root: root.display().to_string(),
        val_split: String::new(),
        resize: [DH, DW],
        size_multiple: 16,
        horizons: vec![0, 1, 2],
        photometric_offsets: vec![-1],
        label_set: labels,
        ..Default::default()
    }
}

#[test]
fn cityscapes_dvps_panoptic_encoding_depth_and_intrinsics() {
    let root = tmp_dir("dvps_read");
    cityscapes_dvps(&root);
    let ds = build_dataset(&dvps_cfg(&root, LabelSet::Cityscapes19), Role::Val);
    assert!(ds
        .err()
        .unwrap()
        .to_string()
        .contains("no dataset has a validation split"));
    let mut cfg = dvps_cfg(&root, LabelSet::Cityscapes19);
    cfg.val_split = "train".into();
    let ds = build_dataset(&cfg, Role::Val).unwrap();
    assert_eq!(ds.len(), 2); // one anchor (t = frame 3) per 6-frame sequence
    let s = ds.sample(1, DRAW).unwrap();
    assert_eq!(s.name, format!("cityscapes-dvps/{}", dvps_stem(1, 3)));
    assert_eq!(s.frame_offsets, vec![-3, -2, -1, 0, 1, 2]);
    let k = CITYSCAPES_INTRINSICS;
    // the tree's own intrinsics: Cityscapes' scaled by the plain size ratio
    let sx = DW as f64 / 2048.0;
    assert_eq!(
        s.intrinsics,
        [
            k[0] * sx,
            k[1] * DH as f64 / 1024.0,
            k[2] * sx,
            k[3] * DH as f64 / 1024.0
        ]
    );
    for (j, t) in s.targets.iter().enumerate() {
        let f = 3 + j as i64;
        let p = t.panoptic.as_ref().unwrap();
        let x0 = 2 + 3 * f as usize;
        // instance number 0 (value 13000) is a real car, not "no instance"
        assert_eq!(p.semantic[12 * DW + x0], 13);
        assert_eq!(p.panoptic[12 * DW + x0], 13_001);
        assert_eq!(p.panoptic[22 * DW + 44], 13_002);
        // rows 10..20 → 14.5 → 14; columns x0..x0+8 → x0 + 3.5, rounded half to even
        let cx = (x0 as f64 + 3.5).round_ties_even() as usize;
        assert_eq!(p.center[14 * DW + cx], 1.0);
        assert_eq!(
            (p.semantic[DW], p.panoptic[DW], p.semantic_weight[DW]),
            (IGNORE, VOID_PANOPTIC, 0.0)
        );
        assert_eq!(p.panoptic[30 * DW + 2], 0);
        assert_eq!(t.depth[5 * DW + 7], (256.0 * 17.0 + 5.0) / 256.0);
        assert_eq!(t.depth[DW + 7], 0.0);
        // no 80 m cap (ViP-DeepLab `eval_dvpq.py` masks depth > 0 only)
        assert_eq!(t.depth[DH * DW - 1], 200.0);
    }
    let cd = build_dataset(
        &DataConfig {
            label_set: LabelSet::Codeps14,
            ..cfg
        },
        Role::Val,
    )
    .unwrap()
    .sample(0, DRAW)
    .unwrap();
    assert_eq!(
        cd.targets[0].panoptic.as_ref().unwrap().semantic[12 * DW + 11],
        11
    ); // car in codeps14
}

#[test]
fn kitti_raw_depth_follows_monodepth2() {
    let root = tmp_dir("kraw_read");
    kitti_raw(&root);
    let cfg = DataConfig {
        kind: DatasetKind::KittiRaw,
        root: root.display().to_string(),
        val_split: String::new(),
        resize: [KH, KW],
        size_multiple: 16,
        past_frames: 2,
        horizons: vec![0, 1],
        ..Default::default()
    };
    let ds = build_dataset(&cfg, Role::Train).unwrap();
    assert_eq!(ds.len(), 4);
    // entries as targets at the largest horizon: anchors 2..5 instead of 3..6
    let as_target = DataConfig {
        entry_frame: EntryFrame::Target,
        ..cfg.clone()
    };
    let names: Vec<String> = (0..4)
        .map(|i| {
            build_dataset(&as_target, Role::Train)
                .unwrap()
                .name(i)
                .unwrap()
        })
        .collect();
    assert_eq!(names[0], format!("kitti-raw/{DRIVE}/image_02/0000000002"));
    assert_eq!(names[3], format!("kitti-raw/{DRIVE}/image_02/0000000005"));
    let s = build_dataset(
        &DataConfig {
            val_split: "train".into(),
            ..cfg
        },
        Role::Val,
    )
    .unwrap()
    .sample(1, DRAW)
    .unwrap();
    assert_eq!(s.name, format!("kitti-raw/{DRIVE}/image_02/0000000004"));
    assert_eq!(s.intrinsics, [KFX, KFX, KCX, KCY]);
    for (j, t) in s.targets.iter().enumerate() {
        assert!(t.panoptic.is_none());
        let f = 4.0 + j as f64;
        let mut want = std::collections::BTreeMap::new();
        for p in kitti_raw_points(f as i64)
            .into_iter()
            .filter(|p| p[0] > 0.0)
        {
            let (xv, yv, zv) = (p[0] as f64, p[1] as f64, p[2] as f64);
            // camera = R·p + T; P_rect_02 · camera
            let (xc, yc, zc) = (-yv + 0.1, -zv - 0.2, xv + 0.3);
            let (px, py, pz) = (
                KFX * xc + KCX * zc + 4.5,
                KFX * yc + KCY * zc + 0.2,
                zc + 0.003,
            );
            let (u, v) = (
                (px / pz).round_ties_even() - 1.0,
                (py / pz).round_ties_even() - 1.0,
            );
            if u >= 0.0 && v >= 0.0 && (u as usize) < KW && (v as usize) < KH {
                let e = want.entry((u as usize, v as usize)).or_insert(xv);
                *e = e.min(xv); // depth = velodyne x, minimum per pixel
            }
        }
        assert!(!want.is_empty());
        for ((u, v), d) in &want {
            assert!((t.depth[v * KW + u] as f64 - d).abs() < 1e-5);
        }
        assert_eq!(t.depth.iter().filter(|d| **d > 0.0).count(), want.len());
    }
}

#[test]
fn flip_mirrors_images_labels_offsets_depth_and_intrinsics() {
    let root = tmp_dir("k360_flip");
    kitti360(&root);
    let base = DataConfig {
        val_split: "train".into(),
        flip_prob: 1.0,
        color_jitter: no_jitter(),
        ..k360_cfg(&root)
    };
    let flipped = build_dataset(&base, Role::Train)
        .unwrap()
        .sample(0, DRAW)
        .unwrap();
    let plain = build_dataset(&base, Role::Val)
        .unwrap()
        .sample(0, DRAW)
        .unwrap();
    assert!(flipped.flipped && !plain.flipped);
    assert_eq!(
        flipped.intrinsics[2],
        (W as f64 - 1.0) - plain.intrinsics[2]
    );
    for i in 0..plain.frame_offsets.len() {
        let mut img = frame_image(&plain, i).to_vec();
        flip_rows(&mut img, W, 1); // every row of the three planes
        assert_eq!(frame_image(&flipped, i), &img[..]);
    }
    let pose_p = plain.cam_to_world.as_ref().unwrap();
    let pose_f = flipped.cam_to_world.as_ref().unwrap();
    assert_eq!(pose_f[0][0], -pose_p[0][0]);
    let reader = open_reader(&base, &base.datasets()[0], "train", Role::Train).unwrap();
    let clip = reader.load(0).unwrap();
    let params = TargetParams {
        sigma: 8.0,
        small_area: 4096.0,
        small_weight: 3.0,
    };
    for (k, (tf, tp)) in flipped.targets.iter().zip(&plain.targets).enumerate() {
        let mut depth = tp.depth.clone();
        flip_rows(&mut depth, W, 1);
        assert_eq!(tf.depth, depth);
        // flipping the targets = the targets of the flipped labels (no half-pixel centre here)
        let (mut pt, ft) = (tp.panoptic.clone().unwrap(), tf.panoptic.as_ref().unwrap());
        flip_targets(&mut pt, W);
        assert_eq!(&pt, ft);
        let l = clip.labels[k].as_ref().unwrap();
        let (mut sem, mut ins) = (l.semantic.clone(), l.instance.clone());
        flip_rows(&mut sem, W, 1);
        flip_rows(&mut ins, W, 1);
        let recomputed = panoptic_targets(&sem, &ins, H, W, LabelSet::Codeps14, &params).unwrap();
        assert_eq!(&recomputed, ft);
        // flipped offsets still point at the flipped centre
        let f = 3 + tf.horizon;
        let cx = (W - 1) as f32 - (car_cols(f).start as f32 + 5.0);
        let i = 25 * W + (W - 1 - car_cols(f).start);
        assert!((ft.offset[H * W + i] + (W - 1 - car_cols(f).start) as f32 - cx).abs() < 1e-5);
        // and flipping twice is the identity
        flip_targets(&mut pt, W);
        assert_eq!(&pt, tp.panoptic.as_ref().unwrap());
    }
}

/// Crop + colour jitter on: one crop window cuts every frame, depth map and label map alike (the
/// intrinsics shifted by it, the targets those of the cropped labels), and one jitter draw
/// recolours every frame of the sequence, while the clean frames for the loss stay un-jittered.
#[test]
fn crop_and_jitter_are_consistent_over_a_sequence() {
    let root = tmp_dir("k360_cropjit");
    kitti360(&root);
    let base = DataConfig {
        val_split: "train".into(),
        crop_scale: [0.5, 0.75],
        flip_prob: 0.0,
        ..k360_cfg(&root)
    };
    let aug = build_dataset(&base, Role::Train).unwrap();
    let plain_ds = build_dataset(&base, Role::Val).unwrap();
    let reader = open_reader(&base, &base.datasets()[0], "train", Role::Train).unwrap();
    let params = TargetParams {
        sigma: 8.0,
        small_area: 4096.0,
        small_weight: 3.0,
    };
    let mut shifted = 0;
    for (i, seed) in [(0usize, 3u64), (1, 4), (0, 5), (1, 6)] {
        let draw = Draw {
            sample_seed: seed,
            batch_seed: seed,
        };
        let a = aug.sample(i, draw).unwrap();
        let p = plain_ds.sample(i, draw).unwrap();
        let c = a.crop;
        assert!(c.h < H && c.w < W && (c.h, c.w) == (a.height, a.width));
        shifted += usize::from(c.y0 > 0 || c.x0 > 0);
        let j = a.jitter.expect("jitter drawn");
        let clean = a.clean_images.as_ref().expect("clean frames kept");
        let crop_plane = |v: &[u8]| window(v, c, 1);
        let n = c.h * c.w;
        for f in 0..a.frame_offsets.len() {
            let full = frame_image(&p, f);
            let want: Vec<u8> = (0..3)
                .flat_map(|ch| crop_plane(&full[ch * H * W..(ch + 1) * H * W]))
                .collect();
            assert_eq!(&clean[f * 3 * n..(f + 1) * 3 * n], &want[..], "frame {f}");
            // the same draw on every frame: jittered = J(clean)
            let want_ref = &want;
            let mut hwc: Vec<u8> = (0..n)
                .flat_map(|q| (0..3).map(move |ch| want_ref[ch * n + q]))
                .collect();
            j.apply(&mut hwc);
            let chw: Vec<u8> = (0..3)
                .flat_map(|ch| hwc.iter().skip(ch).step_by(3).copied().collect::<Vec<_>>())
                .collect();
            assert_eq!(frame_image(&a, f), &chw[..], "frame {f} jitter");
            assert_ne!(frame_image(&a, f), &want[..], "frame {f} not jittered");
        }
        assert_eq!(a.intrinsics[2], p.intrinsics[2] - c.x0 as f64);
        assert_eq!(a.intrinsics[3], p.intrinsics[3] - c.y0 as f64);
        assert_eq!(a.intrinsics[..2], p.intrinsics[..2]);
        let clip = reader.load(i).unwrap();
        for (k, (ta, tp)) in a.targets.iter().zip(&p.targets).enumerate() {
            assert_eq!(ta.depth, window(&tp.depth, c, 1), "depth t+{}", ta.horizon);
            let l = clip.labels[k].as_ref().unwrap();
            let (sem, ins) = (window(&l.semantic, c, 1), window(&l.instance, c, 1));
            let got = ta.panoptic.as_ref().unwrap();
            let want = panoptic_targets(&sem, &ins, c.h, c.w, LabelSet::Codeps14, &params).unwrap();
            assert_eq!(got, &want, "targets t+{}", ta.horizon);
        }
    }
    assert!(
        shifted > 0,
        "every crop at the origin: the test would not see a shift"
    );
}

/// `crop_resize`: the crop window is resized back to the feed size (scale augmentation): every
/// sample has the feed size, images are the antialiased resize of the window, depth and labels
/// its nearest resize, the intrinsics the window's scaled, the targets those of the resized labels
/// with the small-instance area scaled by the zoom.
#[test]
fn crop_resize_zooms_images_labels_depth_and_intrinsics_alike() {
    use pdcast::data::augment::{resize_image, resize_nearest, scale_intrinsics};
    let root = tmp_dir("k360_zoom");
    kitti360(&root);
    let base = DataConfig {
        val_split: "train".into(),
        crop_scale: [0.5, 0.75],
        crop_resize: true,
        flip_prob: 0.0,
        color_jitter: no_jitter(),
        ..k360_cfg(&root)
    };
    let aug = build_dataset(&base, Role::Train).unwrap();
    let plain_ds = build_dataset(&base, Role::Val).unwrap();
    let reader = open_reader(&base, &base.datasets()[0], "train", Role::Train).unwrap();
    let mut zoomed = 0;
    for (i, seed) in [(0usize, 3u64), (1, 4), (0, 5)] {
        let draw = Draw {
            sample_seed: seed,
            batch_seed: seed,
        };
        let a = aug.sample(i, draw).unwrap();
        let p = plain_ds.sample(i, draw).unwrap();
        let c = a.crop;
        assert_eq!((a.height, a.width), (H, W), "zoomed back to the feed size");
        assert!(c.h < H && c.w < W);
        zoomed += 1;
        let win = (c.h, c.w);
        for f in 0..a.frame_offsets.len() {
            let full = frame_image(&p, f);
            // CHW -> HWC, window, antialiased resize, -> CHW
            let hwc: Vec<u8> = (0..H * W)
                .flat_map(|q| (0..3).map(move |ch| full[ch * H * W + q]))
                .collect();
            let z = resize_image(&window(&hwc, c, 3), win, 3, (H, W));
            let chw: Vec<u8> = (0..3)
                .flat_map(|ch| z.iter().skip(ch).step_by(3).copied().collect::<Vec<_>>())
                .collect();
            assert_eq!(frame_image(&a, f), &chw[..], "frame {f}");
        }
        let k = scale_intrinsics(
            [
                p.intrinsics[0],
                p.intrinsics[1],
                p.intrinsics[2] - c.x0 as f64,
                p.intrinsics[3] - c.y0 as f64,
            ],
            win,
            (H, W),
        );
        assert_eq!(a.intrinsics, k);
        assert!(
            a.intrinsics[0] > p.intrinsics[0],
            "zoom magnifies the focal length"
        );
        let clip = reader.load(i).unwrap();
        let params = TargetParams {
            sigma: 8.0,
            small_area: 4096.0 * (H * H / c.h) as f64 / H as f64 * (W * W / c.w) as f64 / W as f64,
            small_weight: 3.0,
        };
        for (k, (ta, tp)) in a.targets.iter().zip(&p.targets).enumerate() {
            let d = resize_nearest(&window(&tp.depth, c, 1), win, (H, W));
            assert_eq!(ta.depth, d, "depth t+{}", ta.horizon);
            let l = clip.labels[k].as_ref().unwrap();
            let sem = resize_nearest(&window(&l.semantic, c, 1), win, (H, W));
            let ins = resize_nearest(&window(&l.instance, c, 1), win, (H, W));
            let want = panoptic_targets(&sem, &ins, H, W, LabelSet::Codeps14, &params).unwrap();
            assert_eq!(
                ta.panoptic.as_ref().unwrap(),
                &want,
                "targets t+{}",
                ta.horizon
            );
        }
    }
    assert!(zoomed > 0);
}

#[test]
fn draws_are_deterministic_and_crops_shared_by_a_batch() {
    let root = tmp_dir("k360_det");
    kitti360(&root);
    let cfg = DataConfig {
        val_split: "train".into(),
        crop_scale: [0.5, 1.0],
        batch_size: 2,
        ..k360_cfg(&root)
    };
    let ds = Arc::new(build_dataset(&cfg, Role::Train).unwrap());
    let a = ds.sample(1, DRAW).unwrap();
    assert_eq!(a, ds.sample(1, DRAW).unwrap());
    let other = ds
        .sample(
            1,
            Draw {
                sample_seed: 12,
                batch_seed: 5,
            },
        )
        .unwrap();
    assert_eq!((other.height, other.width), (a.height, a.width)); // batch seed fixes the size
    assert!(other != a);
    let mut sizes = std::collections::BTreeSet::new();
    for bs in 0..20 {
        let s = ds
            .sample(
                0,
                Draw {
                    sample_seed: 1,
                    batch_seed: bs,
                },
            )
            .unwrap();
        assert!(
            s.height.is_multiple_of(16)
                && s.width.is_multiple_of(16)
                && s.height <= H
                && s.width <= W
                && s.height >= 16
        );
        let t = s.targets[0].panoptic.as_ref().unwrap();
        assert_eq!(t.center.len(), s.height * s.width);
        sizes.insert((s.height, s.width));
    }
    assert!(sizes.len() > 1, "multi-scale crops: {sizes:?}");
    let run = |workers| -> Vec<Vec<Sample>> {
        let mut o = loader_options(&cfg, Role::Train, 9);
        o.workers = workers;
        Loader::new(ds.clone(), o)
            .epoch(LoaderState::default())
            .map(|b| b.unwrap())
            .collect()
    };
    let (one, three) = (run(1), run(3));
    assert_eq!(one, three);
    for b in &one {
        assert!(b
            .iter()
            .all(|s| (s.height, s.width) == (b[0].height, b[0].width)));
    }
}

#[test]
fn mixed_resolution_groups_and_collate_shapes() {
    let (k, d) = (tmp_dir("mixed_k360"), tmp_dir("mixed_dvps"));
    kitti360(&k);
    cityscapes_dvps(&d);
    let dvps = DatasetConfig {
        kind: DatasetKind::CityscapesDvps,
        root: d.display().to_string(),
        val_split: String::new(),
        resize: [DH, DW],
        horizons: vec![0, 1, 2],
        photometric_offsets: vec![-1],
        ..Default::default()
    };
    let cfg = DataConfig {
        mixed: vec![dvps],
        batch_size: 2,
        val_split: String::new(),
        ..k360_cfg(&k)
    };
    let ds = Arc::new(build_dataset(&cfg, Role::Train).unwrap());
    assert_eq!(ds.len(), 4);
    assert_eq!(
        (0..4).map(|i| ds.group(i)).collect::<Vec<_>>(),
        vec![0, 0, 1, 1]
    );
    let batches: Vec<Vec<Sample>> = Loader::new(ds.clone(), loader_options(&cfg, Role::Train, 3))
        .epoch(LoaderState::default())
        .map(|b| b.unwrap())
        .collect();
    assert_eq!(batches.len(), 2);
    for b in &batches {
        let batch = collate(b, tch::Device::Cpu).unwrap();
        let (h, w) = (b[0].height as i64, b[0].width as i64);
        let f = b[0].frame_offsets.len() as i64;
        assert_eq!(batch.dataset, b[0].dataset);
        assert_eq!(batch.frames.size(), vec![2, f, 3, h, w]);
        assert_eq!(batch.images.size(), vec![2, 4, 3, h, w]);
        assert_eq!(batch.k.size(), vec![2, 4, 4]);
        let eye = batch.k.matmul(&batch.inv_k)
            - tch::Tensor::eye(4, (tch::Kind::Float, tch::Device::Cpu));
        assert!(eye.abs().max().double_value(&[]) < 1e-5);
        // images are the past frames of `frames`, scaled to [0, 1]
        let last = batch.images.select(1, 3);
        assert!(last.equal(&batch.frames.select(1, batch.input_frames[3])));
        let v = (batch
            .frames
            .get(0)
            .get(0)
            .get(0)
            .get(7)
            .get(9)
            .double_value(&[])
            * 255.0)
            .round() as u8;
        assert_eq!(v, frame_image(&b[0], 0)[7 * w as usize + 9]);
        assert_eq!(batch.targets.len(), b[0].targets.len());
        for (k, t) in batch.targets.iter().enumerate() {
            let p = t.panoptic.as_ref().unwrap();
            assert_eq!(p.semantic.size(), vec![2, h, w]);
            assert_eq!(p.semantic.kind(), tch::Kind::Int64);
            assert_eq!(p.center.size(), vec![2, 1, h, w]);
            assert_eq!(p.offset.size(), vec![2, 2, h, w]);
            assert_eq!(t.depth.size(), vec![2, 1, h, w]);
            assert_eq!(
                batch.source_images(k).size(),
                vec![2, t.sources.len() as i64, 3, h, w]
            );
            let sem0 = b[0].targets[k].panoptic.as_ref().unwrap().semantic[0] as i64;
            assert_eq!(p.semantic.get(0).get(0).get(0).int64_value(&[]), sem0);
        }
        assert_eq!(batch.cam_to_world.is_some(), b[0].dataset == 0);
    }
    let sizes: std::collections::BTreeSet<_> =
        batches.iter().map(|b| (b[0].height, b[0].width)).collect();
    assert_eq!(sizes.len(), 2);
    let mixed = vec![batches[0][0].clone(), batches[1][0].clone()];
    assert!(collate(&mixed, tch::Device::Cpu)
        .unwrap_err()
        .to_string()
        .contains("does not stack"));
}

#[test]
fn malformed_files_give_errors_that_name_them() {
    let root = tmp_dir("k360_bad");
    kitti360(&root);
    let cfg = k360_cfg(&root);
    let ds = build_dataset(&cfg, Role::Val).unwrap();
    // truncated image
    let img = kitti360_image_path(&root, 2);
    let bytes = std::fs::read(&img).unwrap();
    std::fs::write(&img, &bytes[..bytes.len() / 3]).unwrap();
    let e = format!("{:#}", ds.sample(0, DRAW).unwrap_err());
    assert!(
        e.contains("0000000002.png") && e.contains("truncated"),
        "{e}"
    );
    // truncated LiDAR scan (the cache notices the changed file)
    std::fs::write(&img, &bytes).unwrap();
    let scan = kitti360_scan_path(&root, 3);
    let b = std::fs::read(&scan).unwrap();
    std::fs::write(&scan, &b[..b.len() - 5]).unwrap();
    let e = format!("{:#}", ds.sample(0, DRAW).unwrap_err());
    assert!(
        e.contains("0000000003.bin") && e.contains("truncated"),
        "{e}"
    );
    std::fs::write(&scan, &b).unwrap();
    // wrong bit depth of an instance PNG
    let inst = kitti360_instance_path(&root, 4);
    save_gray8(&inst, W, H, |_, _| 7);
    let e = format!("{:#}", ds.sample(0, DRAW).unwrap_err());
    assert!(
        e.contains("instance/0000000004.png") && e.contains("16-bit"),
        "{e}"
    );
    // garbled calibration
    write(
        &root.join("calibration/perspective.txt"),
        "P_rect_00: 1 2 three\nR_rect_00: 1 0 0 0 1 0 0 0 1\n",
    );
    let e = format!("{:#}", build_dataset(&cfg, Role::Val).err().unwrap());
    assert!(
        e.contains("perspective.txt") && e.contains("P_rect_00"),
        "{e}"
    );
    // a missing frame drops the anchors that need it, and says why when none is left
    kitti360(&root);
    std::fs::remove_file(kitti360_image_path(&root, 11)).unwrap();
    let ds = build_dataset(&cfg, Role::Val).unwrap();
    let (_, n, stats) = ds.summary()[0];
    assert_eq!((ds.len(), n), (2, 2)); // t = 5 needed frame 11
    assert_eq!((stats.candidates, stats.missing_frames), (12, 10));
    std::fs::remove_file(kitti360_image_path(&root, 6)).unwrap();
    let e = format!("{:#}", build_dataset(&cfg, Role::Val).err().unwrap());
    assert!(
        e.contains("no usable sample") && e.contains("lack a past/target/source frame"),
        "{e}"
    );
}

#[test]
fn collate_on_cuda_equals_cpu() {
    if !tch::Cuda::is_available() {
        eprintln!("no CUDA device: skipped");
        return;
    }
    let root = tmp_dir("k360_cuda");
    kitti360(&root);
    let ds = build_dataset(&k360_cfg(&root), Role::Val).unwrap();
    let samples: Vec<Sample> = (0..2).map(|i| ds.sample(i, DRAW).unwrap()).collect();
    let (cpu, gpu) = (
        collate(&samples, tch::Device::Cpu).unwrap(),
        collate(&samples, tch::Device::Cuda(0)).unwrap(),
    );
    assert!(gpu.frames.device().is_cuda() && gpu.targets[0].depth.device().is_cuda());
    assert!(gpu.frames.to_device(tch::Device::Cpu).equal(&cpu.frames));
    assert!(gpu.images.to_device(tch::Device::Cpu).equal(&cpu.images));
    assert!(gpu
        .source_images(1)
        .to_device(tch::Device::Cpu)
        .equal(&cpu.source_images(1)));
    let (pg, pc) = (
        gpu.targets[2].panoptic.as_ref().unwrap(),
        cpu.targets[2].panoptic.as_ref().unwrap(),
    );
    assert!(pg.offset.to_device(tch::Device::Cpu).equal(&pc.offset));
    assert!(pg.semantic.to_device(tch::Device::Cpu).equal(&pc.semantic));
    assert!(gpu.inv_k.to_device(tch::Device::Cpu).equal(&cpu.inv_k));
}
