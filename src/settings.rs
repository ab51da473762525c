//! The `--set key=value` settings of the command line, typed, below every
//! layer that reads them: the script runtime (`setting(key, default)`), the
//! sweep's grid and the CLI.

use anyhow::{bail, Context as _};
use rhai::{Dynamic, FLOAT, INT};
use std::collections::BTreeMap;

/// The `--set key=value` pairs, typed: `true`/`false` are bools, `12` an
/// int, `1e-3` a float, anything else (or a quoted value) a string.
#[derive(Debug, Clone, Default)]
pub struct Settings {
    values: BTreeMap<String, Dynamic>,
}

impl Settings {
    /// Parses `key=value` items as given on the command line.
    pub fn parse<S: AsRef<str>>(items: &[S]) -> anyhow::Result<Self> {
        let mut values = BTreeMap::new();
        for item in items {
            let item = item.as_ref();
            let (key, value) = item
                .split_once('=')
                .with_context(|| format!("--set `{item}`: expected key=value"))?;
            let key = key.trim();
            if key.is_empty()
                || !key
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-'))
            {
                bail!("--set `{item}`: the key `{key}` must be letters, digits, `_`, `.` or `-`");
            }
            if values.insert(key.to_string(), parse_value(value)).is_some() {
                bail!("--set: the key `{key}` is given twice");
            }
        }
        Ok(Settings { values })
    }

    /// The value given for `key`, if any.
    pub fn get(&self, key: &str) -> Option<&Dynamic> {
        self.values.get(key)
    }

    /// All keys given.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.values.keys().map(String::as_str)
    }

    /// Every `(key, typed value)` pair given.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Dynamic)> {
        self.values.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// Whether no `--set` was given.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

/// Whether `key` can be a script variable name (then `--set key=v` also
/// defines the constant `key`).
pub fn is_identifier(key: &str) -> bool {
    let mut chars = key.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Types a command-line value: bool, int, float, else string (quotes strip).
pub fn parse_value(text: &str) -> Dynamic {
    let text = text.trim();
    for quote in ['"', '\''] {
        if text.len() >= 2 && text.starts_with(quote) && text.ends_with(quote) {
            return Dynamic::from(text[1..text.len() - 1].to_string());
        }
    }
    match text {
        "true" => return Dynamic::from_bool(true),
        "false" => return Dynamic::from_bool(false),
        _ => {}
    }
    if let Ok(i) = text.parse::<INT>() {
        return Dynamic::from_int(i);
    }
    if let Ok(f) = text.parse::<FLOAT>() {
        return Dynamic::from_float(f);
    }
    Dynamic::from(text.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_typed() {
        assert_eq!(parse_value("3").as_int(), Ok(3));
        assert_eq!(parse_value("-2.5e-3").as_float(), Ok(-2.5e-3));
        assert_eq!(parse_value("true").as_bool(), Ok(true));
        assert_eq!(
            parse_value("walker-walk").into_string().unwrap(),
            "walker-walk"
        );
        assert_eq!(parse_value("'12'").into_string().unwrap(), "12");
    }

    #[test]
    fn bad_items_are_errors() {
        assert!(Settings::parse(&["noequals"]).is_err());
        assert!(Settings::parse(&["a b=1"]).is_err());
        assert!(Settings::parse(&["a=1", "a=2"]).is_err());
        assert!(Settings::parse(&["env.task=cheetah-run"]).is_ok());
    }
}
