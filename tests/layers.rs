//! The build keeps the brain apart from the body: this test reads every
//! `crate::` path in `src/` (in `use` lines and inline, outside comments
//! and `#[cfg(test)]` modules) and fails on an import against the layer
//! order, or on any circle of imports between files.
//!
//! Layers, from the ground up (a file may import its own layer and the
//! ones below; `lib.rs` and `main.rs` may import anything):
//!
//! | layer | modules | side |
//! |---|---|---|
//! | 0 | math | brain |
//! | 1 | map, mesh | brain |
//! | 2 | model | brain |
//! | 3 | robot (kinematics and the `Robot` interface) | brain |
//! | 4 | perception, planning | brain |
//! | 5 | task, episode | brain |
//! | 6 | scene, sim, render, truth, eval, body | world |
//! | 7 | trial, reconstruction, sweep, replay | world |
//! | 8 | suite, report, bench, cli (main) | front |
//!
//! So perception, planning and model never import sim, render, eval,
//! trial or the scene; the brain reaches the body only through
//! `robot::interface`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layer of a top-level module (None: unknown, itself an error).
fn layer(module: &str) -> Option<u8> {
    Some(match module {
        "math" => 0,
        "map" | "mesh" | "contact" => 1,
        "model" => 2,
        "robot" => 3,
        "perception" | "planning" => 4,
        "task" | "episode" => 5,
        "scene" | "sim" | "render" | "truth" | "eval" | "body" => 6,
        "trial" | "reconstruction" | "sweep" | "replay" => 7,
        "suite" | "report" | "bench" | "main" | "lib" => 8,
        _ => return None,
    })
}

/// A source file as the checker sees it: its module path (`["perception",
/// "dense"]`) and its text.
struct Source {
    module: Vec<String>,
    text: String,
}

/// One finding.
#[derive(Debug, PartialEq)]
enum Violation {
    /// `from` imports `to`, a higher layer.
    AgainstOrder {
        from: String,
        to: String,
        line: usize,
    },
    /// A module outside the table.
    UnknownModule { module: String },
    /// Files importing each other round a circle.
    Circle { files: Vec<String> },
}

/// The text with comments, string contents and `#[cfg(test)]` modules
/// blanked (line breaks kept, so that line numbers still count).
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                out.push(b' ');
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            while i < b.len() && !b[i..].starts_with(b"*/") {
                out.push(if b[i] == b'\n' { b'\n' } else { b' ' });
                i += 1;
            }
        } else if b[i..].starts_with(b"'\"'") || b[i..].starts_with(b"'\\\"'") {
            // A quote as a char literal opens no string.
            let n = if b[i + 1] == b'\\' { 4 } else { 3 };
            out.extend_from_slice(&b[i..i + n]);
            i += n;
        } else if b[i] == b'"' {
            out.push(b'"');
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    out.push(b' ');
                    i += 1;
                }
                if i < b.len() {
                    out.push(if b[i] == b'\n' { b'\n' } else { b' ' });
                    i += 1;
                }
            }
        } else if b[i..].starts_with(b"#[cfg(test)]") {
            // Blank the item that follows when it is a module: skip to its
            // opening brace and then to the matching closing one.
            let rest = &text[i..];
            let item = rest["#[cfg(test)]".len()..].trim_start();
            if item.starts_with("mod ") {
                let open = rest.find('{').map(|k| i + k);
                if let Some(open) = open {
                    let mut depth = 0usize;
                    let mut j = open;
                    while j < b.len() {
                        match b[j] {
                            b'{' => depth += 1,
                            b'}' => {
                                depth -= 1;
                                if depth == 0 {
                                    break;
                                }
                            }
                            _ => {}
                        }
                        j += 1;
                    }
                    while i <= j.min(b.len() - 1) {
                        out.push(if b[i] == b'\n' { b'\n' } else { b' ' });
                        i += 1;
                    }
                    continue;
                }
            }
            out.push(b[i]);
            i += 1;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Every module path a file names (`crate::a::b`, `super::c`, and each
/// item of `use crate::{a::b, c::{d, e}}` groups), with its line.
fn imports(src: &Source) -> Vec<(Vec<String>, usize)> {
    let code = code_only(&src.text);
    let b = code.as_bytes();
    let mut out = Vec::new();
    for (root, base) in [("crate::", Vec::new()), ("super::", parent_of(&src.module))] {
        let mut from = 0;
        while let Some(k) = code[from..].find(root) {
            let start = from + k;
            from = start + root.len();
            // Not part of a longer path or identifier (`mycrate::`,
            // `super::super::` is handled as one path).
            if start > 0 {
                let c = b[start - 1];
                if c.is_ascii_alphanumeric() || c == b'_' || c == b':' {
                    continue;
                }
            }
            let line = code[..start].matches('\n').count() + 1;
            let mut base = base.clone();
            let mut at = from;
            // `super::super::...`
            while code[at..].starts_with("super::") {
                base.pop();
                at += "super::".len();
            }
            let mut paths = Vec::new();
            parse_path(&code, at, base, &mut paths);
            out.extend(
                paths
                    .into_iter()
                    .filter(|p| !p.is_empty())
                    .map(|p| (p, line)),
            );
        }
    }
    out
}

/// Parses a path (`a::b::{c, d::e}`) starting at byte `at` of `code`
/// under `prefix`; pushes every full path named. Returns the byte after.
fn parse_path(
    code: &str,
    mut at: usize,
    mut prefix: Vec<String>,
    out: &mut Vec<Vec<String>>,
) -> usize {
    let b = code.as_bytes();
    loop {
        while at < b.len() && b[at].is_ascii_whitespace() {
            at += 1;
        }
        if at < b.len() && b[at] == b'{' {
            at += 1;
            loop {
                at = parse_path(code, at, prefix.clone(), out);
                while at < b.len() && b[at].is_ascii_whitespace() {
                    at += 1;
                }
                match b.get(at) {
                    Some(b',') => at += 1,
                    Some(b'}') => return at + 1,
                    _ => return at,
                }
                while at < b.len() && b[at].is_ascii_whitespace() {
                    at += 1;
                }
                if b.get(at) == Some(&b'}') {
                    return at + 1;
                }
            }
        }
        let s = at;
        while at < b.len() && (b[at].is_ascii_alphanumeric() || b[at] == b'_') {
            at += 1;
        }
        if s == at {
            out.push(prefix);
            return at;
        }
        let ident = &code[s..at];
        if ident != "self" {
            prefix.push(ident.to_string());
        }
        if code[at..].starts_with("::") {
            at += 2;
        } else {
            out.push(prefix);
            return at;
        }
    }
}

/// The parent module's path of a file (`super::` in it).
fn parent_of(module: &[String]) -> Vec<String> {
    module[..module.len().saturating_sub(1)].to_vec()
}

/// The file (module path) a named path lands in: the longest prefix that
/// is a file.
fn resolve(path: &[String], files: &BTreeSet<Vec<String>>) -> Option<Vec<String>> {
    (1..=path.len())
        .rev()
        .map(|n| path[..n].to_vec())
        .find(|p| files.contains(p))
}

/// Checks a set of sources (module path + text).
fn check(sources: &[Source]) -> Vec<Violation> {
    let files: BTreeSet<Vec<String>> = sources.iter().map(|s| s.module.clone()).collect();
    let mut out = Vec::new();
    let mut unknown = BTreeSet::new();
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for s in sources {
        let top = &s.module[0];
        let Some(la) = layer(top) else {
            unknown.insert(top.clone());
            continue;
        };
        for (path, line) in imports(s) {
            let Some(to) = resolve(&path, &files) else {
                continue;
            };
            let Some(lb) = layer(&to[0]) else {
                unknown.insert(to[0].clone());
                continue;
            };
            if lb > la && la < 8 {
                out.push(Violation::AgainstOrder {
                    from: s.module.join("::"),
                    to: path.join("::"),
                    line,
                });
            }
            // A module's own file (`mod.rs`) re-exporting or using its
            // children is how Rust declares them, not a dependency.
            let is_child = to.len() > s.module.len() && to.starts_with(&s.module);
            if to != s.module && !is_child {
                edges.entry(s.module.clone()).or_default().insert(to);
            }
        }
    }
    for m in unknown {
        out.push(Violation::UnknownModule { module: m });
    }
    for c in circles(&files, &edges) {
        out.push(Violation::Circle {
            files: c.iter().map(|m| m.join("::")).collect(),
        });
    }
    out
}

/// The strongly connected components of more than one file (Tarjan).
fn circles(
    nodes: &BTreeSet<Vec<String>>,
    edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
) -> Vec<Vec<Vec<String>>> {
    struct State<'a> {
        edges: &'a BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: BTreeMap<&'a Vec<String>, usize>,
        low: BTreeMap<&'a Vec<String>, usize>,
        stack: Vec<&'a Vec<String>>,
        on: BTreeSet<&'a Vec<String>>,
        next: usize,
        out: Vec<Vec<Vec<String>>>,
    }
    fn visit<'a>(st: &mut State<'a>, v: &'a Vec<String>) {
        st.index.insert(v, st.next);
        st.low.insert(v, st.next);
        st.next += 1;
        st.stack.push(v);
        st.on.insert(v);
        if let Some(ws) = st.edges.get(v) {
            for w in ws {
                if !st.index.contains_key(w) {
                    visit(st, w);
                    let lw = st.low[w];
                    let lv = st.low.get_mut(v).unwrap();
                    *lv = (*lv).min(lw);
                } else if st.on.contains(w) {
                    let iw = st.index[w];
                    let lv = st.low.get_mut(v).unwrap();
                    *lv = (*lv).min(iw);
                }
            }
        }
        if st.low[v] == st.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = st.stack.pop() {
                st.on.remove(w);
                comp.push(w.clone());
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                st.out.push(comp);
            }
        }
    }
    let mut st = State {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in nodes {
        if !st.index.contains_key(v) {
            visit(&mut st, v);
        }
    }
    st.out
}

/// Reads every `.rs` file under `dir` as a [`Source`].
fn read_tree(root: &Path) -> Vec<Source> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    let mut paths = Vec::new();
    walk(root, &mut paths);
    paths
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(root).unwrap();
            let mut module: Vec<String> = rel
                .with_extension("")
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if module.len() > 1 && module.last().is_some_and(|m| m == "mod") {
                module.pop();
            }
            Source {
                module,
                text: std::fs::read_to_string(&p).unwrap(),
            }
        })
        .collect()
}

fn src(module: &str, text: &str) -> Source {
    Source {
        module: module.split("::").map(String::from).collect(),
        text: text.to_string(),
    }
}

#[test]
fn the_source_tree_keeps_its_layers_and_has_no_circles() {
    let sources = read_tree(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(sources.len() > 40, "read only {} files", sources.len());
    let v = check(&sources);
    let text: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
    assert!(v.is_empty(), "{} violations:\n{}", v.len(), text.join("\n"));
}

#[test]
fn the_checker_flags_an_import_against_the_order() {
    let tree = [
        src("math", "pub fn f() {}"),
        src("sim", "use crate::math::f;"),
        src(
            "perception::observe",
            "// crate::sim in a comment is fine\nuse crate::math::f;\nfn g() { let q = ['\"', '\\\"']; crate::sim::step(); }",
        ),
    ];
    let v = check(&tree);
    assert_eq!(
        v,
        vec![Violation::AgainstOrder {
            from: "perception::observe".into(),
            to: "sim::step".into(),
            line: 3
        }]
    );
}

#[test]
fn the_checker_flags_a_grouped_or_relative_import_and_ignores_test_modules() {
    let tree = [
        src("planning", "pub mod motion;"),
        src("planning::motion", "use super::super::render::Frame;"),
        src("render", ""),
        src(
            "model",
            "use crate::{math::Iso3, eval::oracle};\n#[cfg(test)]\nmod tests {\n    use crate::trial::run;\n}\n",
        ),
        src("math", ""),
        src("eval", ""),
        src("trial", ""),
    ];
    let v = check(&tree);
    let against: Vec<_> = v
        .iter()
        .filter_map(|x| match x {
            Violation::AgainstOrder { from, .. } => Some(from.as_str()),
            _ => None,
        })
        .collect();
    // `super::super::render` from planning::motion is `crate::render`;
    // `crate::{.., eval::oracle}` names eval; the test module's trial
    // import is not counted.
    assert!(against.contains(&"planning::motion"), "{v:?}");
    assert!(against.contains(&"model"), "{v:?}");
    assert_eq!(against.len(), 2, "{v:?}");
}

#[test]
fn the_checker_finds_a_circle_and_an_unknown_module() {
    let tree = [
        src("perception::dense", "use crate::perception::klt::Tracks;"),
        src("perception::klt", "use crate::perception::dense::Patch;"),
        src(
            "perception",
            "pub mod dense;\npub use crate::perception::dense::Patch;",
        ),
        src("gadgets", ""),
    ];
    let v = check(&tree);
    assert!(
        v.contains(&Violation::Circle {
            files: vec!["perception::dense".into(), "perception::klt".into()]
        }),
        "{v:?}"
    );
    assert!(
        v.contains(&Violation::UnknownModule {
            module: "gadgets".into()
        }),
        "{v:?}"
    );
    // The parent re-exporting its child is no circle.
    assert_eq!(v.len(), 2, "{v:?}");
}
