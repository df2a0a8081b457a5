//! Keeps `docs/ARCHITECTURE.md` true: the module diagram there (the `mermaid` block, one
//! `a --> b` line per allowed dependency) must be exactly the dependencies the code has, read from
//! every `crate::…` and `super::…` path in `src/` (comments skipped). Also: no cycles between
//! modules, and the inference core never reaches the tooling (`tools::*`) or the binary (`cli`).
//!
//! Nodes: each top-level module of `src/` (`geometry`, `model`, …), and each module under
//! `src/tools/` as `tools::name`. A path into a node's own module is not a dependency.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The modules of the inference core: they may use only each other.
const CORE: [&str; 8] = [
    "error",
    "estimator",
    "geometry",
    "io",
    "model",
    "preprocess",
    "rng",
    "sampler",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a file below `src/` (`src/tools/eval/mod.rs` → `[tools, eval]`).
fn module_path(file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(root().join("src")).unwrap();
    let mut parts: Vec<String> = rel
        .iter()
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    if parts.first().is_some_and(|p| p == "main") {
        parts[0] = "cli".into();
    }
    parts
}

/// The diagram node a module path belongs to.
fn node(path: &[String]) -> Option<String> {
    match path {
        [] => None,
        [t] if t == "tools" => Some("tools".into()),
        [t, m, ..] if t == "tools" => Some(format!("tools::{m}")),
        [m, ..] => Some(m.clone()),
    }
}

/// The text without comments (line comments, doc comments, block comments) and string literals.
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            while i < b.len() {
                if b[i..].starts_with(b"/*") {
                    depth += 1;
                    i += 2;
                } else if b[i..].starts_with(b"*/") {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else {
            let c = text[i..].chars().next().unwrap();
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

fn ident_at(s: &str) -> Option<&str> {
    let end = s
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    (end > 0).then(|| &s[..end])
}

/// The first segments of the paths after a `crate::`/`super::` prefix: `x` for `x::…`, and every
/// item's first segment for `{a, b::c, …}`.
fn heads(rest: &str) -> Vec<Vec<String>> {
    let rest = rest.trim_start();
    if let Some(inner) = rest.strip_prefix('{') {
        let mut depth = 0;
        let mut item = String::new();
        let mut items = Vec::new();
        for c in inner.chars() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => break,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    items.push(std::mem::take(&mut item));
                    continue;
                }
                _ => {}
            }
            item.push(c);
        }
        items.push(item);
        return items
            .iter()
            .filter_map(|it| path_segments(it.trim()))
            .collect();
    }
    path_segments(rest).into_iter().collect()
}

/// Up to two leading identifiers of `a::b::…` (enough to name a node).
fn path_segments(s: &str) -> Option<Vec<String>> {
    let first = ident_at(s)?;
    let mut segs = vec![first.to_string()];
    if let Some(next) = s[first.len()..].strip_prefix("::")
        && let Some(second) = ident_at(next)
    {
        segs.push(second.to_string());
    }
    Some(segs)
}

/// Crate-root re-exports (`pub use error::{Error, Result};` in `lib.rs`): name → module.
fn root_reexports() -> BTreeMap<String, String> {
    let lib = std::fs::read_to_string(root().join("src/lib.rs")).unwrap();
    let mut out = BTreeMap::new();
    for line in code_only(&lib).lines() {
        let Some(rest) = line.trim().strip_prefix("pub use ") else {
            continue;
        };
        let Some(module) = ident_at(rest) else {
            continue;
        };
        for h in heads(rest[module.len()..].trim_start_matches("::")) {
            out.insert(h[0].clone(), module.to_string());
        }
    }
    out
}

/// Every dependency edge `from → to` between nodes, with one place it comes from.
fn actual_edges() -> BTreeMap<(String, String), String> {
    let reexports = root_reexports();
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    let mut edges = BTreeMap::new();
    for f in files {
        let me = module_path(&f);
        let Some(from) = node(&me) else { continue };
        let code = code_only(&std::fs::read_to_string(&f).unwrap());
        let crate_word = if from == "cli" {
            "unipose9d::"
        } else {
            "crate::"
        };
        let mut targets: Vec<Vec<String>> = Vec::new();
        for (i, _) in code.match_indices(crate_word) {
            let before = code[..i].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            for h in heads(&code[i + crate_word.len()..]) {
                let h = match reexports.get(&h[0]) {
                    Some(m) if h[0].starts_with(char::is_uppercase) => vec![m.clone()],
                    _ => h,
                };
                targets.push(h);
            }
        }
        for (i, _) in code.match_indices("super::") {
            let before = code[..i].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            // `super::super::x` climbs twice; a file's own module is `me` (minus `mod.rs`).
            let mut base = me.clone();
            let mut rest = &code[i..];
            while let Some(r) = rest.strip_prefix("super::") {
                base.pop();
                rest = r;
            }
            for h in heads(rest) {
                let mut p = base.clone();
                p.extend(h);
                targets.push(p);
            }
        }
        for t in targets {
            if let Some(to) = node(&t)
                && to != from
                && is_node(&to)
            {
                edges
                    .entry((from.clone(), to))
                    .or_insert_with(|| f.display().to_string());
            }
        }
    }
    edges
}

/// Whether a name is a module of the crate (not a type or function re-exported at the root).
fn is_node(name: &str) -> bool {
    let src = root().join("src");
    let file = |rel: &str| src.join(format!("{rel}.rs")).exists() || src.join(rel).is_dir();
    match name.strip_prefix("tools::") {
        Some(m) => file(&format!("tools/{m}")),
        None => file(name) || name == "cli",
    }
}

/// The edges of the diagram in `docs/ARCHITECTURE.md` (`a --> b` lines of the `mermaid` block;
/// node ids use `_` for `::`, e.g. `tools_eval`).
fn documented_edges() -> BTreeSet<(String, String)> {
    let doc = std::fs::read_to_string(root().join("docs/ARCHITECTURE.md")).unwrap();
    let block = doc
        .split("```mermaid")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .expect("docs/ARCHITECTURE.md has a ```mermaid block");
    let name = |id: &str| {
        let id = id.trim();
        let id = id.split(['[', '(']).next().unwrap_or(id).trim();
        match id.strip_prefix("tools_") {
            Some(m) => format!("tools::{m}"),
            None => id.to_string(),
        }
    };
    block
        .lines()
        .filter_map(|l| l.split_once("-->"))
        .map(|(a, b)| (name(a), name(b)))
        .collect()
}

fn find_cycle(edges: &BTreeSet<(String, String)>) -> Option<Vec<String>> {
    let mut adj: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (a, b) in edges {
        adj.entry(a).or_default().push(b);
    }
    fn visit<'a>(
        n: &'a str,
        adj: &BTreeMap<&'a str, Vec<&'a str>>,
        state: &mut BTreeMap<&'a str, u8>,
        stack: &mut Vec<&'a str>,
    ) -> Option<Vec<String>> {
        state.insert(n, 1);
        stack.push(n);
        for &m in adj.get(n).into_iter().flatten() {
            match state.get(m) {
                Some(1) => {
                    let at = stack.iter().position(|&s| s == m).unwrap();
                    let mut cyc: Vec<String> = stack[at..].iter().map(|s| s.to_string()).collect();
                    cyc.push(m.to_string());
                    return Some(cyc);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = visit(m, adj, state, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        state.insert(n, 2);
        None
    }
    let mut state = BTreeMap::new();
    let nodes: Vec<&str> = adj.keys().copied().collect();
    for n in nodes {
        if !state.contains_key(n)
            && let Some(c) = visit(n, &adj, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

#[test]
fn diagram_matches_the_code() {
    let actual = actual_edges();
    let documented = documented_edges();
    let missing: Vec<String> = actual
        .iter()
        .filter(|(e, _)| e.0 != "cli" && !documented.contains(*e))
        .map(|((a, b), at)| format!("{a} --> {b} (used in {at})"))
        .collect();
    let unused: Vec<String> = documented
        .iter()
        .filter(|e| !actual.contains_key(*e))
        .map(|(a, b)| format!("{a} --> {b}"))
        .collect();
    assert!(
        missing.is_empty(),
        "dependencies the code has but docs/ARCHITECTURE.md's diagram does not allow:\n{}",
        missing.join("\n")
    );
    assert!(
        unused.is_empty(),
        "docs/ARCHITECTURE.md's diagram allows dependencies no code has (remove them):\n{}",
        unused.join("\n")
    );
}

#[test]
fn no_cycles_between_modules() {
    let edges: BTreeSet<(String, String)> = actual_edges().into_keys().collect();
    if let Some(c) = find_cycle(&edges) {
        panic!("module cycle: {}", c.join(" → "));
    }
}

#[test]
fn the_core_never_uses_the_tooling() {
    let bad: Vec<String> = actual_edges()
        .iter()
        .filter(|((a, b), _)| CORE.contains(&a.as_str()) && !CORE.contains(&b.as_str()))
        .map(|((a, b), at)| format!("{a} uses {b} ({at})"))
        .collect();
    assert!(bad.is_empty(), "{}", bad.join("\n"));
    // Every top-level module of src/ is either core, the tooling or the binary.
    for entry in std::fs::read_dir(root().join("src")).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_stem().unwrap().to_string_lossy().into_owned();
        assert!(
            CORE.contains(&name.as_str())
                || ["tools", "cli", "lib", "main"].contains(&name.as_str()),
            "src/{name}: a new top-level module must be added to CORE in tests/architecture.rs \
             (and to docs/ARCHITECTURE.md) or go under src/tools/"
        );
    }
}

#[test]
fn the_reader_sees_through_comments_braces_and_super() {
    let code =
        code_only("use crate::{a, b::{c, d}}; // crate::x\n/* crate::y */ let s = \"crate::z\";");
    assert!(!code.contains("crate::x") && !code.contains("crate::y") && !code.contains("crate::z"));
    let h = heads("{geometry::Pose9D, io::{Frame, Mask}, Error}");
    let firsts: Vec<&str> = h.iter().map(|p| p[0].as_str()).collect();
    assert_eq!(firsts, ["geometry", "io", "Error"]);
    let c: BTreeSet<(String, String)> = [("a", "b"), ("b", "c"), ("c", "a")]
        .iter()
        .map(|(x, y)| (x.to_string(), y.to_string()))
        .collect();
    assert!(find_cycle(&c).is_some());
}
