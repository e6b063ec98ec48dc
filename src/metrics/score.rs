//! The model-free scorer of `pdcast score` (docs/formats.md, "`pdcast score` folders"): GT and
//! prediction PNG folders laid out as `DIR/t+Δ/<stem>_panoptic.png` (16-bit, class·1000+instance,
//! void 32000) and `DIR/t+Δ/<stem>_depth.png` (16-bit, metres·256, 0 = none). Every horizon folder
//! in GT is scored; a missing prediction, a size mismatch or a PNG that is not 16-bit grey is an
//! error naming the file. Frames are decoded and measured on a thread pool; the statistics are
//! accumulated in file order, so the numbers do not depend on the number of threads.
use super::forecast::{batch_stats, BatchStats, ForecastMetrics, ForecastReport, MetricsConfig};
use crate::data::io::{read_gray16, Plane};
use anyhow::{bail, ensure, Context, Result};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

/// Panoptic PNG suffix.
pub const PANOPTIC_SUFFIX: &str = "_panoptic.png";
/// Depth PNG suffix.
pub const DEPTH_SUFFIX: &str = "_depth.png";

/// Settings of [`score_dirs`].
#[derive(Debug, Clone)]
pub struct ScoreOptions {
    pub metrics: MetricsConfig,
    /// decoding threads; 0 = available parallelism
    pub threads: usize,
}

/// Horizon folders `t+Δ` of `dir`, ascending Δ; at least one.
pub fn horizon_dirs(dir: &Path) -> Result<Vec<(i64, PathBuf)>> {
    let out = list_horizon_dirs(dir)?;
    ensure!(
        !out.is_empty(),
        "{}: no horizon folder `t+Δ` (docs/formats.md layout GT/t+Δ/<stem>_panoptic.png)",
        dir.display()
    );
    Ok(out)
}

/// Horizon folders `t+Δ` of `dir`, ascending Δ, maybe none; two folders of one Δ (`t+3`,
/// `t+03`) are an error.
pub fn list_horizon_dirs(dir: &Path) -> Result<Vec<(i64, PathBuf)>> {
    let rd =
        std::fs::read_dir(dir).with_context(|| format!("{}: cannot list folder", dir.display()))?;
    let mut out = Vec::new();
    for e in rd {
        let e = e.with_context(|| format!("{}: cannot list folder", dir.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(h) = name.strip_prefix("t+").and_then(|s| s.parse::<i64>().ok()) {
            if e.path().is_dir() {
                out.push((h, e.path()));
            }
        }
    }
    out.sort();
    for w in out.windows(2) {
        ensure!(
            w[0].0 != w[1].0,
            "{} and {}: two folders for the same horizon t+{}",
            w[0].1.display(),
            w[1].1.display(),
            w[0].0
        );
    }
    Ok(out)
}

/// Stems `<stem>` with a `<stem>_panoptic.png` or `<stem>_depth.png` in `dir`, sorted.
pub fn stems(dir: &Path) -> Result<Vec<String>> {
    let rd =
        std::fs::read_dir(dir).with_context(|| format!("{}: cannot list folder", dir.display()))?;
    let mut set = BTreeSet::new();
    for e in rd {
        let e = e.with_context(|| format!("{}: cannot list folder", dir.display()))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(s) = name
            .strip_suffix(PANOPTIC_SUFFIX)
            .or_else(|| name.strip_suffix(DEPTH_SUFFIX))
        {
            set.insert(s.to_string());
        }
    }
    Ok(set.into_iter().collect())
}

/// One decoded frame: GT and prediction, panoptic and depth.
struct Frame {
    h: usize,
    w: usize,
    gt_pan: Vec<u16>,
    gt_depth: Vec<u16>,
    pred_pan: Vec<u16>,
    pred_depth: Vec<u16>,
}

fn need(path: &Path, what: &str) -> Result<()> {
    if !path.is_file() {
        bail!("{}: missing {what}", path.display());
    }
    Ok(())
}

fn same_size(a: &Plane<u16>, pa: &Path, b: &Plane<u16>, pb: &Path) -> Result<()> {
    if (a.height, a.width) != (b.height, b.width) {
        bail!(
            "{}: size {}x{} differs from {} ({}x{})",
            pa.display(),
            a.width,
            a.height,
            pb.display(),
            b.width,
            b.height
        );
    }
    Ok(())
}

fn load_frame(gt_dir: &Path, pred_dir: &Path, stem: &str) -> Result<Frame> {
    let [gp, gd, pp, pd] = [
        (gt_dir, PANOPTIC_SUFFIX),
        (gt_dir, DEPTH_SUFFIX),
        (pred_dir, PANOPTIC_SUFFIX),
        (pred_dir, DEPTH_SUFFIX),
    ]
    .map(|(d, s)| d.join(format!("{stem}{s}")));
    need(&gp, "GT panoptic PNG")?;
    need(&gd, "GT depth PNG")?;
    need(&pp, "prediction")?;
    need(&pd, "prediction")?;
    let (a, b, c, d) = (
        read_gray16(&gp)?,
        read_gray16(&gd)?,
        read_gray16(&pp)?,
        read_gray16(&pd)?,
    );
    same_size(&b, &gd, &a, &gp)?;
    same_size(&c, &pp, &a, &gp)?;
    same_size(&d, &pd, &b, &gd)?;
    Ok(Frame {
        h: a.height,
        w: a.width,
        gt_pan: a.data,
        gt_depth: b.data,
        pred_pan: c.data,
        pred_depth: d.data,
    })
}

/// `[1, H, W]` i64 panoptic maps and `[1, 1, H, W]` f64 depths (metres) of a frame.
fn tensors(f: &Frame) -> (Tensor, Tensor, Tensor, Tensor) {
    let (h, w) = (f.h as i64, f.w as i64);
    let t = |v: &[u16]| Tensor::from_slice(&v.iter().map(|&p| p as i32).collect::<Vec<i32>>());
    let pan = |v: &[u16]| t(v).to_kind(Kind::Int64).view([1, h, w]);
    let dep = |v: &[u16]| (t(v).to_kind(Kind::Double) / 256.0).view([1, 1, h, w]);
    (
        pan(&f.gt_pan),
        pan(&f.pred_pan),
        dep(&f.gt_depth),
        dep(&f.pred_depth),
    )
}

/// Decode and measure one frame (any thread).
fn frame_stats(
    gt_dir: &Path,
    pred_dir: &Path,
    stem: &str,
    cfg: &MetricsConfig,
) -> Result<BatchStats> {
    let f = load_frame(gt_dir, pred_dir, stem)?;
    let (gp, pp, gd, pd) = tensors(&f);
    batch_stats(cfg, Some(&gp), &pp, &gd, &pd)
        .with_context(|| format!("scoring {}", gt_dir.join(stem).display()))
}

/// Statistics of `jobs` computed on `threads` threads, in job order.
fn stats_chunk(
    jobs: &[(PathBuf, PathBuf, String)],
    threads: usize,
    cfg: &MetricsConfig,
) -> Vec<Result<BatchStats>> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Result<BatchStats>>>> =
        jobs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.min(jobs.len()).max(1) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((g, p, stem)) = jobs.get(i) else {
                    break;
                };
                let r = crate::util::catch_panic(&format!("{}/{stem}", g.display()), || {
                    frame_stats(g, p, stem, cfg)
                });
                if let Ok(mut slot) = slots[i].lock() {
                    *slot = Some(r);
                }
            });
        }
    });
    slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .ok()
                .flatten()
                .unwrap_or_else(|| Err(anyhow::anyhow!("scoring thread failed")))
        })
        .collect()
}

/// Score the prediction folder `pred` against `gt` (see the module doc). Frames are decoded and
/// measured on `opts.threads` threads (libtorch intra-op threads are set to 1 meanwhile) and
/// accumulated in file order.
pub fn score_dirs(gt: &Path, pred: &Path, opts: &ScoreOptions) -> Result<ForecastReport> {
    ensure!(
        pred.is_dir(),
        "{}: prediction folder not found",
        pred.display()
    );
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism().map_or(2, |n| n.get())
    } else {
        opts.threads
    };
    let torch_threads = tch::get_num_threads();
    if threads > 1 {
        tch::set_num_threads(1);
    }
    let res = score_all(gt, pred, opts, threads);
    tch::set_num_threads(torch_threads);
    res
}

fn score_all(
    gt: &Path,
    pred: &Path,
    opts: &ScoreOptions,
    threads: usize,
) -> Result<ForecastReport> {
    let mut metrics = ForecastMetrics::new(opts.metrics.clone());
    // both sides listed first: two folders of one horizon are an error on either side
    let gt_dirs = horizon_dirs(gt)?;
    let pred_dirs: std::collections::BTreeMap<i64, PathBuf> = match pred.is_dir() {
        true => list_horizon_dirs(pred)?.into_iter().collect(),
        false => Default::default(),
    };
    for (h, gdir) in gt_dirs {
        // the prediction folder of the same horizon (`t+3` scores against GT `t+03`)
        let pdir = pred_dirs
            .get(&h)
            .cloned()
            .unwrap_or_else(|| pred.join(gdir.file_name().unwrap_or_default()));
        ensure!(
            pdir.is_dir(),
            "{}: missing prediction folder for GT {}",
            pdir.display(),
            gdir.display()
        );
        let list = stems(&gdir)?;
        ensure!(
            !list.is_empty(),
            "{}: no *_panoptic.png / *_depth.png files",
            gdir.display()
        );
        let jobs: Vec<(PathBuf, PathBuf, String)> = list
            .into_iter()
            .map(|s| (gdir.clone(), pdir.clone(), s))
            .collect();
        for chunk in jobs.chunks(4 * threads) {
            for s in stats_chunk(chunk, threads, &opts.metrics) {
                metrics.add(h, &s?);
            }
        }
    }
    Ok(metrics.compute())
}

/// Encode a 16-bit grey PNG (`data` row-major, `h*w` values).
pub fn encode_gray16(h: usize, w: usize, data: &[u16]) -> Result<Vec<u8>> {
    let buf =
        image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w as u32, h as u32, data.to_vec())
            .with_context(|| format!("PNG data has {} values for {h}x{w}", data.len()))?;
    let mut out = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageLuma16(buf)
        .write_to(&mut out, image::ImageFormat::Png)
        .context("encoding 16-bit PNG")?;
    Ok(out.into_inner())
}

/// Encode an 8-bit RGB PNG (`rgb` HWC).
pub fn encode_rgb8(h: usize, w: usize, rgb: &[u8]) -> Result<Vec<u8>> {
    let buf = image::RgbImage::from_raw(w as u32, h as u32, rgb.to_vec())
        .with_context(|| format!("PNG data has {} bytes for {h}x{w}x3", rgb.len()))?;
    let mut out = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageRgb8(buf)
        .write_to(&mut out, image::ImageFormat::Png)
        .context("encoding RGB PNG")?;
    Ok(out.into_inner())
}

/// Write one frame as the pair `dir/<stem>_panoptic.png` and `dir/<stem>_depth.png` of
/// docs/formats.md (atomically); `panoptic` and `depth` are `[H, W]`.
pub fn write_frame_pngs(
    dir: &Path,
    stem: &str,
    panoptic: &Tensor,
    depth: &Tensor,
    num_classes: i64,
) -> Result<()> {
    let (h, w) = (panoptic.size()[0] as usize, panoptic.size()[1] as usize);
    let (pv, dv) = spec_encodings(panoptic, depth, num_classes)?;
    crate::util::atomic_write(
        &dir.join(format!("{stem}{PANOPTIC_SUFFIX}")),
        &encode_gray16(h, w, &pv)?,
    )?;
    crate::util::atomic_write(
        &dir.join(format!("{stem}{DEPTH_SUFFIX}")),
        &encode_gray16(h, w, &dv)?,
    )
}

/// The encodings of one frame (docs/formats.md): panoptic `[H, W]` ids -> u16 (void and
/// out-of-range ids 32000), depth `[H, W]` metres -> round(d·256) clamped to 1..65535 (0 only
/// where the depth is 0).
pub fn spec_encodings(
    panoptic: &Tensor,
    depth: &Tensor,
    num_classes: i64,
) -> Result<(Vec<u16>, Vec<u16>)> {
    let pan = super::pq::canonical_ids(panoptic, num_classes)
        .to_device(tch::Device::Cpu)
        .flatten(0, -1)
        .to_kind(Kind::Int);
    let d = depth
        .to_device(tch::Device::Cpu)
        .to_kind(Kind::Double)
        .flatten(0, -1);
    let q = (&d * 256.0).round().clamp(0.0, 65535.0);
    let q = q
        .where_self(&q.gt(0.0).logical_or(&d.le(0.0)), &q.ones_like())
        .to_kind(Kind::Int);
    let pan: Vec<i32> = Vec::try_from(&pan).context("panoptic map to PNG values")?;
    let dep: Vec<i32> = Vec::try_from(&q).context("depth map to PNG values")?;
    Ok((
        pan.into_iter().map(|v| v as u16).collect(),
        dep.into_iter().map(|v| v as u16).collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizon_folders_keep_their_names_and_may_not_repeat_a_horizon() {
        let d = std::env::temp_dir().join(format!("pdcast-score-hz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        for f in ["t+0", "t+03", "notes"] {
            std::fs::create_dir_all(d.join(f)).unwrap();
        }
        let hs = horizon_dirs(&d).unwrap();
        assert_eq!(hs, vec![(0, d.join("t+0")), (3, d.join("t+03"))]);
        std::fs::create_dir_all(d.join("t+3")).unwrap();
        let e = horizon_dirs(&d).unwrap_err().to_string();
        assert!(e.contains("same horizon t+3"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn png16_round_trip_and_spec_encodings() {
        let d = std::env::temp_dir().join(format!("pdcast-score-png-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("x_panoptic.png");
        std::fs::write(
            &p,
            encode_gray16(2, 3, &[0, 1, 300, 11001, 32000, 65535]).unwrap(),
        )
        .unwrap();
        assert_eq!(
            read_gray16(&p).unwrap().data,
            vec![0, 1, 300, 11001, 32000, 65535]
        );
        let pan = Tensor::from_slice(&[0i64, 11001, 14000, -1]).view([2, 2]);
        let dep = Tensor::from_slice(&[0.0f32, 0.001, 1.0, 300.0]).view([2, 2]);
        let (pv, dv) = spec_encodings(&pan, &dep, 14).unwrap();
        assert_eq!(pv, vec![0, 11001, 32000, 32000]);
        assert_eq!(
            dv,
            vec![0, 1, 256, 65535],
            "a positive depth never encodes as 0 (no depth)"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
