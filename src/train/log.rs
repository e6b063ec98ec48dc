//! Training logs: `metrics.jsonl` (one JSON object per optimiser step) and TensorBoard event
//! files (scalars and pictures); the progress display is `crate::progress`.
use anyhow::{bail, Context, Result};
use serde_json::{Map, Value};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

pub use crate::viz::Picture;

/// Appends one line per step to `metrics.jsonl`.
pub struct MetricsFile {
    path: PathBuf,
    file: std::fs::File,
}

impl MetricsFile {
    /// Open for appending; lines of steps after `keep_upto` (left by a run that went on past the
    /// checkpoint it is resumed from) are dropped first, atomically, so the file stays one line
    /// per step.
    pub fn open(path: &Path, keep_upto: u64) -> Result<Self> {
        if path.exists() {
            let f =
                std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
            let mut kept = String::new();
            for line in std::io::BufReader::new(f).lines() {
                let line = line.with_context(|| format!("reading {}", path.display()))?;
                let step = serde_json::from_str::<Value>(&line)
                    .ok()
                    .and_then(|v| v.get("step")?.as_u64());
                if step.is_some_and(|s| s <= keep_upto) {
                    kept.push_str(&line);
                    kept.push('\n');
                }
            }
            crate::util::atomic_write(path, kept.as_bytes())?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    pub fn write(&mut self, record: &Map<String, Value>) -> Result<()> {
        let line = serde_json::to_string(record)?;
        writeln!(self.file, "{line}")
            .and_then(|_| self.file.flush())
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

/// TensorBoard writer on top of tensorboard-rs (the user's choice).
///
/// tensorboard-rs' `add_image` builds its PNG as `RgbImage::new(dim[1], dim[2])` from HWC bytes,
/// i.e. width = dim[1], and writes height = dim[1], width = dim[2] into the summary: a
/// non-square picture comes out transposed. We pass `[3, W, H]` so the PNG has the right
/// geometry, then correct the summary's height/width fields before writing the event.
pub struct TensorBoard {
    writer: tensorboard_rs::summary_writer::FileWriter,
}

impl TensorBoard {
    pub fn new(dir: &Path) -> Result<Self> {
        // tensorboard-rs panics on I/O errors: make sure the directory is usable first.
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let probe = dir.join(".write-test");
        std::fs::write(&probe, b"")
            .with_context(|| format!("{} is not writable", dir.display()))?;
        let _ = std::fs::remove_file(probe);
        Ok(Self {
            writer: tensorboard_rs::summary_writer::FileWriter::new(dir),
        })
    }

    pub fn scalar(&mut self, tag: &str, value: f64, step: u64) {
        self.writer.add_summary(
            tensorboard_rs::summary::scalar(tag, value as f32),
            step as usize,
        );
    }

    pub fn picture(&mut self, p: &Picture, step: u64) -> Result<()> {
        if p.rgb.len() != p.height * p.width * 3 || p.height == 0 || p.width == 0 {
            bail!(
                "picture `{}`: {} bytes for {}x{} RGB",
                p.tag,
                p.rgb.len(),
                p.height,
                p.width
            );
        }
        let mut summary = tensorboard_rs::summary::image(&p.tag, &p.rgb, &[3, p.width, p.height]);
        for v in summary.mut_value().iter_mut() {
            let img = v.mut_image();
            img.set_height(p.height as i32);
            img.set_width(p.width as i32);
        }
        self.writer.add_summary(summary, step as usize);
        Ok(())
    }

    pub fn flush(&mut self) {
        self.writer.flush();
    }
}
