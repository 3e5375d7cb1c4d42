//! The module graph: no import loops, and the analysis core never reaches
//! the planning side. The graph is read from the sources (`crate::` paths
//! outside comments and test modules), at the top level (`analyze`,
//! `syntax`, …) and one level down (`lm::ops`, `syntax::tagger`, …).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The module path of a source file (`src/lm/ops/mod.rs` → `[lm, ops]`).
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file without comments and without `#[cfg(test)]` items.
fn code_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        let t = line.trim_start();
        if t.starts_with("//") {
            continue;
        }
        if t.starts_with("#[cfg(test)]") {
            // skip the next item: up to its closing brace (or `;`)
            let mut depth = 0i32;
            let mut opened = false;
            for l in lines.by_ref() {
                for ch in l.chars() {
                    match ch {
                        '{' => {
                            depth += 1;
                            opened = true;
                        }
                        '}' => depth -= 1,
                        _ => {}
                    }
                }
                if (opened && depth <= 0) || (!opened && l.trim_end().ends_with(';')) {
                    break;
                }
            }
            continue;
        }
        let code = match t.find("//") {
            Some(i) if !t[..i].contains('"') => &t[..i],
            _ => t,
        };
        out.push(code.to_string());
    }
    out
}

/// Every `crate::a::b` path a line names, grouped imports
/// (`use crate::{a::x, b}`) included, as module paths.
fn crate_paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        let before = rest[..i].chars().last();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue; // e.g. `mycrate::`
        }
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                out.push(path_words(item.trim()));
            }
        } else {
            out.push(path_words(rest));
        }
    }
    out.retain(|p| !p.is_empty());
    out
}

fn path_words(s: &str) -> Vec<String> {
    let mut words = Vec::new();
    for w in s.split("::") {
        let w: String = w
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if w.is_empty() {
            break;
        }
        words.push(w);
        if !s.contains("::") {
            break;
        }
    }
    words
}

/// Edges between module paths cut to `depth` components.
fn graph(depth: usize) -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut modules: BTreeSet<String> = BTreeSet::new();
    let mut raw = Vec::new();
    for f in &files {
        let m = module_of(&src, f);
        if m.len() == 1 && (m[0] == "lib" || m[0] == "main") {
            continue;
        }
        modules.insert(m[..m.len().min(depth)].join("::"));
        let text = std::fs::read_to_string(f).unwrap();
        for line in code_lines(&text) {
            for p in crate_paths(&line) {
                raw.push((m.clone(), p));
            }
        }
    }
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (from, to) in raw {
        let a = from[..from.len().min(depth)].join("::");
        // the longest prefix of the path that is a module
        let b = (1..=to.len().min(depth))
            .rev()
            .map(|k| to[..k].join("::"))
            .find(|p| modules.contains(p));
        let Some(b) = b else { continue };
        // within one parent, only sibling edges count at depth 2
        let same_parent = depth == 1 || from.first() == to.first();
        if a != b && same_parent && !a.starts_with(&format!("{b}::")) {
            g.entry(a).or_default().insert(b);
        }
    }
    g
}

/// A cycle in `g`, if any, as the modules along it.
fn find_cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        v: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(v.to_string(), 1);
        stack.push(v.to_string());
        for w in g.get(v).into_iter().flatten() {
            match state.get(w.as_str()).copied().unwrap_or(0) {
                1 => {
                    let i = stack.iter().position(|s| s == w).unwrap();
                    let mut c = stack[i..].to_vec();
                    c.push(w.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(w, g, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(v.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for v in g.keys() {
        if state.get(v.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(v, g, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

fn render(g: &BTreeMap<String, BTreeSet<String>>) -> String {
    g.iter()
        .map(|(a, bs)| {
            format!(
                "{a} -> {}",
                bs.iter().cloned().collect::<Vec<_>>().join(" ")
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_module_graph_has_no_loops() {
    for depth in [1, 2] {
        let g = graph(depth);
        assert!(g.len() > 5, "the graph was not read:\n{}", render(&g));
        if let Some(c) = find_cycle(&g) {
            panic!(
                "import loop at depth {depth}: {}\n{}",
                c.join(" -> "),
                render(&g)
            );
        }
    }
}

#[test]
fn the_analysis_core_never_imports_the_planning_side() {
    let g = graph(1);
    let planning = ["lm", "generate", "world", "serve", "cli"];
    let core = [
        "error", "io", "text", "doc", "corpus", "syntax", "nn", "metrics", "analyze", "report",
    ];
    for m in core {
        for dep in g.get(m).into_iter().flatten() {
            assert!(
                !planning.contains(&dep.as_str()),
                "{m} imports {dep}:\n{}",
                render(&g)
            );
        }
    }
    // the lowest layers import nothing above them
    for (m, allowed) in [
        ("error", &[][..]),
        ("io", &["error"][..]),
        ("text", &["error"][..]),
        ("nn", &["error", "io"][..]),
    ] {
        for dep in g.get(m).into_iter().flatten() {
            assert!(allowed.contains(&dep.as_str()), "{m} imports {dep}");
        }
    }
}

#[test]
fn the_graph_reader_sees_grouped_imports_and_skips_comments_and_tests() {
    let text = "use crate::{a::x, b};\n// crate::c\nfn f() { crate::d::y(); }\n#[cfg(test)]\nmod tests {\n    use crate::e;\n}\n";
    let names: Vec<Vec<String>> = code_lines(text)
        .iter()
        .flat_map(|l| crate_paths(l))
        .collect();
    let firsts: Vec<&str> = names.iter().map(|p| p[0].as_str()).collect();
    assert_eq!(firsts, ["a", "b", "d"]);
    let mut g = BTreeMap::new();
    g.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    g.insert("b".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(find_cycle(&g).unwrap(), ["a", "b", "a"]);
}
