//! What every script API file needs: the result type of a native function,
//! script errors made from a message or from a native (`anyhow`) error, and
//! typed reading of option maps (`#{size: 64, pixels: false}`) that rejects
//! unknown keys by listing the valid ones.

use rhai::{Dynamic, EvalAltResult, Map, FLOAT, INT};
use serde::{de::DeserializeOwned, Serialize};
use std::fmt::Display;

/// The result of a native function called from a script.
pub type ApiResult<T> = Result<T, Box<EvalAltResult>>;

/// A script error with `msg`.
pub fn err(msg: impl Display) -> Box<EvalAltResult> {
    msg.to_string().into()
}

/// A native error as a script error, with its whole context chain.
pub fn anyhow_err(e: anyhow::Error) -> Box<EvalAltResult> {
    format!("{e:#}").into()
}

/// A native error as a script error prefixed with the function `what`
/// (`.map_err(ctx_err("run.resume"))`).
pub fn ctx_err(what: &str) -> impl FnOnce(anyhow::Error) -> Box<EvalAltResult> + '_ {
    move |e| format!("{what}: {e:#}").into()
}

/// The message of an error without Rhai's " (line l, position p)" suffix
/// and without the frames of the functions it passed through.
pub fn bare_message(err: &EvalAltResult) -> String {
    match err {
        EvalAltResult::ErrorInFunctionCall(_, _, inner, _)
        | EvalAltResult::ErrorInModule(_, inner, _) => bare_message(inner),
        EvalAltResult::ErrorRuntime(value, _) => value.to_string(),
        other => {
            let text = other.to_string();
            match text.rfind(" (line ") {
                Some(at) if text.ends_with(')') => text[..at].to_string(),
                _ => text,
            }
        }
    }
}

/// Whether an error must pass through `assert_err` untouched: a stop
/// request or an exhausted sandbox budget is not the error under test.
pub fn is_fatal(err: &EvalAltResult) -> bool {
    match err {
        EvalAltResult::ErrorInFunctionCall(_, _, inner, _)
        | EvalAltResult::ErrorInModule(_, inner, _) => is_fatal(inner),
        EvalAltResult::ErrorTerminated(..) | EvalAltResult::ErrorTooManyOperations(..) => true,
        _ => false,
    }
}

/// An error unless every key of `map` is in `allowed`; it lists them.
pub fn check_keys(map: &Map, what: &str, allowed: &[&str]) -> ApiResult<()> {
    match map.keys().find(|k| !allowed.contains(&k.as_str())) {
        None => Ok(()),
        Some(key) => Err(err(format!(
            "{what}: unknown option `{key}` (valid: {})",
            if allowed.is_empty() {
                "none".to_string()
            } else {
                allowed.join(", ")
            }
        ))),
    }
}

/// The script map of a settings struct: its fields by their serde names,
/// every value its default. This is what `train::defaults()` and `drive doc`
/// show, so a default is written once, in the struct's `Default`.
pub fn settings_map<T: Serialize>(settings: &T) -> ApiResult<Map> {
    rhai::serde::to_dynamic(settings)?
        .try_cast::<Map>()
        .ok_or_else(|| err("settings do not serialise to a map"))
}

/// The keys of a settings struct's script map (its fields' serde names).
pub fn settings_keys<T: Serialize>(settings: &T) -> ApiResult<Vec<String>> {
    Ok(settings_map(settings)?
        .keys()
        .map(|k| k.to_string())
        .collect())
}

/// [`settings_from_map`] for one of two settings structs that share a map
/// (a model's settings and its environment keys): `T`'s fields, with the
/// fields of `beside` and the keys `extra` read by the caller.
pub fn settings_beside<T, U>(
    map: &Map,
    what: &str,
    defaults: &T,
    beside: &U,
    extra: &[&str],
) -> ApiResult<T>
where
    T: Serialize + DeserializeOwned,
    U: Serialize,
{
    let other = settings_keys(beside)?;
    let mut other: Vec<&str> = other.iter().map(String::as_str).collect();
    other.extend_from_slice(extra);
    settings_from_map(map, what, defaults, &other)
}

/// Takes the deprecated spelling `old` of the option `new` in `map` as
/// `new`, with a warning; giving both is an error.
pub fn take_deprecated(map: &mut Map, what: &str, old: &str, new: &str) -> ApiResult<()> {
    let Some(value) = map.remove(old) else {
        return Ok(());
    };
    if map.contains_key(new) {
        return Err(err(format!(
            "{what}: give `{new}` or its deprecated spelling `{old}`, not both"
        )));
    }
    tracing::warn!("{what}: `{old}` is a deprecated spelling of `{new}`");
    map.insert(new.into(), value);
    Ok(())
}

/// What a script must give where `default` is: "a number", "an int", ...
fn kind_of(default: &Dynamic) -> &'static str {
    if default.is::<FLOAT>() {
        "a number"
    } else if default.is::<INT>() {
        "an int"
    } else if default.is::<bool>() {
        "a bool"
    } else if default.is_string() {
        "a string"
    } else {
        "a map"
    }
}

/// Reads the options `map` of the function `what` into the settings struct
/// `T` through serde (`rhai::serde::from_dynamic`), starting from `defaults`.
/// The keys are `T`'s fields and `other_keys` (read by the caller, skipped
/// here); any other key is an error listing them all. A missing key, or one
/// set to `()`, keeps its default; an int is taken where the default is a
/// number; a value of another type than its default is an error naming the
/// key and the type.
pub fn settings_from_map<T: Serialize + DeserializeOwned>(
    map: &Map,
    what: &str,
    defaults: &T,
    other_keys: &[&str],
) -> ApiResult<T> {
    let base = settings_map(defaults)?;
    let mut allowed: Vec<&str> = base.keys().map(|k| k.as_str()).collect();
    allowed.extend_from_slice(other_keys);
    check_keys(map, what, &allowed)?;
    let mut merged = base.clone();
    for (key, value) in map {
        let Some(default) = base.get(key) else {
            continue; // one of `other_keys`
        };
        if value.is_unit() {
            continue;
        }
        // Whether the struct takes `v` for `key`, everything else at its default.
        let accepts = |v: &Dynamic| {
            let mut one = base.clone();
            one.insert(key.clone(), v.clone());
            rhai::serde::from_dynamic::<T>(&Dynamic::from_map(one)).is_ok()
        };
        let value = match value.as_int() {
            Ok(i) if default.is::<FLOAT>() => Dynamic::from_float(i as FLOAT),
            // A default left open (`()`, an Option) that is a number.
            Ok(i)
                if default.is_unit()
                    && !accepts(value)
                    && accepts(&Dynamic::from_float(i as FLOAT)) =>
            {
                Dynamic::from_float(i as FLOAT)
            }
            _ => value.clone(),
        };
        if !default.is_unit() && value.type_id() != default.type_id() {
            return Err(err(format!(
                "{what}: option `{key}` must be {}, got {}",
                kind_of(default),
                value.type_name()
            )));
        }
        merged.insert(key.clone(), value);
    }
    rhai::serde::from_dynamic(&Dynamic::from_map(merged.clone())).map_err(|e| {
        // Name the key: the first one that fails on its own among the defaults.
        let culprit = map.keys().find(|key| {
            let mut one = base.clone();
            match merged.get(key.as_str()) {
                Some(v) if base.contains_key(key.as_str()) => one.insert((*key).clone(), v.clone()),
                _ => return false,
            };
            rhai::serde::from_dynamic::<T>(&Dynamic::from_map(one)).is_err()
        });
        match culprit {
            Some(key) => err(format!("{what}: option `{key}`: {}", bare_message(&e))),
            None => err(format!("{what}: {}", bare_message(&e))),
        }
    })
}

/// The `precision` option `requested` of the function `what` ("fp32", the
/// default, or "bf16"), resolved against the hardware of the default
/// device: bf16 without bf16 units falls back to fp32 with a warning that
/// says so. "bf16_emulated" runs the bf16 kernels anyway (slowly, in
/// libtorch's emulation), to check on any CPU what bf16 does to learning.
pub fn precision_named(what: &str, requested: &str) -> ApiResult<crate::nn::Precision> {
    use crate::nn::{precision, Precision};
    let requested = match requested {
        "fp32" => Precision::Fp32,
        "bf16" => Precision::Bf16,
        "bf16_emulated" => return Ok(Precision::Bf16),
        other => {
            return Err(err(format!(
            "{what}: `precision` must be \"fp32\", \"bf16\" or \"bf16_emulated\", got \"{other}\""
        )))
        }
    };
    let (effective, note) = precision::resolve(requested, crate::device::default_device());
    if let Some(note) = note {
        tracing::warn!("{what}: {note}");
    }
    Ok(effective)
}

/// Typed options of an option map whose keys were checked: each getter
/// returns the default for a missing key and an error naming `what`, the
/// key and the wrong type otherwise.
pub struct Options<'m> {
    map: &'m Map,
    what: &'m str,
}

impl<'m> Options<'m> {
    /// The options of `map` for the function `what`; an unknown key is an
    /// error listing `allowed`.
    pub fn new(map: &'m Map, what: &'m str, allowed: &[&str]) -> ApiResult<Self> {
        check_keys(map, what, allowed)?;
        Ok(Options { map, what })
    }

    /// The options of `map`, whose keys the caller has checked
    /// (with [`settings_from_map`]).
    pub fn checked(map: &'m Map, what: &'m str) -> Self {
        Options { map, what }
    }

    /// The function whose options these are.
    pub fn what(&self) -> &str {
        self.what
    }

    /// True when the map sets `key`.
    pub fn has(&self, key: &str) -> bool {
        self.map.contains_key(key)
    }

    /// The raw value of `key`.
    pub fn get(&self, key: &str) -> Option<&Dynamic> {
        self.map.get(key)
    }

    /// An int option, `None` when missing.
    pub fn opt_int(&self, key: &str) -> ApiResult<Option<i64>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => v.as_int().map(Some).map_err(|t| {
                err(format!(
                    "{}: option `{key}` must be an int, got {t}",
                    self.what
                ))
            }),
        }
    }

    /// An int option.
    pub fn int(&self, key: &str, default: i64) -> ApiResult<i64> {
        Ok(self.opt_int(key)?.unwrap_or(default))
    }

    /// A number option (an int is taken as a float), `None` when missing.
    pub fn opt_float(&self, key: &str) -> ApiResult<Option<f64>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => v
                .as_float()
                .or_else(|_| v.as_int().map(|i| i as f64))
                .map(Some)
                .map_err(|t| {
                    err(format!(
                        "{}: option `{key}` must be a number, got {t}",
                        self.what
                    ))
                }),
        }
    }

    /// A number option.
    pub fn float(&self, key: &str, default: f64) -> ApiResult<f64> {
        Ok(self.opt_float(key)?.unwrap_or(default))
    }

    /// A bool option.
    pub fn bool(&self, key: &str, default: bool) -> ApiResult<bool> {
        match self.map.get(key) {
            None => Ok(default),
            Some(v) => v.as_bool().map_err(|t| {
                err(format!(
                    "{}: option `{key}` must be a bool, got {t}",
                    self.what
                ))
            }),
        }
    }

    /// A string option.
    pub fn string(&self, key: &str, default: &str) -> ApiResult<String> {
        match self.map.get(key) {
            None => Ok(default.to_string()),
            Some(v) => v.clone().into_string().map_err(|t| {
                err(format!(
                    "{}: option `{key}` must be a string, got {t}",
                    self.what
                ))
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_read_typed_values_and_name_what_is_wrong() {
        let mut map = Map::new();
        map.insert("size".into(), Dynamic::from_int(3));
        map.insert("lr".into(), Dynamic::from_int(1));
        map.insert("name".into(), Dynamic::from(7_i64));
        let o = Options::new(&map, "f", &["size", "lr", "name", "on"]).unwrap();
        assert_eq!(o.int("size", 0).unwrap(), 3);
        assert_eq!(o.float("lr", 0.5).unwrap(), 1.0);
        assert!(o.bool("on", true).unwrap());
        assert_eq!(o.opt_int("missing").unwrap(), None);
        let e = o.string("name", "").unwrap_err().to_string();
        assert!(e.contains("f: option `name` must be a string"), "{e}");
        let e = Options::new(&map, "f", &["size"])
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("f: unknown option `") && e.contains("(valid: size)"),
            "{e}"
        );
        let e = check_keys(&map, "g", &[]).unwrap_err().to_string();
        assert!(e.contains("(valid: none)"), "{e}");
    }
}
