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
        let hlen = u64::from_le_bytes(rest[..8].try_into().expect("8 bytes")) as usize;
        let rest = &rest[8..];
        ensure!(rest.len() >= hlen, "file is truncated (header)");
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
            let numel: i64 = e.shape.iter().product();
            let (start, end) = (e.offset as usize, (e.offset + e.len) as usize);
            ensure!(
                e.shape.iter().all(|&d| d >= 0)
                    && end <= payload.len()
                    && e.len as usize == numel as usize * kind.elt_size_in_bytes(),
                "tensor '{}' has an inconsistent size in the header",
                e.name
            );
            let t =
                Tensor::f_from_data_size(&payload[start..end], &e.shape, kind)?.to_device(device);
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
    let vars = vs.variables();
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    // Validate everything before writing anything, so a bad file leaves the model untouched.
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
    tch::no_grad(|| {
        for name in names {
            let mut dst = vars[name].shallow_clone();
            dst.copy_(&tensors[&format!("{prefix}{name}")]);
        }
    });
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
