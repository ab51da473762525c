//! The script API reference (`drive doc`), generated from the engine's own
//! registration metadata (names, parameter types, `///` doc comments), so
//! it cannot drift from what scripts can call.

use rhai::Engine;
use serde::Deserialize;
use std::collections::BTreeMap;

/// One registered function overload.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct FnDoc {
    pub name: String,
    pub signature: String,
    #[serde(default)]
    pub doc_comments: Vec<String>,
}

/// One registered custom type.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct TypeDoc {
    /// The Rust path (`drive::script::env_api::ScriptEnv`).
    #[serde(default)]
    pub type_name: String,
    /// The name scripts see (`Env`).
    pub display_name: String,
    #[serde(default)]
    pub doc_comments: Vec<String>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Metadata {
    #[serde(default)]
    functions: Vec<FnDoc>,
    #[serde(default)]
    custom_types: Vec<TypeDoc>,
}

fn metadata(engine: &Engine) -> Metadata {
    let json = engine
        .gen_fn_metadata_to_json(false)
        .expect("Rhai metadata serialises to JSON");
    serde_json::from_str(&json).expect("Rhai metadata has the documented shape")
}

/// Every function registered by drive (not Rhai's standard packages).
pub fn functions(engine: &Engine) -> Vec<FnDoc> {
    metadata(engine).functions
}

/// The `///` text of doc comments, one line each.
fn doc_text(comments: &[String]) -> Vec<String> {
    comments
        .iter()
        .flat_map(|c| c.lines().map(str::to_string).collect::<Vec<_>>())
        .map(|l| {
            let l = l.trim();
            l.strip_prefix("///")
                .or_else(|| l.strip_prefix("//!"))
                .unwrap_or(l)
                .trim()
                .to_string()
        })
        .filter(|l| !l.is_empty())
        .collect()
}

/// The script names of the handle types whose Rust names differ
/// (`ScriptEnv` -> `Env`), from the engine's registrations.
type TypeNames = BTreeMap<String, String>;

fn type_names(types: &[TypeDoc]) -> TypeNames {
    types
        .iter()
        .filter_map(|t| {
            let rust = t.type_name.rsplit("::").next()?;
            (!rust.is_empty() && rust != t.display_name)
                .then(|| (rust.to_string(), t.display_name.clone()))
        })
        .collect()
}

/// A Rust type as scripts see it: fallible results by their value type,
/// Rhai's aliases by their script names.
fn script_type(rust: &str, names: &TypeNames) -> String {
    let t = rust.trim();
    for wrapper in ["ApiResult<", "RhaiResultOf<", "Result<"] {
        if let Some(inner) = t.strip_prefix(wrapper).and_then(|r| r.strip_suffix('>')) {
            // `Result<T, E>`: keep T (the first top-level argument).
            let mut depth = 0;
            let end = inner
                .char_indices()
                .find(|&(_, c)| {
                    match c {
                        '<' | '(' => depth += 1,
                        '>' | ')' => depth -= 1,
                        ',' if depth == 0 => return true,
                        _ => {}
                    }
                    false
                })
                .map(|(i, _)| i)
                .unwrap_or(inner.len());
            return script_type(&inner[..end], names);
        }
    }
    match t {
        "INT" | "i64" => "int".into(),
        "FLOAT" | "f64" => "float".into(),
        "ImmutableString" | "String" | "&str" => "string".into(),
        "Array" => "array".into(),
        "Map" => "map".into(),
        "Dynamic" => "any".into(),
        "FnPtr" => "Fn".into(),
        other => names
            .get(other)
            .cloned()
            .unwrap_or_else(|| other.to_string()),
    }
}

/// `name(a: T, ...) -> R` with every type in script terms.
fn clean_signature(sig: &str, names: &TypeNames) -> String {
    let sig = sig.replace("&mut ", "");
    let (head, ret) = match sig.rsplit_once(") -> ") {
        Some((h, r)) => (format!("{h})"), Some(r.to_string())),
        None => (sig.clone(), None),
    };
    let (name, params) = head.split_once('(').unwrap_or((head.as_str(), ")"));
    let params = params.strip_suffix(')').unwrap_or(params);
    let params: Vec<String> = if params.trim().is_empty() {
        Vec::new()
    } else {
        split_top(params)
            .into_iter()
            .map(|p| match p.split_once(':') {
                Some((n, t)) => format!("{}: {}", n.trim(), script_type(t, names)),
                None => script_type(p, names),
            })
            .collect()
    };
    let mut out = format!("{name}({})", params.join(", "));
    if let Some(ret) = ret.map(|r| script_type(&r, names)).filter(|r| r != "()") {
        out += &format!(" -> {ret}");
    }
    out
}

/// Splits `a: X<B, C>, d: E` at top-level commas.
fn split_top(text: &str) -> Vec<&str> {
    let mut parts = Vec::new();
    let (mut depth, mut start) = (0i32, 0);
    for (i, c) in text.char_indices() {
        match c {
            '<' | '(' | '[' => depth += 1,
            '>' | ')' | ']' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(text[start..i].trim());
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(text[start..].trim());
    parts
}

/// How a function is called from a script: properties and indexers read
/// as `t.shape` and `t[i]`, the rest as written.
fn display_signature(f: &FnDoc, names: &TypeNames) -> String {
    if let Some(prop) = f.name.strip_prefix("get$") {
        let ret = f
            .signature
            .rsplit_once("->")
            .map(|(_, r)| script_type(r, names))
            .unwrap_or("?".into());
        return format!(".{prop} -> {ret}  (property)");
    }
    if let Some(prop) = f.name.strip_prefix("set$") {
        return format!(".{prop} = value  (property)");
    }
    if f.name == "index$get$" {
        let ret = f
            .signature
            .rsplit_once("->")
            .map(|(_, r)| script_type(r, names))
            .unwrap_or("?".into());
        return format!("[index] -> {ret}  (indexer)");
    }
    clean_signature(&f.signature, names)
}

fn is_operator(name: &str) -> bool {
    !name.starts_with(|c: char| c.is_alphabetic() || c == '_')
}

/// The reference as Markdown; `filter` keeps entries whose name contains it.
pub fn markdown(engine: &Engine, filter: Option<&str>) -> String {
    let meta = metadata(engine);
    let names = type_names(&meta.custom_types);
    let keep = |name: &str| filter.is_none_or(|f| name.contains(f));
    let mut by_name: BTreeMap<String, Vec<&FnDoc>> = BTreeMap::new();
    for f in &meta.functions {
        let key = f
            .name
            .trim_start_matches("get$")
            .trim_start_matches("set$")
            .to_string();
        by_name.entry(key).or_default().push(f);
    }
    // Overloads in a fixed order (the engine's own order follows hashing).
    for overloads in by_name.values_mut() {
        overloads.sort_by_cached_key(|f| (display_signature(f, &names), f.signature.clone()));
    }
    let mut out = String::new();
    out += "# drive script API\n\n";
    out += "Generated by `drive doc` from the engine's registrations. Rhai's own\n";
    out += "language and standard library are at https://rhai.rs/book/. Any function\n";
    out += "can be called as a method on its first argument: `t.sum(0)` is `sum(t, 0)`.\n";
    out += &format!(
        "\n{} functions and {} types.\n",
        meta.functions.len(),
        meta.custom_types.len()
    );

    out += &option_maps_markdown();
    out += "\n## Types\n";
    for t in meta.custom_types.iter().filter(|t| keep(&t.display_name)) {
        out += &format!("\n### {}\n\n", t.display_name);
        for line in doc_text(&t.doc_comments) {
            out += &format!("{line}\n");
        }
    }

    for (title, operators) in [("Functions", false), ("Operators", true)] {
        out += &format!("\n## {title}\n");
        for (name, overloads) in by_name.iter().filter(|(n, _)| is_operator(n) == operators) {
            if !keep(name) {
                continue;
            }
            out += &format!("\n### `{name}`\n\n");
            for f in overloads {
                let docs = doc_text(&f.doc_comments);
                out += &format!("- `{}`", display_signature(f, &names));
                match docs.split_first() {
                    Some((first, rest)) => {
                        out += &format!(": {first}\n");
                        for line in rest {
                            out += &format!("  {line}\n");
                        }
                    }
                    None => out += "\n",
                }
            }
        }
    }
    out += &stdlib_markdown(engine, &keep);
    out
}

/// The defaults of the option maps of the training loop (`train::config`,
/// besides its `wm` and `agent` maps), `env`, `world_model`, `agent` and
/// `dreamer_agent`, from the settings structs themselves (their `Default`
/// is the one place each default is written).
fn option_maps_markdown() -> String {
    use crate::agent::{AgentConfig, DreamerConfig};
    use crate::world_model::WorldModelSettings;
    let maps = [
        (
            "train::config",
            "train_defaults()",
            super::args::settings_map(&super::train_config::LoopSettings::default()),
        ),
        (
            "env",
            "env_defaults()",
            super::args::settings_map(&super::env_api::EnvSettings::default()),
        ),
        (
            "world_model",
            "world_model_defaults()",
            super::args::settings_map(&WorldModelSettings::default()),
        ),
        (
            "agent",
            "agent_defaults()",
            super::args::settings_map(&AgentConfig::default()),
        ),
        (
            "dreamer_agent",
            "dreamer_defaults()",
            super::args::settings_map(&DreamerConfig::default()),
        ),
    ];
    let mut out = String::from("\n## Option maps\n\n");
    out += "The hyperparameter keys of these functions and their defaults, as the functions\n";
    out += "in the second column return them (`train::defaults()` uses them; its `wm` and\n";
    out += "`agent` are `world_model`'s and `agent`'s, and with behavior \"dreamer\" `agent` is\n";
    out += "`dreamer_agent`'s; `seed` there is the run's, `expl_noise` () the behavior's own).\n";
    for (function, defaults, map) in maps {
        out += &format!("\n### `{function}` (`{defaults}`)\n\n");
        match map {
            Ok(map) => {
                for (key, value) in map {
                    let shown = if value.is_unit() {
                        "()".to_string()
                    } else if value.is_string() {
                        format!("\"{value}\"")
                    } else {
                        value.to_string()
                    };
                    out += &format!("- `{key}`: {shown}\n");
                }
            }
            Err(e) => out += &format!("(does not serialise: {e})\n"),
        }
    }
    out
}

/// The public functions of the script modules embedded from `stdlib/`,
/// with their `///` comments (a module that does not compile says so).
fn stdlib_markdown(engine: &Engine, keep: &dyn Fn(&str) -> bool) -> String {
    let mut out = String::from("\n## Standard library modules\n\n");
    out += "Script modules embedded in the binary (`stdlib/`): `import \"name\" as m;`, then `m::f(...)`.\n";
    for (module, text) in crate::stdlib::EMBEDDED_STDLIB {
        let ast = match engine.compile(text) {
            Ok(ast) => ast,
            Err(e) => {
                out += &format!("\n### module `{module}`\n\n(does not compile: {e})\n");
                continue;
            }
        };
        let mut fns: Vec<_> = ast
            .iter_functions()
            .filter(|f| matches!(f.access, rhai::FnAccess::Public))
            // A closure's body is compiled as a function `anon$<hash>`: not an API.
            .filter(|f| !f.name.starts_with("anon$"))
            .filter(|f| keep(module) || keep(f.name))
            .collect();
        if fns.is_empty() {
            continue;
        }
        fns.sort_by(|a, b| (a.name, a.params.len()).cmp(&(b.name, b.params.len())));
        out += &format!("\n### module `{module}`\n\n");
        for line in doc_text(&[ast.doc().to_string()]) {
            out += &format!("{line}\n");
        }
        out += "\n";
        for f in fns {
            let comments: Vec<String> = f.comments.iter().map(|c| c.to_string()).collect();
            let docs = doc_text(&comments);
            out += &format!("- `{module}::{}({})`", f.name, f.params.join(", "));
            match docs.split_first() {
                Some((first, rest)) => {
                    out += &format!(": {first}\n");
                    for line in rest {
                        out += &format!("  {line}\n");
                    }
                }
                None => out += "\n",
            }
        }
    }
    out
}

/// The raw metadata (JSON) of everything drive registers.
pub fn json(engine: &Engine) -> String {
    engine
        .gen_fn_metadata_to_json(false)
        .expect("Rhai metadata serialises to JSON")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signatures_read_in_script_terms() {
        assert_eq!(
            clean_signature(
                "sum(t: Tensor, dim: Dynamic, keepdim: bool) -> ApiResult<Tensor>",
                &TypeNames::new()
            ),
            "sum(t: Tensor, dim: any, keepdim: bool) -> Tensor"
        );
        assert_eq!(
            clean_signature(
                "assert_err(f: FnPtr, expected: &str) -> ApiResult<String>",
                &TypeNames::new()
            ),
            "assert_err(f: Fn, expected: string) -> string"
        );
        assert_eq!(
            clean_signature("finish(p: &mut Progress)", &TypeNames::new()),
            "finish(p: Progress)"
        );
        assert_eq!(
            clean_signature("seed() -> INT", &TypeNames::new()),
            "seed() -> int"
        );
        assert_eq!(
            clean_signature("backward(t: Tensor) -> ApiResult<()>", &TypeNames::new()),
            "backward(t: Tensor)"
        );
    }
}
