//! `pdcast gen-data kitti360|cityscapes|cityscapes-dvps|kitti-raw --out DIR [...]`: write a synthetic
//! dataset in the exact on-disk layout of the real one (docs/datasets.md; flags: docs/formats.md).
use crate::data::synth::{generate, Dataset, GenRequest};
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug, Clone)]
pub struct GenDataArgs {
    /// dataset layout to write: kitti360, cityscapes, cityscapes-dvps or kitti-raw
    pub dataset: String,
    /// output folder (must not exist, or be empty); written as <DIR>.tmp-<pid> and renamed
    #[arg(long)]
    pub out: PathBuf,
    /// number of sequences (drives / video snippets)
    #[arg(long, default_value_t = 2)]
    pub sequences: usize,
    /// frames per sequence [default: 50; 30 for cityscapes (snippets); 6 for cityscapes-dvps]
    #[arg(long)]
    pub frames: Option<usize>,
    /// image height in pixels [default: 192 kitti360 / kitti-raw, 256 cityscapes(-dvps)]
    #[arg(long)]
    pub height: Option<usize>,
    /// image width in pixels [default: 704 kitti360, 512 cityscapes(-dvps), 640 kitti-raw]
    #[arg(long)]
    pub width: Option<usize>,
    /// seed of every random choice; the same seed writes the same bytes
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// worker threads (0 = all cores); does not change the output
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// colour rays per pixel side (n×n averaged, like a sensor integrating over its pixel;
    /// 1 = one ray through the pixel centre, which aliases the textures); labels and depth
    /// always come from the centre ray
    #[arg(long, default_value_t = 1)]
    pub supersample: usize,
}

impl GenDataArgs {
    /// The request these arguments describe (defaults filled in per dataset).
    pub fn request(&self) -> Result<GenRequest> {
        let dataset: Dataset = self.dataset.parse()?;
        let (h, w) = dataset.default_size();
        Ok(GenRequest {
            dataset,
            out: self.out.clone(),
            sequences: self.sequences,
            frames: self.frames.unwrap_or(dataset.default_frames()),
            height: self.height.unwrap_or(h),
            width: self.width.unwrap_or(w),
            seed: self.seed,
            threads: self.threads,
            supersample: self.supersample,
            progress: true,
        })
    }
}

pub fn run(args: &GenDataArgs) -> Result<()> {
    let req = args.request()?;
    // the trees of killed runs into the same --out (their pid gone)
    crate::temps::remove_stale_temp_trees(&req.out)?;
    let t0 = Instant::now();
    let s = generate(&req)?;
    println!(
        "wrote {} {} sequence(s), {} frames at {}x{} to {} in {:.2} s (manifest {})",
        req.dataset.name(),
        s.sequences,
        s.frames,
        req.height,
        req.width,
        s.out.display(),
        t0.elapsed().as_secs_f64(),
        s.manifest.display()
    );
    Ok(())
}
