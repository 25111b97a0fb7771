//! The crate's layers point one way: reads every `crate::…` / `super::…` path in `src/` (outside
//! comments and test modules), and checks that the top-level modules form no cycle, that no
//! two files import each other through a cycle, and the arrows that must never exist (data →
//! eval, detector → eval, eval → detector / replay, replay → the node's internals).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

type Module = Vec<String>;

/// Every source file's module path and text (test modules and comment lines dropped).
fn sources() -> BTreeMap<Module, String> {
    fn walk(dir: &Path, out: &mut BTreeMap<Module, String>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path
                    .strip_prefix(concat!(env!("CARGO_MANIFEST_DIR"), "/src"))
                    .unwrap();
                let mut module: Module = rel
                    .with_extension("")
                    .iter()
                    .map(|p| p.to_string_lossy().into_owned())
                    .collect();
                if module
                    .last()
                    .is_some_and(|m| m == "mod" || m == "lib" || m == "main")
                {
                    module.pop();
                }
                let text = std::fs::read_to_string(&path).unwrap();
                let code = text.split("#[cfg(test)]").next().unwrap_or("");
                let code: Vec<&str> = code
                    .lines()
                    .filter(|l| !l.trim_start().starts_with("//"))
                    .collect();
                out.insert(module, code.join("\n"));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/src")),
        &mut out,
    );
    out
}

/// The paths `crate::a::b…` / `super::…` in `code`, as module-relative segment lists.
fn paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for start in ["crate::", "super::"] {
        for (i, _) in code.match_indices(start) {
            let before = code[..i].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                continue;
            }
            let path: String = code[i..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            out.push(
                path.split("::")
                    .filter(|s| !s.is_empty())
                    .map(String::from)
                    .collect(),
            );
        }
    }
    out
}

/// The module a path names: the longest prefix that is a source file.
fn resolve(from: &Module, path: &[String], known: &BTreeMap<Module, String>) -> Option<Module> {
    let mut base: Module = Vec::new();
    let mut rest = path;
    if rest.first().is_some_and(|s| s == "crate") {
        rest = &rest[1..];
    } else {
        base = from.clone();
        while rest.first().is_some_and(|s| s == "super") {
            base.pop();
            rest = &rest[1..];
        }
    }
    let full: Module = base.into_iter().chain(rest.iter().cloned()).collect();
    (1..=full.len())
        .rev()
        .map(|n| full[..n].to_vec())
        .find(|m| known.contains_key(m))
}

/// File → the files it imports (a file's own ancestors excluded: `super::X` items).
fn graph() -> BTreeMap<Module, BTreeSet<Module>> {
    let src = sources();
    let mut edges = BTreeMap::new();
    for (module, code) in &src {
        let targets: BTreeSet<Module> = paths(code)
            .iter()
            .filter_map(|p| resolve(module, p, &src))
            .filter(|t| t != module && !module.starts_with(t))
            .collect();
        edges.insert(module.clone(), targets);
    }
    edges
}

/// A cycle through `graph`, if any (depth-first search).
fn find_cycle<N: Ord + Clone>(graph: &BTreeMap<N, BTreeSet<N>>) -> Option<Vec<N>> {
    fn visit<N: Ord + Clone>(
        n: &N,
        graph: &BTreeMap<N, BTreeSet<N>>,
        stack: &mut Vec<N>,
        done: &mut BTreeSet<N>,
    ) -> Option<Vec<N>> {
        if let Some(at) = stack.iter().position(|s| s == n) {
            return Some(stack[at..].to_vec());
        }
        if done.contains(n) {
            return None;
        }
        stack.push(n.clone());
        for next in graph.get(n).into_iter().flatten() {
            if let Some(cycle) = visit(next, graph, stack, done) {
                return Some(cycle);
            }
        }
        stack.pop();
        done.insert(n.clone());
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|n| visit(n, graph, &mut Vec::new(), &mut done))
}

#[test]
fn layers_point_one_way_and_no_file_imports_in_a_circle() {
    let files = graph();
    assert!(files.len() > 100, "read {} source files", files.len());
    let mut top: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (from, targets) in &files {
        for to in targets {
            if let (Some(a), Some(b)) = (from.first(), to.first())
                && a != b
            {
                top.entry(a.clone()).or_default().insert(b.clone());
            }
        }
    }
    assert!(
        top["cli"].contains("ros"),
        "the reader sees imports: {top:?}"
    );
    assert_eq!(find_cycle(&top), None, "top-level modules: {top:?}");
    assert_eq!(
        find_cycle(&files),
        None,
        "files import each other in a circle"
    );
    for (from, to) in [
        ("data", "eval"),
        ("detector", "eval"),
        ("eval", "detector"),
        ("eval", "replay"),
        ("model", "detector"),
    ] {
        let arrow = top.get(from).is_some_and(|t| t.contains(to));
        assert!(!arrow, "{from} imports {to}: {:?}", top.get(from));
    }
    let node = vec!["ros".to_string(), "node".to_string()];
    for (from, targets) in &files {
        assert!(
            from.first().is_none_or(|m| m == "ros" || m == "cli") || !targets.contains(&node),
            "{from:?} reaches into the node's internals (ros::node)"
        );
    }
}

#[test]
fn the_reader_finds_a_planted_cycle() {
    let mut graph: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    graph.insert("a", ["b"].into());
    graph.insert("b", ["c"].into());
    graph.insert("c", BTreeSet::new());
    assert_eq!(find_cycle(&graph), None);
    graph.get_mut("c").unwrap().insert("a");
    assert_eq!(find_cycle(&graph).map(|c| c.len()), Some(3));
    let code = "use crate::eval::dair::RoadBox;\nlet x = super::tables::f();";
    assert_eq!(paths(code).len(), 2);
}
