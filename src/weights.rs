//! Strict loading of converted weights (safetensors) into a `VarStore`, for any model.
//!
//! tch's `VarStore::load` (tch-rs @ a1dc7ec `src/nn/var_store.rs`) ignores extra names in the
//! file and changes a variable's dtype to the file's; this loader compares both name sets and
//! every shape, keeps the model's dtype (a float file tensor of another width is converted and
//! reported, never adopted), and fails naming the file and the first offending keys
//! (checkpoint files: docs/formats.md, "Checkpoints").
use anyhow::{bail, Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};
use tch::{nn, Kind, Tensor};

/// How many names of each kind an error message lists.
const LIST_FIRST: usize = 5;

/// A key present in both the model and the file whose shape or dtype class differs.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    pub name: String,
    pub model_shape: Vec<i64>,
    pub file_shape: Vec<i64>,
    pub model_kind: Kind,
    pub file_kind: Kind,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: model {:?} {:?}, file {:?} {:?}",
            self.name, self.model_shape, self.model_kind, self.file_shape, self.file_kind
        )
    }
}

/// What a strict load compared and did. Names are the file's (without the load prefix).
#[derive(Debug, Clone, Default)]
pub struct LoadReport {
    /// the file that was read
    pub file: PathBuf,
    /// model variables filled from the file
    pub loaded: Vec<String>,
    /// model variables the file lacks under an allowed prefix: they keep their initial values
    pub missing_allowed: Vec<String>,
    /// model variables the file lacks (an error)
    pub missing: Vec<String>,
    /// file tensors the model has no variable for (an error)
    pub unexpected: Vec<String>,
    /// shape or dtype-class mismatches (an error)
    pub mismatched: Vec<Mismatch>,
    /// float tensors converted to the model's dtype: (name, file kind, model kind)
    pub converted: Vec<(String, Kind, Kind)>,
}

impl LoadReport {
    /// True when nothing prevents loading.
    pub fn is_ok(&self) -> bool {
        self.missing.is_empty() && self.unexpected.is_empty() && self.mismatched.is_empty()
    }

    /// One-paragraph description of every problem (empty when `is_ok`).
    pub fn problems(&self) -> String {
        let first = |v: &[String]| {
            let mut s = v
                .iter()
                .take(LIST_FIRST)
                .cloned()
                .collect::<Vec<_>>()
                .join(", ");
            if v.len() > LIST_FIRST {
                s.push_str(&format!(", … ({} more)", v.len() - LIST_FIRST));
            }
            s
        };
        let mut parts = Vec::new();
        if !self.missing.is_empty() {
            parts.push(format!(
                "{} missing in file ({})",
                self.missing.len(),
                first(&self.missing)
            ));
        }
        if !self.unexpected.is_empty() {
            parts.push(format!(
                "{} unexpected in file ({})",
                self.unexpected.len(),
                first(&self.unexpected)
            ));
        }
        if !self.mismatched.is_empty() {
            let m: Vec<String> = self.mismatched.iter().map(|m| m.to_string()).collect();
            parts.push(format!("{} mis-shaped ({})", m.len(), first(&m)));
        }
        parts.join("; ")
    }
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: loaded {} tensors",
            self.file.display(),
            self.loaded.len()
        )?;
        if !self.missing_allowed.is_empty() {
            let names = self.missing_allowed.join(", ");
            write!(
                f,
                "; {} not in file, kept at their initial values ({names})",
                self.missing_allowed.len()
            )?;
        }
        if !self.converted.is_empty() {
            let (n, a, b) = &self.converted[0];
            write!(
                f,
                "; {} converted to the model dtype (e.g. {n}: {a:?} -> {b:?})",
                self.converted.len()
            )?;
        }
        if !self.is_ok() {
            write!(f, "; {}", self.problems())?;
        }
        Ok(())
    }
}

fn is_float(k: Kind) -> bool {
    matches!(k, Kind::Float | Kind::Double | Kind::Half | Kind::BFloat16)
}

/// Normalised variable prefix: empty, or ending in `.`.
fn norm_prefix(prefix: &str) -> String {
    match prefix {
        "" => String::new(),
        p if p.ends_with('.') => p.to_string(),
        p => format!("{p}."),
    }
}

/// Compares the model's variables under `prefix` with the tensors of a file (names relative to
/// `prefix`), without copying anything.
pub fn compare(
    vars: &BTreeMap<String, Tensor>,
    file_tensors: &BTreeMap<String, Tensor>,
    allow_missing: &[String],
) -> LoadReport {
    let mut r = LoadReport::default();
    for (name, var) in vars {
        let Some(t) = file_tensors.get(name) else {
            if allow_missing.iter().any(|p| name.starts_with(p.as_str())) {
                r.missing_allowed.push(name.clone());
            } else {
                r.missing.push(name.clone());
            }
            continue;
        };
        let (mk, fk) = (var.kind(), t.kind());
        let kinds_ok = mk == fk || (is_float(mk) && is_float(fk));
        if var.size() != t.size() || !kinds_ok {
            r.mismatched.push(Mismatch {
                name: name.clone(),
                model_shape: var.size(),
                file_shape: t.size(),
                model_kind: mk,
                file_kind: fk,
            });
            continue;
        }
        if mk != fk {
            r.converted.push((name.clone(), fk, mk));
        }
        r.loaded.push(name.clone());
    }
    r.unexpected = file_tensors
        .keys()
        .filter(|k| !vars.contains_key(*k))
        .cloned()
        .collect();
    r
}

/// Loads every variable of `vs` from the safetensors `file`, strictly: the file must hold exactly
/// the store's names with the same shapes, except missing names that start with one of
/// `allow_missing` (those keep their initial values and are listed in the report). The model's
/// dtype is kept. Errors name the file and the first offending keys; nothing is copied then.
pub fn load_strict(
    vs: &mut nn::VarStore,
    file: &Path,
    allow_missing: &[String],
) -> Result<LoadReport> {
    load_strict_prefixed(vs, file, "", allow_missing)
}

/// [`load_strict`] for the variables under `prefix` (e.g. `encoder.`) only: file name `n` fills
/// variable `prefix + n`; `allow_missing` prefixes are relative to `prefix`, like the file names.
pub fn load_strict_prefixed(
    vs: &mut nn::VarStore,
    file: &Path,
    prefix: &str,
    allow_missing: &[String],
) -> Result<LoadReport> {
    let prefix = norm_prefix(prefix);
    let loaded = crate::tensor_io::read(file).context("loading weights")?;
    let file_tensors: BTreeMap<String, Tensor> = loaded.tensors.into_iter().collect();
    let vars: BTreeMap<String, Tensor> = vs
        .variables()
        .into_iter()
        .filter_map(|(k, v)| k.strip_prefix(prefix.as_str()).map(|s| (s.to_string(), v)))
        .collect();
    if vars.is_empty() {
        bail!(
            "{}: the model has no variables under prefix `{prefix}`",
            file.display()
        );
    }
    let mut report = compare(&vars, &file_tensors, allow_missing);
    report.file = file.to_path_buf();
    if !report.is_ok() {
        let allowed = if allow_missing.is_empty() {
            String::new()
        } else {
            format!(" (allowed missing prefixes: {})", allow_missing.join(", "))
        };
        let at = if prefix.is_empty() {
            String::new()
        } else {
            format!(" at `{prefix}`")
        };
        bail!(
            "weights {} do not match the model{at}: {}{allowed}",
            file.display(),
            report.problems()
        );
    }
    tch::no_grad(|| -> Result<()> {
        for name in &report.loaded {
            let mut var = vars[name].shallow_clone();
            // copy_ keeps the variable's dtype and device
            var.f_copy_(&file_tensors[name])
                .with_context(|| format!("{}: copying {name}", file.display()))?;
        }
        Ok(())
    })?;
    Ok(report)
}

/// The names a store expects, sorted: for error messages and key-list tests.
pub fn variable_names(vs: &nn::VarStore) -> BTreeSet<String> {
    vs.variables().into_keys().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;
    use tch::Device;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pdcast-weights-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    fn model() -> nn::VarStore {
        let vs = nn::VarStore::new(Device::Cpu);
        let p = vs.root();
        let _ = nn::linear(&p / "enc" / "fc", 3, 2, Default::default());
        let _ = nn::layer_norm(&p / "norm0", vec![2], Default::default());
        vs
    }

    fn write(path: &Path, items: &[(&str, Tensor)]) {
        let items: Vec<(String, Tensor)> = items
            .iter()
            .map(|(n, t)| (n.to_string(), t.shallow_clone()))
            .collect();
        crate::tensor_io::write(path, &items, HashMap::new()).unwrap();
    }

    fn f32s(shape: &[i64], v: f64) -> Tensor {
        Tensor::full(shape, v, (Kind::Float, Device::Cpu))
    }

    #[test]
    fn exact_file_loads_values() {
        let mut vs = model();
        let f = tmp("exact.safetensors");
        write(
            &f,
            &[
                ("enc.fc.weight", f32s(&[2, 3], 0.5)),
                ("enc.fc.bias", f32s(&[2], -1.0)),
                ("norm0.weight", f32s(&[2], 2.0)),
                ("norm0.bias", f32s(&[2], 3.0)),
            ],
        );
        let r = load_strict(&mut vs, &f, &[]).unwrap();
        assert_eq!(r.loaded.len(), 4);
        assert!(r.is_ok() && r.missing_allowed.is_empty());
        let v = vs.variables();
        assert_eq!(
            f64::try_from(v["enc.fc.weight"].sum(Kind::Float)).unwrap(),
            3.0
        );
        assert_eq!(
            f64::try_from(v["norm0.bias"].mean(Kind::Float)).unwrap(),
            3.0
        );
        assert!(v["enc.fc.weight"].requires_grad());
    }

    #[test]
    fn missing_unexpected_and_misshaped_are_errors() {
        let mut vs = model();
        let f = tmp("bad.safetensors");
        write(
            &f,
            &[
                ("enc.fc.weight", f32s(&[2, 4], 0.5)),
                ("enc.fc.bias", f32s(&[2], -1.0)),
                ("norm0.weight", f32s(&[2], 2.0)),
                ("head.weight", f32s(&[1], 2.0)),
            ],
        );
        let before = vs.variables()["enc.fc.bias"].copy();
        let e = format!("{:#}", load_strict(&mut vs, &f, &[]).unwrap_err());
        assert!(e.contains("bad.safetensors"), "{e}");
        assert!(e.contains("1 missing in file (norm0.bias)"), "{e}");
        assert!(e.contains("1 unexpected in file (head.weight)"), "{e}");
        assert!(
            e.contains("enc.fc.weight: model [2, 3] Float, file [2, 4] Float"),
            "{e}"
        );
        // nothing was copied
        assert!(vs.variables()["enc.fc.bias"].equal(&before));
    }

    #[test]
    fn allowed_missing_keeps_init_and_dtype_is_the_models() {
        let mut vs = model();
        let f = tmp("partial.safetensors");
        let w = Tensor::full([2, 3], 0.25, (Kind::Double, Device::Cpu));
        write(
            &f,
            &[("enc.fc.weight", w), ("enc.fc.bias", f32s(&[2], -1.0))],
        );
        let err = load_strict(&mut vs, &f, &[]).unwrap_err();
        assert!(format!("{err:#}").contains("2 missing in file (norm0.bias, norm0.weight)"));
        let r = load_strict(&mut vs, &f, &["norm0.".to_string()]).unwrap();
        assert_eq!(r.missing_allowed, vec!["norm0.bias", "norm0.weight"]);
        assert_eq!(
            r.converted,
            vec![("enc.fc.weight".to_string(), Kind::Double, Kind::Float)]
        );
        let v = vs.variables();
        assert_eq!(v["enc.fc.weight"].kind(), Kind::Float);
        assert_eq!(
            f64::try_from(v["norm0.weight"].sum(Kind::Float)).unwrap(),
            2.0
        );
        assert!(r.to_string().contains("kept at their initial values"));
    }

    #[test]
    fn integer_into_float_is_a_mismatch() {
        let mut vs = model();
        let f = tmp("int.safetensors");
        write(
            &f,
            &[
                (
                    "enc.fc.weight",
                    Tensor::zeros([2, 3], (Kind::Int64, Device::Cpu)),
                ),
                ("enc.fc.bias", f32s(&[2], -1.0)),
            ],
        );
        let e = format!(
            "{:#}",
            load_strict(&mut vs, &f, &["norm0.".into()]).unwrap_err()
        );
        assert!(
            e.contains("enc.fc.weight: model [2, 3] Float, file [2, 3] Int64"),
            "{e}"
        );
    }

    #[test]
    fn prefixed_load_fills_only_that_part() {
        let mut vs = model();
        let f = tmp("prefixed.safetensors");
        write(
            &f,
            &[
                ("fc.weight", f32s(&[2, 3], 1.0)),
                ("fc.bias", f32s(&[2], 1.0)),
            ],
        );
        let r = load_strict_prefixed(&mut vs, &f, "enc", &[]).unwrap();
        assert_eq!(r.loaded, vec!["fc.bias", "fc.weight"]);
        assert_eq!(
            f64::try_from(vs.variables()["enc.fc.bias"].sum(Kind::Float)).unwrap(),
            2.0
        );
        let e = format!(
            "{:#}",
            load_strict_prefixed(&mut vs, &f, "nothing.", &[]).unwrap_err()
        );
        assert!(e.contains("no variables under prefix `nothing.`"), "{e}");
        let e = format!(
            "{:#}",
            load_strict(&mut vs, &tmp("absent.safetensors"), &[]).unwrap_err()
        );
        assert!(e.contains("absent.safetensors"), "{e}");
    }
}
