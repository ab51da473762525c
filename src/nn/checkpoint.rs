//! Save and load a set of named tensors (VarStore variables plus optimiser
//! state) to one file, bit-exactly.
//!
//! Format (little-endian): the magic `DRIVECKPT1\n`, a u64 header length, a
//! JSON header listing every tensor's name, kind, shape, byte offset and
//! length plus an FNV-1a 64 checksum of the payload, then the raw payload.
//! Loading checks the magic, the header, the checksum and the sizes, so a
//! truncated or corrupted file is an error naming the file, never garbage.

use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;
use tch::{nn::VarStore, Device, Kind, Tensor};

const MAGIC: &[u8] = b"DRIVECKPT1\n";

#[derive(Serialize, Deserialize)]
struct Entry {
    name: String,
    kind: String,
    shape: Vec<i64>,
    offset: u64,
    len: u64,
}

#[derive(Serialize, Deserialize)]
struct Header {
    /// Free-form description of what wrote the file (e.g. "world_model").
    what: String,
    entries: Vec<Entry>,
    payload_len: u64,
    checksum: u64,
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn kind_name(kind: Kind) -> Result<&'static str> {
    Ok(match kind {
        Kind::Float => "f32",
        Kind::Double => "f64",
        Kind::Int64 => "i64",
        Kind::Int => "i32",
        Kind::Uint8 => "u8",
        Kind::Half => "f16",
        Kind::BFloat16 => "bf16",
        other => bail!("cannot checkpoint tensors of kind {other:?}"),
    })
}

fn kind_from_name(name: &str) -> Option<Kind> {
    Some(match name {
        "f32" => Kind::Float,
        "f64" => Kind::Double,
        "i64" => Kind::Int64,
        "i32" => Kind::Int,
        "u8" => Kind::Uint8,
        "f16" => Kind::Half,
        "bf16" => Kind::BFloat16,
        _ => return None,
    })
}

/// Writes `tensors` to `path` (atomically: a temporary file renamed into place).
/// `what` names the writer, and [`load_tensors`] checks it.
pub fn save_tensors(path: &Path, what: &str, tensors: &[(String, Tensor)]) -> Result<()> {
    let mut payload = Vec::new();
    let mut entries = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let t = t.detach().to_device(Device::Cpu).contiguous();
        let kind = kind_name(t.kind()).with_context(|| format!("tensor '{name}'"))?;
        let numel = t.numel();
        let len = numel * t.kind().elt_size_in_bytes();
        let offset = payload.len();
        payload.resize(offset + len, 0);
        t.f_copy_data_u8(&mut payload[offset..], numel)
            .with_context(|| format!("copying tensor '{name}'"))?;
        entries.push(Entry {
            name: name.clone(),
            kind: kind.into(),
            shape: t.size(),
            offset: offset as u64,
            len: len as u64,
        });
    }
    let header = Header {
        what: what.into(),
        entries,
        payload_len: payload.len() as u64,
        checksum: fnv1a64(&payload),
    };
    let header = serde_json::to_vec(&header)?;
    let tmp = path.with_extension("tmp-write");
    let write = || -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        f.write_all(MAGIC)?;
        f.write_all(&(header.len() as u64).to_le_bytes())?;
        f.write_all(&header)?;
        f.write_all(&payload)?;
        f.into_inner().map_err(|e| e.into_error())?.sync_all()
    };
    write().with_context(|| format!("writing checkpoint {}", path.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("writing checkpoint {}", path.display()))?;
    // The rename is durable only once the folder is synced.
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
    crate::durable::sync_dir(parent.unwrap_or(Path::new(".")))?;
    Ok(())
}

/// Reads every tensor of a file written by [`save_tensors`] onto `device`,
/// checking that it was written by `what`.
pub fn load_tensors(path: &Path, what: &str, device: Device) -> Result<HashMap<String, Tensor>> {
    let ctx = || format!("loading checkpoint {}", path.display());
    let bytes = std::fs::read(path).with_context(ctx)?;
    let parse = || -> Result<HashMap<String, Tensor>> {
        ensure!(
            bytes.starts_with(MAGIC),
            "not a drive checkpoint (bad magic)"
        );
        let rest = &bytes[MAGIC.len()..];
        ensure!(rest.len() >= 8, "file is truncated");
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&rest[..8]);
        let hlen = u64::from_le_bytes(len_bytes);
        let rest = &rest[8..];
        ensure!(rest.len() as u64 >= hlen, "file is truncated (header)");
        let hlen = hlen as usize;
        let header: Header =
            serde_json::from_slice(&rest[..hlen]).context("the header is corrupted")?;
        ensure!(
            header.what == what,
            "it holds a '{}' checkpoint, expected '{what}'",
            header.what
        );
        let payload = &rest[hlen..];
        ensure!(
            payload.len() as u64 == header.payload_len,
            "payload is {} bytes, the header says {} (truncated or corrupted)",
            payload.len(),
            header.payload_len
        );
        ensure!(
            fnv1a64(payload) == header.checksum,
            "checksum mismatch: the file is corrupted"
        );
        let mut out = HashMap::with_capacity(header.entries.len());
        for e in header.entries {
            let kind = kind_from_name(&e.kind)
                .with_context(|| format!("tensor '{}' has unknown kind '{}'", e.name, e.kind))?;
            // Every size is checked arithmetic: the header may be crafted.
            let bytes = e
                .shape
                .iter()
                .try_fold(kind.elt_size_in_bytes() as u64, |acc, &d| {
                    acc.checked_mul(u64::try_from(d).ok()?)
                });
            let end = e.offset.checked_add(e.len);
            ensure!(
                e.shape.len() <= 64
                    && bytes == Some(e.len)
                    && end.is_some_and(|end| end <= payload.len() as u64),
                "tensor '{}' has an inconsistent size in the header (shape {:?}, {} bytes at offset {})",
                e.name,
                e.shape,
                e.len,
                e.offset
            );
            let (start, end) = (e.offset as usize, (e.offset + e.len) as usize);
            let t = Tensor::f_from_data_size(&payload[start..end], &e.shape, kind)
                .and_then(|t| t.f_to_device(device))?;
            ensure!(
                out.insert(e.name.clone(), t).is_none(),
                "tensor '{}' appears twice",
                e.name
            );
        }
        Ok(out)
    };
    parse().with_context(ctx)
}

/// Copies `tensors` into the variables of `vs`. Every variable must be present
/// with its exact shape and kind; extra names (e.g. optimiser state) are
/// ignored here. `prefix` is prepended to the variable names.
pub fn copy_into_var_store(
    vs: &VarStore,
    tensors: &HashMap<String, Tensor>,
    prefix: &str,
) -> Result<()> {
    // Validate everything before writing anything, so a bad file leaves the model untouched.
    check_var_store(vs, tensors, prefix)?;
    let vars = vs.variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    tch::no_grad(|| {
        for name in names {
            let mut dst = vars[name].shallow_clone();
            dst.copy_(&tensors[&format!("{prefix}{name}")]);
        }
    });
    Ok(())
}

/// Checks that [`copy_into_var_store`] would succeed, writing nothing: a
/// load that has more parts validates them all before it writes any.
pub fn check_var_store(
    vs: &VarStore,
    tensors: &HashMap<String, Tensor>,
    prefix: &str,
) -> Result<()> {
    let vars = vs.variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    for name in &names {
        let key = format!("{prefix}{name}");
        let src = tensors
            .get(&key)
            .with_context(|| format!("parameter '{key}' is missing"))?;
        let dst = &vars[*name];
        ensure!(
            src.size() == dst.size() && src.kind() == dst.kind(),
            "parameter '{key}' has shape {:?} ({:?}) in the file but {:?} ({:?}) in the model",
            src.size(),
            src.kind(),
            dst.size(),
            dst.kind()
        );
    }
    Ok(())
}

/// The variables of `vs` as named tensors with `prefix`, in name order.
pub fn var_store_tensors(vs: &VarStore, prefix: &str) -> Vec<(String, Tensor)> {
    let mut out: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .map(|(k, t)| (format!("{prefix}{k}"), t))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("drive-ckpt-{}-{name}", std::process::id()))
    }

    #[test]
    fn checkpoint_round_trip_is_bit_exact() {
        let path = tmp("rt");
        let a = Tensor::randn([3, 4], (Kind::Float, Device::Cpu));
        let b = Tensor::from(7i64);
        save_tensors(
            &path,
            "test",
            &[("a".into(), a.shallow_clone()), ("b".into(), b)],
        )
        .unwrap();
        let back = load_tensors(&path, "test", Device::Cpu).unwrap();
        assert!(back["a"].equal(&a));
        assert_eq!(back["b"].int64_value(&[]), 7);
        let err = format!(
            "{:#}",
            load_tensors(&path, "other", Device::Cpu).unwrap_err()
        );
        assert!(err.contains("expected 'other'"), "{err}");
        std::fs::remove_file(path).ok();
    }

    /// A file with a hand-made header over `payload` (its checksum right),
    /// as a hostile user could craft one.
    fn crafted(path: &Path, entries: serde_json::Value, payload: &[u8]) {
        let header = serde_json::json!({
            "what": "test",
            "entries": entries,
            "payload_len": payload.len(),
            "checksum": fnv1a64(payload),
        });
        let header = serde_json::to_vec(&header).unwrap();
        let mut bytes = MAGIC.to_vec();
        bytes.extend((header.len() as u64).to_le_bytes());
        bytes.extend(header);
        bytes.extend(payload);
        std::fs::write(path, bytes).unwrap();
    }

    #[test]
    fn crafted_sizes_are_errors_not_panics() {
        let path = tmp("crafted");
        let entry = |shape: serde_json::Value, offset: u64, len: u64| serde_json::json!([{ "name": "a", "kind": "f32", "shape": shape, "offset": offset, "len": len }]);
        let cases = [
            // The shape's element count overflows.
            entry(serde_json::json!([1i64 << 40, 1i64 << 40]), 0, 16),
            entry(serde_json::json!([i64::MAX, 2]), 0, 16),
            entry(serde_json::json!([-1, -4]), 0, 16),
            // offset + len overflows.
            entry(serde_json::json!([4]), u64::MAX - 3, 16),
            entry(serde_json::json!([4]), 8, 16),
        ];
        for entries in cases {
            crafted(&path, entries.clone(), &[0u8; 16]);
            let err = format!(
                "{:#}",
                load_tensors(&path, "test", Device::Cpu).unwrap_err()
            );
            assert!(err.contains("inconsistent size"), "{entries}: {err}");
        }
        // A header length past the end of the file.
        let mut bytes = MAGIC.to_vec();
        bytes.extend(u64::MAX.to_le_bytes());
        std::fs::write(&path, bytes).unwrap();
        let err = format!(
            "{:#}",
            load_tensors(&path, "test", Device::Cpu).unwrap_err()
        );
        assert!(err.contains("truncated"), "{err}");
        // The consistent case loads.
        crafted(&path, entry(serde_json::json!([2, 2]), 0, 16), &[0u8; 16]);
        assert_eq!(
            load_tensors(&path, "test", Device::Cpu).unwrap()["a"].size(),
            [2, 2]
        );
        std::fs::remove_file(path).ok();
    }

    #[test]
    fn corrupted_or_truncated_checkpoint_is_an_error() {
        let path = tmp("bad");
        let a = Tensor::randn([64], (Kind::Float, Device::Cpu));
        save_tensors(&path, "test", &[("a".into(), a)]).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 10;
        bytes[last] ^= 0x55;
        std::fs::write(&path, &bytes).unwrap();
        let err = format!(
            "{:#}",
            load_tensors(&path, "test", Device::Cpu).unwrap_err()
        );
        assert!(
            err.contains("checksum mismatch") && err.contains(&path.display().to_string()),
            "{err}"
        );
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let err = format!(
            "{:#}",
            load_tensors(&path, "test", Device::Cpu).unwrap_err()
        );
        assert!(err.contains("truncated"), "{err}");
        std::fs::write(&path, b"garbage").unwrap();
        let err = format!(
            "{:#}",
            load_tensors(&path, "test", Device::Cpu).unwrap_err()
        );
        assert!(err.contains("bad magic"), "{err}");
        std::fs::remove_file(path).ok();
    }
}
