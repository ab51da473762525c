//! No import cycles among the modules of `src/` (DESIGN.md, "The layers and
//! the arrows between them"): a layer knows only the layers below it.
//!
//! Every file under `src/` is read as text: comments and literals are
//! blanked, then every path that names a module of the crate (`crate::..`,
//! `super::..`, `self::..`, or a child module declared in the file, in `use`
//! trees and in code) is an edge from the file to the module file it names.
//! Two graphs must be free of cycles:
//! - the top-level modules (`src/sweep/` and everything in it is `sweep`;
//!   `src/runtime.rs` and `src/runtime/` are `runtime`);
//! - inside each top-level module, its files. A file may name the modules
//!   it sits in (`super::Type`: a submodule is part of its parent, as the
//!   replay's `persist.rs` implements saving for `ReplayBuffer`), so an edge
//!   to an enclosing module is not counted there.
//!
//! A path as written is all that is read: a module renamed by `use .. as`
//! and then named through the new name still counts through its `use`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Edges that close a cycle today and are allowed until the change that
/// removes them merges: `(from, to)`, where `from` is a module and
/// everything in it, and `to` is a module file.
const ALLOWED: &[(&str, &str)] = &[];

/// A module path (`["sweep", "probe"]`; the crate root is `[]`).
type Module = Vec<String>;

fn module_name(m: &[String]) -> String {
    if m.is_empty() {
        "crate".into()
    } else {
        m.join("::")
    }
}

/// Blanks comments, string, byte-string, raw-string and char literals,
/// keeping newlines (so that line numbers stay right) and lifetimes.
fn strip(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    let blank = |out: &mut Vec<u8>, bytes: &[u8]| {
        out.extend(bytes.iter().map(|&c| if c == b'\n' { b'\n' } else { b' ' }))
    };
    while i < b.len() {
        let rest = &b[i..];
        if rest.starts_with(b"//") {
            let end = rest.iter().position(|&c| c == b'\n').unwrap_or(rest.len());
            blank(&mut out, &rest[..end]);
            i += end;
        } else if rest.starts_with(b"/*") {
            let (mut depth, mut j) = (0usize, 0);
            while j < rest.len() {
                if rest[j..].starts_with(b"/*") {
                    depth += 1;
                    j += 2;
                } else if rest[j..].starts_with(b"*/") {
                    depth -= 1;
                    j += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    j += 1;
                }
            }
            blank(&mut out, &rest[..j]);
            i += j;
        } else if let Some(len) = raw_string(rest) {
            blank(&mut out, &rest[..len]);
            i += len;
        } else if rest[0] == b'"' || rest.starts_with(b"b\"") {
            let mut j = if rest[0] == b'"' { 1 } else { 2 };
            while j < rest.len() && rest[j] != b'"' {
                j += if rest[j] == b'\\' { 2 } else { 1 };
            }
            let len = (j + 1).min(rest.len());
            blank(&mut out, &rest[..len]);
            i += len;
        } else if rest[0] == b'\'' {
            // A char literal ('x', '\n', '\u{..}'); otherwise a lifetime.
            let len = if rest.get(1) == Some(&b'\\') {
                rest.iter().skip(3).position(|&c| c == b'\'').map(|p| p + 4)
            } else {
                let next = std::str::from_utf8(&rest[1..])
                    .ok()
                    .and_then(|s| s.chars().next());
                next.and_then(|c| {
                    let n = 1 + c.len_utf8();
                    (rest.get(n) == Some(&b'\'')).then_some(n + 1)
                })
            };
            let len = len.unwrap_or(1);
            blank(&mut out, &rest[..len]);
            i += len;
        } else {
            out.push(rest[0]);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The length of a raw (byte) string literal at the start of `b`.
fn raw_string(b: &[u8]) -> Option<usize> {
    let start = if b.starts_with(b"br") {
        2
    } else if b.starts_with(b"r") {
        1
    } else {
        return None;
    };
    let hashes = b[start..].iter().take_while(|&&c| c == b'#').count();
    if b.get(start + hashes) != Some(&b'"') {
        return None;
    }
    let close: Vec<u8> = std::iter::once(b'"')
        .chain(std::iter::repeat_n(b'#', hashes))
        .collect();
    let body = start + hashes + 1;
    let end = b[body..].windows(close.len()).position(|w| w == close)?;
    Some(body + end + close.len())
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Ident(String),
    Path, // `::`
    Punct(char),
}

/// Identifiers, `::` and single punctuation, each with its line.
fn tokens(src: &str) -> Vec<(Token, usize)> {
    let mut out = Vec::new();
    let mut line = 1;
    let mut chars = src.char_indices().peekable();
    while let Some((i, c)) = chars.next() {
        if c == '\n' {
            line += 1;
        } else if c.is_alphabetic() || c == '_' {
            let mut end = i + c.len_utf8();
            while let Some(&(j, d)) = chars.peek() {
                if d.is_alphanumeric() || d == '_' {
                    end = j + d.len_utf8();
                    chars.next();
                } else {
                    break;
                }
            }
            // A raw identifier (`r#type`) is its name.
            let word = src[i..end].to_string();
            out.push((Token::Ident(word), line));
        } else if c.is_ascii_digit() {
            while chars
                .peek()
                .is_some_and(|&(_, d)| d.is_alphanumeric() || d == '_' || d == '.')
            {
                chars.next();
            }
        } else if c == ':' && chars.peek().is_some_and(|&(_, d)| d == ':') {
            chars.next();
            out.push((Token::Path, line));
        } else if !c.is_whitespace() {
            out.push((Token::Punct(c), line));
        }
    }
    out
}

/// One edge's evidence: the file and line of a path that names the module.
#[derive(Debug, Clone)]
struct Use {
    file: String,
    line: usize,
    path: String,
}

/// The crate's module files: module path to (file name, source).
type Sources = BTreeMap<Module, (String, String)>;

/// Reads every `.rs` file under `src` (the binary's `main.rs` aside: it is
/// another crate).
fn read_sources(src: &Path) -> Sources {
    let mut out = Sources::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = path.strip_prefix(src).unwrap();
            let mut module: Module = rel
                .with_extension("")
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if module == ["main"] {
                continue;
            }
            if module == ["lib"] || module.last().is_some_and(|l| l == "mod") {
                module.pop();
            }
            let text = std::fs::read_to_string(&path).unwrap();
            out.insert(module, (format!("src/{}", rel.display()), text));
        }
    }
    out
}

/// The module file that the absolute path `path` is in: its longest prefix
/// that is a file.
fn file_of(files: &Sources, path: &[String]) -> Module {
    (0..=path.len())
        .rev()
        .map(|n| path[..n].to_vec())
        .find(|p| files.contains_key(p))
        .unwrap_or_default()
}

/// The paths of the `use` tree starting at `toks[i]`, each with `prefix`
/// in front, and the index after the tree.
fn use_tree(
    toks: &[(Token, usize)],
    mut i: usize,
    prefix: Vec<String>,
) -> (Vec<(Vec<String>, usize)>, usize) {
    let mut segs = prefix;
    let mut out = Vec::new();
    let line = toks.get(i).map_or(0, |t| t.1);
    loop {
        match toks.get(i).map(|t| &t.0) {
            Some(Token::Path) => i += 1,
            Some(Token::Ident(s)) => {
                segs.push(s.clone());
                i += 1;
                if !matches!(toks.get(i), Some((Token::Path, _))) {
                    break;
                }
            }
            Some(Token::Punct('{')) => {
                i += 1;
                while !matches!(toks.get(i), Some((Token::Punct('}'), _)) | None) {
                    let (paths, next) = use_tree(toks, i, segs.clone());
                    out.extend(paths);
                    i = next;
                    if matches!(toks.get(i), Some((Token::Punct(','), _))) {
                        i += 1;
                    }
                }
                return (out, i + 1);
            }
            Some(Token::Punct('*')) => {
                out.push((segs, line));
                return (out, i + 1);
            }
            _ => break,
        }
    }
    if matches!(toks.get(i), Some((Token::Ident(a), _)) if a == "as") {
        i += 2;
    }
    // `use a::{self, b}`: `self` is `a`.
    if segs.last().is_some_and(|s| s == "self") && segs.len() > 1 {
        segs.pop();
    }
    out.push((segs, line));
    (out, i)
}

/// The absolute module path that `segs`, written in module `here` of file
/// module `file` (which declares the child modules `children`), names; `None`
/// for a path outside the crate (`std::..`, a type's `Kind::Variant`).
fn absolute(
    segs: &[String],
    here: &[String],
    file: &[String],
    children: &BTreeSet<String>,
) -> Option<Vec<String>> {
    let first = segs.first()?;
    let (mut base, rest): (Vec<String>, &[String]) = match first.as_str() {
        "crate" => (Vec::new(), &segs[1..]),
        "self" => (here.to_vec(), &segs[1..]),
        "super" => {
            let mut base = here.to_vec();
            let mut n = 0;
            while segs.get(n).is_some_and(|s| s == "super") {
                base.pop()?;
                n += 1;
            }
            (base, &segs[n..])
        }
        c if here == file && children.contains(c) => (file.to_vec(), segs),
        _ => return None,
    };
    base.extend(rest.iter().cloned());
    Some(base)
}

/// Every module file each file names, with the first place it does.
fn edges(files: &Sources) -> BTreeMap<Module, BTreeMap<Module, Use>> {
    let mut out: BTreeMap<Module, BTreeMap<Module, Use>> = BTreeMap::new();
    for (module, (name, text)) in files {
        let toks = tokens(&strip(text));
        // Child modules declared in the file (`mod x;`): a path may start there.
        let children: BTreeSet<String> = toks
            .windows(3)
            .filter_map(|w| match w {
                [(Token::Ident(m), _), (Token::Ident(c), _), (Token::Punct(';'), _)]
                    if m == "mod" =>
                {
                    Some(c.clone())
                }
                _ => None,
            })
            .collect();
        let mut found: Vec<(Vec<String>, usize, Module)> = Vec::new();
        // The `{`s open so far, each with the inline module it opened (`mod tests {`).
        let mut scopes: Vec<Option<String>> = Vec::new();
        let mut i = 0;
        while i < toks.len() {
            let here: Module = module
                .iter()
                .cloned()
                .chain(scopes.iter().flatten().cloned())
                .collect();
            match &toks[i].0 {
                Token::Ident(w) if w == "mod" => {
                    if let (Some((Token::Ident(m), _)), Some((Token::Punct('{'), _))) =
                        (toks.get(i + 1), toks.get(i + 2))
                    {
                        scopes.push(Some(m.clone()));
                        i += 3;
                        continue;
                    }
                }
                Token::Ident(w) if w == "use" => {
                    let (paths, end) = use_tree(&toks, i + 1, Vec::new());
                    found.extend(paths.into_iter().map(|(p, line)| (p, line, here.clone())));
                    i = end;
                    continue;
                }
                Token::Ident(_) => {
                    let after_path = i > 0 && toks[i - 1].0 == Token::Path;
                    if !after_path && matches!(toks.get(i + 1), Some((Token::Path, _))) {
                        let mut segs = Vec::new();
                        let mut j = i;
                        while let Some((Token::Ident(s), _)) = toks.get(j) {
                            segs.push(s.clone());
                            if !matches!(toks.get(j + 1), Some((Token::Path, _))) {
                                break;
                            }
                            j += 2;
                        }
                        found.push((segs, toks[i].1, here));
                        i = j + 1;
                        continue;
                    }
                }
                Token::Punct('{') => scopes.push(None),
                Token::Punct('}') => {
                    scopes.pop();
                }
                _ => {}
            }
            i += 1;
        }
        let entry = out.entry(module.clone()).or_default();
        for (segs, line, here) in found {
            let Some(abs) = absolute(&segs, &here, module, &children) else {
                continue;
            };
            let target = file_of(files, &abs);
            // The crate root only lists the modules.
            if target != *module && !target.is_empty() {
                entry.entry(target).or_insert(Use {
                    file: name.clone(),
                    line,
                    path: segs.join("::"),
                });
            }
        }
    }
    out
}

/// A directed graph: node to successors, each edge with its evidence.
type Graph = BTreeMap<String, BTreeMap<String, Use>>;

/// The two graphs of the module docs: the top-level modules, and the files
/// inside each top-level module (edges to enclosing modules left out), both
/// without the `allowed` edges.
fn graphs(files: &Sources, allowed: &[(&str, &str)]) -> (Graph, Graph) {
    let (mut top, mut inner) = (Graph::new(), Graph::new());
    for (from, targets) in edges(files) {
        for (to, evidence) in targets {
            let (from_name, to_name) = (module_name(&from), module_name(&to));
            let is_allowed = allowed.iter().any(|(a, b)| {
                (from_name == *a || from_name.starts_with(&format!("{a}::"))) && to_name == *b
            });
            if is_allowed {
                continue;
            }
            if from[0] != to[0] {
                top.entry(from[0].clone())
                    .or_default()
                    .entry(to[0].clone())
                    .or_insert(evidence);
            } else if !from.starts_with(&to) {
                inner
                    .entry(from_name)
                    .or_default()
                    .insert(to_name, evidence);
            }
        }
    }
    (top, inner)
}

/// The shortest cycle through each node of `g` that is on one (as its
/// nodes, the first repeated at the end), each cycle once.
fn cycles(g: &Graph) -> Vec<Vec<String>> {
    let mut out: Vec<Vec<String>> = Vec::new();
    for start in g.keys() {
        // Breadth first: every node reachable from `start`, with the node
        // it was first reached from.
        let mut parent = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([start.clone()]);
        while let Some(n) = queue.pop_front() {
            for m in g.get(&n).into_iter().flat_map(|s| s.keys()) {
                if !parent.contains_key(m) {
                    parent.insert(m.clone(), n.clone());
                    queue.push_back(m.clone());
                }
            }
        }
        if !parent.contains_key(start) {
            continue;
        }
        let mut cycle = vec![start.clone()];
        let mut n = parent[start].clone();
        while n != *start {
            cycle.push(n.clone());
            n = parent[&n].clone();
        }
        cycle.push(start.clone());
        cycle.reverse();
        // The same cycle seen from another of its nodes is a rotation.
        let mut key = cycle[1..].to_vec();
        key.sort();
        let seen = out.iter().any(|c| {
            let mut k = c[1..].to_vec();
            k.sort();
            k == key
        });
        if !seen {
            out.push(cycle);
        }
    }
    out
}

/// A cycle with the place each of its edges comes from.
fn describe(g: &Graph, cycle: &[String]) -> String {
    let mut text = cycle.join(" → ");
    for pair in cycle.windows(2) {
        let u = &g[&pair[0]][&pair[1]];
        text += &format!(
            "\n    {} → {}: {}:{} `{}`",
            pair[0], pair[1], u.file, u.line, u.path
        );
    }
    text
}

/// Every cycle of both graphs, described.
fn all_cycles(files: &Sources, allowed: &[(&str, &str)]) -> Vec<String> {
    let (top, inner) = graphs(files, allowed);
    let mut out: Vec<String> = cycles(&top).iter().map(|c| describe(&top, c)).collect();
    out.extend(cycles(&inner).iter().map(|c| describe(&inner, c)));
    out
}

#[test]
fn the_modules_of_src_import_without_cycles() {
    let files = read_sources(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    let found = all_cycles(&files, ALLOWED);
    assert!(
        found.is_empty(),
        "import cycles among the modules of src/ (DESIGN.md: a layer knows only the layers below it):\n  {}",
        found.join("\n  ")
    );
    // An allowed edge that no longer exists is an entry to delete.
    let all = edges(&files);
    for (from, to) in ALLOWED {
        let present = all.iter().any(|(f, targets)| {
            let f = module_name(f);
            (f == *from || f.starts_with(&format!("{from}::")))
                && targets.keys().any(|t| module_name(t) == *to)
        });
        assert!(
            present,
            "ALLOWED lists {from} → {to}, which no file imports any more: delete the entry"
        );
    }
}

/// The checker itself finds what it should: cycles between top-level
/// modules and between sibling files, through `use` trees, code paths,
/// child modules and inline `mod tests`, and not a child naming its parent.
#[test]
fn the_checker_finds_cycles_and_passes_a_child_naming_its_parent() {
    let file = |m: &str, text: &str| {
        let module: Module = m.split("::").map(String::from).collect();
        (
            module,
            (format!("src/{}.rs", m.replace("::", "/")), text.to_string()),
        )
    };
    let files: Sources = [
        file(
            "a",
            "use crate::b::{self, c::{Thing as T}};\n// crate::z::no\nfn f() {}",
        ),
        file(
            "b",
            "mod c;\nmod d;\npub use c::Thing;\nfn g() { let s = \"crate::a::x\"; d::h(); }",
        ),
        file(
            "b::c",
            "use super::Parent;\npub struct Thing;\nfn h() { super::d::k() }",
        ),
        file(
            "b::d",
            "pub fn k() { crate::a::f() }\n#[cfg(test)]\nmod tests { use super::super::c::Thing; }",
        ),
        file(
            "e",
            "pub(crate) fn e() { let _: Vec<u8> = std::vec::Vec::new(); }",
        ),
    ]
    .into_iter()
    .collect();
    let found = all_cycles(&files, &[]);
    assert_eq!(found.len(), 2, "{found:#?}");
    assert!(
        found[0].starts_with("a → b → a\n    a → b: src/a.rs:1 `crate::b`"),
        "{}",
        found[0]
    );
    assert!(
        found[0].contains("b → a: src/b/d.rs:1 `crate::a::f`"),
        "{}",
        found[0]
    );
    assert!(found[1].starts_with("b::c → b::d → b::c"), "{}", found[1]);
    assert!(
        found[1].contains("src/b/d.rs:3 `super::super::c::Thing`"),
        "{}",
        found[1]
    );
    // Allowing one edge of each cycle leaves none.
    assert!(all_cycles(&files, &[("b", "a"), ("b::d", "b::c")]).is_empty());
    // The crate's own sources are read: `sweep` is a module with files.
    let real = read_sources(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(real.contains_key(&vec!["sweep".to_string(), "manifest".to_string()]));
}
