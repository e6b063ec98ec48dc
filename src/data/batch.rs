//! Collation of [`Sample`]s into a [`Batch`] of tensors (on the consumer thread only).
//!
//! # Shapes
//! B batch, F distinct frames of a sample, T past frames, H×W the (cropped) feed size.
//! - `frames` [B, F, 3, H, W] f32 in [0, 1] (not ImageNet-normalised), after colour jitter;
//!   `clean_frames` the same before jitter (when jitter was on); `images` [B, T, 3, H, W]
//!   = the past frames t−T+1..t of `frames`, oldest first;
//! - per horizon: `depth` [B, 1, H, W] metres (0 = none); `semantic` [B, H, W] i64 (255 ignore),
//!   `semantic_weights` [B, H, W], `center` / `center_weights` / `offset_weights` [B, 1, H, W],
//!   `offset` [B, 2, H, W] = (dy, dx) in pixels, `panoptic` [B, H, W] i64 (class·1000 + id);
//! - `intrinsics` [B, 4] = (fx, fy, cx, cy); `k`, `inv_k` [B, 4, 4] (Monodepth2 layout);
//!   `cam_to_world` [B, F, 4, 4] when every sample has poses.
use anyhow::{bail, Result};
use tch::{Device, Kind, Tensor};

use super::sample::Sample;

/// Panoptic-DeepLab targets of one horizon.
#[derive(Debug)]
pub struct PanopticBatch {
    pub semantic: Tensor,
    pub semantic_weights: Tensor,
    pub center: Tensor,
    pub center_weights: Tensor,
    pub offset: Tensor,
    pub offset_weights: Tensor,
    pub panoptic: Tensor,
}

/// Targets of one horizon Δ.
#[derive(Debug)]
pub struct TargetBatch {
    pub horizon: i64,
    /// index along `Batch::frames` dim 1 of the target frame t+Δ
    pub frame: i64,
    /// indices along `Batch::frames` dim 1 of the photometric sources t+Δ+o
    pub sources: Vec<i64>,
    pub depth: Tensor,
    /// None for datasets without panoptic labels
    pub panoptic: Option<PanopticBatch>,
    /// per sample: the target frame's name (`TargetSample::name`)
    pub names: Vec<String>,
    /// per sample: the GT at native size, when the dataset was built to deliver it
    pub native: Option<Vec<NativeBatchGt>>,
}

/// One sample's GT at its native image size, shaped as a batch of one (native sizes may differ
/// between samples, so they are not stacked).
#[derive(Debug)]
pub struct NativeBatchGt {
    /// `[1, H, W]` i64 panoptic ids; None without panoptic labels
    pub panoptic: Option<Tensor>,
    /// `[1, 1, H, W]` metres, 0 = none
    pub depth: Tensor,
}

impl NativeBatchGt {
    fn new(t: &super::sample::NativeTarget, device: Device) -> Self {
        let (h, w) = (t.height as i64, t.width as i64);
        NativeBatchGt {
            panoptic: t.panoptic.as_ref().map(|p| {
                Tensor::from_slice(p)
                    .view([1, h, w])
                    .to_kind(Kind::Int64)
                    .to_device(device)
            }),
            depth: Tensor::from_slice(&t.depth)
                .view([1, 1, h, w])
                .to_device(device),
        }
    }
}

/// One training / evaluation batch.
#[derive(Debug)]
pub struct Batch {
    /// dataset index (batch group) in `DataConfig::datasets()`
    pub dataset: usize,
    pub names: Vec<String>,
    /// offsets relative to t of the frames along `frames` dim 1
    pub frame_offsets: Vec<i64>,
    pub frames: Tensor,
    /// `frames` before colour jitter; None when no sample was jittered
    pub clean_frames: Option<Tensor>,
    /// indices along `frames` dim 1 of the past frames
    pub input_frames: Vec<i64>,
    pub images: Tensor,
    pub targets: Vec<TargetBatch>,
    pub intrinsics: Tensor,
    pub k: Tensor,
    pub inv_k: Tensor,
    pub cam_to_world: Option<Tensor>,
    pub flipped: Vec<bool>,
}

impl Batch {
    pub fn size(&self) -> usize {
        self.names.len()
    }

    /// Horizons Δ in target order.
    pub fn horizons(&self) -> Vec<i64> {
        self.targets.iter().map(|t| t.horizon).collect()
    }

    /// The frames the photometric loss and the pictures use: un-jittered when jitter was on.
    pub fn clean(&self) -> &Tensor {
        self.clean_frames.as_ref().unwrap_or(&self.frames)
    }

    /// [B, 3, H, W] un-jittered image of the target frame of horizon index `k`.
    pub fn target_image(&self, k: usize) -> Tensor {
        self.clean().select(1, self.targets[k].frame)
    }

    /// Writes the batch's tensors and frame structure to one safetensors file (metadata `batch`:
    /// frame offsets, input frames, and per target its horizon, frame, sources and whether it has
    /// panoptic targets), the input of `tools/reference/pdcast.py parity|bench`.
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        let mut t: Vec<(String, Tensor)> = vec![
            ("frames".into(), self.frames.shallow_clone()),
            ("images".into(), self.images.shallow_clone()),
            ("k".into(), self.k.shallow_clone()),
            ("inv_k".into(), self.inv_k.shallow_clone()),
        ];
        if let Some(c) = &self.clean_frames {
            t.push(("clean_frames".into(), c.shallow_clone()));
        }
        let mut targets = vec![];
        for (j, tg) in self.targets.iter().enumerate() {
            t.push((format!("target{j}.depth"), tg.depth.shallow_clone()));
            if let Some(p) = &tg.panoptic {
                for (n, x) in [
                    ("semantic", &p.semantic),
                    ("semantic_weights", &p.semantic_weights),
                    ("center", &p.center),
                    ("center_weights", &p.center_weights),
                    ("offset", &p.offset),
                    ("offset_weights", &p.offset_weights),
                ] {
                    t.push((format!("target{j}.{n}"), x.shallow_clone()));
                }
            }
            targets.push(serde_json::json!({"horizon": tg.horizon, "frame": tg.frame,
                "sources": tg.sources, "panoptic": tg.panoptic.is_some()}));
        }
        let meta = serde_json::json!({"frame_offsets": self.frame_offsets,
            "input_frames": self.input_frames, "targets": targets});
        let meta = std::collections::HashMap::from([("batch".to_string(), meta.to_string())]);
        crate::tensor_io::write(path, &t, meta)
    }

    /// [B, S, 3, H, W] un-jittered photometric source images of horizon index `k`.
    pub fn source_images(&self, k: usize) -> Tensor {
        let idx = Tensor::from_slice(&self.targets[k].sources).to_device(self.frames.device());
        self.clean().index_select(1, &idx)
    }
}

fn stack_f32(parts: Vec<&[f32]>, shape: &[i64]) -> Tensor {
    Tensor::from_slice(&parts.concat()).view(shape)
}

/// Stack samples of one group into tensors on `device`. All samples must share size and frame
/// structure (true within a loader batch); an error names the offending sample.
pub fn collate(samples: &[Sample], device: Device) -> Result<Batch> {
    let Some(s0) = samples.first() else {
        bail!("collate: empty batch")
    };
    let (b, f, h, w) = (
        samples.len() as i64,
        s0.frame_offsets.len() as i64,
        s0.height as i64,
        s0.width as i64,
    );
    for s in samples {
        let same = s.height == s0.height
            && s.width == s0.width
            && s.frame_offsets == s0.frame_offsets
            && s.input_frames == s0.input_frames
            && s.targets.len() == s0.targets.len()
            && s.targets.iter().zip(&s0.targets).all(|(a, c)| {
                a.horizon == c.horizon && a.panoptic.is_some() == c.panoptic.is_some()
            });
        if !same {
            bail!(
                "collate: sample {} ({}x{}) does not stack with {} ({}x{})",
                s.name,
                s.width,
                s.height,
                s0.name,
                s0.width,
                s0.height
            );
        }
        let clean_len = s.clean_images.as_ref().map_or(s.images.len(), Vec::len);
        if s.images.len() != (f * h * w * 3) as usize || clean_len != s.images.len() {
            bail!(
                "collate: sample {} has {} image bytes, expected {}",
                s.name,
                s.images.len(),
                f * h * w * 3
            );
        }
    }
    let hw = [b, 1, h, w];
    // u8 goes to the device as is (4× less traffic), then to f32 there
    let to_frames = |raw: Vec<&[u8]>| {
        let mut t = Tensor::from_slice(&raw.concat())
            .view([b, f, 3, h, w])
            .to_device(device)
            .to_kind(Kind::Float);
        let _ = t.g_div_scalar_(255.0);
        t
    };
    let frames = to_frames(samples.iter().map(|s| s.images.as_slice()).collect());
    // a sample that was not jittered is its own clean copy
    let clean_frames = samples.iter().any(|s| s.clean_images.is_some()).then(|| {
        to_frames(
            samples
                .iter()
                .map(|s| s.clean_images.as_deref().unwrap_or(&s.images))
                .collect(),
        )
    });
    let input_frames: Vec<i64> = s0.input_frames.iter().map(|&i| i as i64).collect();
    // the past frames are usually consecutive in `frames`: narrow, then one contiguous copy
    let first = input_frames.first().copied().unwrap_or(0);
    let consecutive = input_frames
        .iter()
        .enumerate()
        .all(|(j, &i)| i == first + j as i64);
    let images = if consecutive {
        frames
            .narrow(1, first, input_frames.len() as i64)
            .contiguous()
    } else {
        frames.index_select(1, &Tensor::from_slice(&input_frames).to_device(device))
    };
    let mut targets = Vec::with_capacity(s0.targets.len());
    for (k, t0) in s0.targets.iter().enumerate() {
        let depth = stack_f32(
            samples
                .iter()
                .map(|s| s.targets[k].depth.as_slice())
                .collect(),
            &hw,
        )
        .to_device(device);
        let panoptic = match &t0.panoptic {
            None => None,
            Some(_) => {
                let p: Vec<_> = samples
                    .iter()
                    .filter_map(|s| s.targets[k].panoptic.as_ref())
                    .collect();
                let f32s = |g: fn(&super::targets::PanopticTargets) -> &Vec<f32>, shape: &[i64]| {
                    stack_f32(p.iter().map(|t| g(t).as_slice()).collect(), shape).to_device(device)
                };
                let sem: Vec<u8> = p.iter().flat_map(|t| t.semantic.iter().copied()).collect();
                let pan: Vec<i32> = p.iter().flat_map(|t| t.panoptic.iter().copied()).collect();
                Some(PanopticBatch {
                    semantic: Tensor::from_slice(&sem)
                        .view([b, h, w])
                        .to_device(device)
                        .to_kind(Kind::Int64),
                    semantic_weights: f32s(|t| &t.semantic_weight, &[b, h, w]),
                    center: f32s(|t| &t.center, &hw),
                    center_weights: f32s(|t| &t.center_weight, &hw),
                    offset: f32s(|t| &t.offset, &[b, 2, h, w]),
                    offset_weights: f32s(|t| &t.offset_weight, &hw),
                    panoptic: Tensor::from_slice(&pan)
                        .view([b, h, w])
                        .to_device(device)
                        .to_kind(Kind::Int64),
                })
            }
        };
        let native = samples
            .iter()
            .map(|s| {
                s.targets[k]
                    .native
                    .as_ref()
                    .map(|t| NativeBatchGt::new(t, device))
            })
            .collect::<Option<Vec<_>>>();
        targets.push(TargetBatch {
            horizon: t0.horizon,
            frame: t0.frame as i64,
            sources: t0.sources.iter().map(|&i| i as i64).collect(),
            depth,
            panoptic,
            names: samples.iter().map(|s| s.targets[k].name.clone()).collect(),
            native,
        });
    }
    let mut kv = Vec::with_capacity(samples.len() * 4);
    let (mut km, mut kinv) = (
        Vec::with_capacity(samples.len() * 16),
        Vec::with_capacity(samples.len() * 16),
    );
    for s in samples {
        let [fx, fy, cx, cy] = s.intrinsics.map(|v| v as f32);
        kv.extend([fx, fy, cx, cy]);
        km.extend([
            fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ]);
        kinv.extend([
            1.0 / fx,
            0.0,
            -cx / fx,
            0.0,
            0.0,
            1.0 / fy,
            -cy / fy,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
        ]);
    }
    let cam_to_world = if samples.iter().all(|s| {
        s.cam_to_world
            .as_ref()
            .is_some_and(|c| c.len() == f as usize)
    }) {
        let v: Vec<f32> = samples
            .iter()
            .flat_map(|s| s.cam_to_world.iter().flatten().flatten().map(|&x| x as f32))
            .collect();
        Some(Tensor::from_slice(&v).view([b, f, 4, 4]).to_device(device))
    } else {
        None
    };
    Ok(Batch {
        dataset: s0.dataset,
        names: samples.iter().map(|s| s.name.clone()).collect(),
        frame_offsets: s0.frame_offsets.clone(),
        frames,
        clean_frames,
        input_frames,
        images,
        targets,
        intrinsics: Tensor::from_slice(&kv).view([b, 4]).to_device(device),
        k: Tensor::from_slice(&km).view([b, 4, 4]).to_device(device),
        inv_k: Tensor::from_slice(&kinv).view([b, 4, 4]).to_device(device),
        cam_to_world,
        flipped: samples.iter().map(|s| s.flipped).collect(),
    })
}
