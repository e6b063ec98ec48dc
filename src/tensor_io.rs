//! safetensors files with metadata, between tch tensors and disk (tch's own writer has no
//! metadata and rejects non-contiguous tensors; tch-rs `src/tensor/safetensors.rs`).
use anyhow::{anyhow, bail, Context, Result};
use safetensors::tensor::{Dtype, SafeTensors, View};
use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The `format` metadata of a checkpoint (`train/checkpoint.rs`); outputs are never written
/// over a file that carries it (`util::check_output_file`).
pub const CHECKPOINT_FORMAT: &str = "pdcast-checkpoint-1";

/// A tensor's bytes on the host, ready for safetensors.
pub struct HostTensor {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &HostTensor {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

fn to_dtype(k: Kind) -> Result<Dtype> {
    Ok(match k {
        Kind::Float => Dtype::F32,
        Kind::Double => Dtype::F64,
        Kind::Half => Dtype::F16,
        Kind::BFloat16 => Dtype::BF16,
        Kind::Int64 => Dtype::I64,
        Kind::Int => Dtype::I32,
        Kind::Int16 => Dtype::I16,
        Kind::Int8 => Dtype::I8,
        Kind::Uint8 => Dtype::U8,
        Kind::Bool => Dtype::BOOL,
        k => bail!("tensor kind {k:?} cannot be stored in safetensors"),
    })
}

fn to_kind(d: Dtype) -> Result<Kind> {
    Ok(match d {
        Dtype::F32 => Kind::Float,
        Dtype::F64 => Kind::Double,
        Dtype::F16 => Kind::Half,
        Dtype::BF16 => Kind::BFloat16,
        Dtype::I64 => Kind::Int64,
        Dtype::I32 => Kind::Int,
        Dtype::I16 => Kind::Int16,
        Dtype::I8 => Kind::Int8,
        Dtype::U8 => Kind::Uint8,
        Dtype::BOOL => Kind::Bool,
        d => bail!("safetensors dtype {d:?} is not supported"),
    })
}

impl HostTensor {
    /// Copy a tch tensor (any device, any layout) to host bytes.
    pub fn from_tensor(t: &Tensor) -> Result<Self> {
        let t = t.detach().to_device(Device::Cpu).contiguous();
        let dtype = to_dtype(t.kind())?;
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        let numel = t.numel();
        let mut bytes = vec![0u8; numel * t.kind().elt_size_in_bytes()];
        t.f_copy_data_u8(&mut bytes, numel)?;
        Ok(Self {
            dtype,
            shape,
            bytes,
        })
    }
}

/// CRC32 of every tensor's name, dtype, shape and bytes, in name order: detects bit rot and
/// truncation that still parses. Items are `(name, dtype, shape, bytes)` views, not copies.
pub fn content_crc<'a>(
    items: impl IntoIterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>,
) -> u32 {
    let mut items: Vec<_> = items.into_iter().collect();
    items.sort_by(|a, b| a.0.cmp(b.0));
    let mut h = crc32fast::Hasher::new();
    for (name, dtype, shape, bytes) in items {
        h.update(name.as_bytes());
        h.update(format!("{dtype:?}{shape:?}").as_bytes());
        h.update(bytes);
    }
    h.finalize()
}

/// CRC32 of the metadata entries (sorted by key, the checksum entries themselves left out): a bit
/// flip in a saved config or optimiser record is caught like one in the tensors.
pub fn metadata_crc(metadata: &HashMap<String, String>) -> u32 {
    let mut keys: Vec<&String> = metadata
        .keys()
        .filter(|k| k.as_str() != "crc32" && k.as_str() != "crc32_meta")
        .collect();
    keys.sort();
    let mut h = crc32fast::Hasher::new();
    for k in keys {
        for part in [k.as_str(), metadata[k].as_str()] {
            h.update(&(part.len() as u64).to_le_bytes());
            h.update(part.as_bytes());
        }
    }
    h.finalize()
}

/// Serialise named tensors and string metadata into safetensors bytes; adds `crc32` (tensors)
/// and `crc32_meta` (metadata) entries.
pub fn to_bytes(
    tensors: &[(String, Tensor)],
    mut metadata: HashMap<String, String>,
) -> Result<Vec<u8>> {
    let host: Vec<(String, HostTensor)> = tensors
        .iter()
        .map(|(n, t)| {
            HostTensor::from_tensor(t)
                .map(|h| (n.clone(), h))
                .with_context(|| format!("tensor {n}"))
        })
        .collect::<Result<_>>()?;
    let crc = content_crc(
        host.iter()
            .map(|(n, t)| (n.as_str(), t.dtype, t.shape.as_slice(), t.bytes.as_slice())),
    );
    metadata.insert("crc32".into(), format!("{crc:08x}"));
    let meta_crc = metadata_crc(&metadata);
    metadata.insert("crc32_meta".into(), format!("{meta_crc:08x}"));
    let views = host.iter().map(|(n, h)| (n.as_str(), h));
    safetensors::tensor::serialize(views, Some(metadata))
        .map_err(|e| anyhow!("serialising safetensors: {e}"))
}

/// Write named tensors with metadata atomically; never over a training checkpoint.
pub fn write(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
) -> Result<()> {
    crate::util::refuse_checkpoint(path)?;
    write_checkpoint(path, tensors, metadata)
}

/// [`write`] that may replace a training checkpoint (the trainer's own files).
pub fn write_checkpoint(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
) -> Result<()> {
    let bytes =
        to_bytes(tensors, metadata).with_context(|| format!("writing {}", path.display()))?;
    crate::util::atomic_write_checkpoint(path, &bytes)
}

/// Named CPU tensors and metadata of a safetensors file. When the file carries a `crc32`
/// entry (pdcast files do), the content is verified against it.
#[derive(Debug)]
pub struct Loaded {
    pub tensors: HashMap<String, Tensor>,
    pub metadata: HashMap<String, String>,
}

/// Read a safetensors file; errors name the file.
pub fn read(path: &Path) -> Result<Loaded> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    from_bytes(&bytes).with_context(|| format!("reading {}", path.display()))
}

/// Only the metadata of a safetensors file (reads the header, not the tensors).
pub fn read_metadata(path: &Path) -> Result<HashMap<String, String>> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)
        .with_context(|| format!("reading {}", path.display()))?;
    let n = u64::from_le_bytes(len);
    if n > 100_000_000 {
        bail!(
            "{}: safetensors header of {n} bytes is implausible",
            path.display()
        );
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header)
        .with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_slice(&header)
        .with_context(|| format!("{}: bad header", path.display()))?;
    let meta = v
        .get("__metadata__")
        .and_then(|m| m.as_object())
        .cloned()
        .unwrap_or_default();
    Ok(meta
        .into_iter()
        .filter_map(|(k, v)| v.as_str().map(|s| (k, s.to_string())))
        .collect())
}

pub fn from_bytes(bytes: &[u8]) -> Result<Loaded> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| anyhow!("not a valid safetensors file: {e}"))?;
    let (_, meta) =
        SafeTensors::read_metadata(bytes).map_err(|e| anyhow!("bad safetensors header: {e}"))?;
    let metadata = meta.metadata().clone().unwrap_or_default();
    let views = st.tensors();
    let mut tensors = HashMap::new();
    for (name, view) in &views {
        let kind = to_kind(view.dtype()).with_context(|| format!("tensor {name}"))?;
        let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
        let t = Tensor::f_from_data_size(view.data(), &shape, kind)
            .with_context(|| format!("tensor {name}"))?;
        tensors.insert(name.clone(), t);
    }
    // pdcast writes both checksums: a file with one of them, or a pdcast file with neither, had
    // a checksum key damaged (and would otherwise go unverified)
    let pdcast_file = metadata
        .get("format")
        .is_some_and(|f| f.starts_with("pdcast-"));
    match (metadata.contains_key("crc32"), metadata.contains_key("crc32_meta")) {
        (true, true) => {}
        (false, false) if !pdcast_file => {}
        _ => bail!(
            "checksum entries `crc32` / `crc32_meta` incomplete in the metadata: the file is corrupt"
        ),
    }
    if let Some(want) = metadata.get("crc32") {
        let crc = content_crc(
            views
                .iter()
                .map(|(n, v)| (n.as_str(), v.dtype(), v.shape(), v.data())),
        );
        let got = format!("{crc:08x}");
        if &got != want {
            bail!("content checksum mismatch (stored {want}, computed {got}): the file is corrupt");
        }
    }
    if let Some(want) = metadata.get("crc32_meta") {
        let got = format!("{:08x}", metadata_crc(&metadata));
        if &got != want {
            bail!(
                "metadata checksum mismatch (stored {want}, computed {got}): the file is corrupt"
            );
        }
    }
    Ok(Loaded { tensors, metadata })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_metadata_and_corruption_detected() {
        let a = Tensor::arange(6, (Kind::Float, Device::Cpu))
            .view([2, 3])
            .transpose(0, 1);
        let b = Tensor::from_slice(&[1i64, -2, 3]);
        let meta = HashMap::from([("k".to_string(), "v".to_string())]);
        let mut bytes = to_bytes(
            &[
                ("a".into(), a.shallow_clone()),
                ("b".into(), b.shallow_clone()),
            ],
            meta,
        )
        .unwrap();
        let l = from_bytes(&bytes).unwrap();
        assert_eq!(l.metadata["k"], "v");
        // a changed metadata value (still valid JSON) is caught by `crc32_meta`
        let mut meta_flip = bytes.clone();
        let at = meta_flip
            .windows(7)
            .position(|w| w == b"\"k\":\"v\"")
            .expect("metadata entry in the header");
        meta_flip[at + 5] = b'w';
        let e = from_bytes(&meta_flip).unwrap_err().to_string();
        assert!(e.contains("metadata checksum"), "{e}");
        assert!(l.tensors["a"].equal(&a.contiguous()));
        assert!(l.tensors["b"].equal(&b));
        let n = bytes.len();
        bytes[n - 3] ^= 0x40;
        assert!(from_bytes(&bytes)
            .unwrap_err()
            .to_string()
            .contains("corrupt"));
        assert!(from_bytes(&bytes[..n - 5]).is_err());
    }
}
