//! The source layout: no import circle between the library's files. A file depends on another
//! when it names it (`crate::a::b` or `super::b`, outside its `#[cfg(test)]` module); a folder's
//! `mod.rs` declaring its children does not count.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module path ("bp::cpu::chain") -> source, for every file under src/ but the binary's.
fn modules() -> BTreeMap<String, String> {
    fn walk(dir: &Path, prefix: &str, out: &mut BTreeMap<String, String>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_stem().unwrap().to_string_lossy().into_owned();
            if p.is_dir() {
                walk(&p, &format!("{prefix}{name}::"), out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let module = if name == "mod" { prefix.trim_end_matches("::").to_string() } else { format!("{prefix}{name}") };
                let text = std::fs::read_to_string(&p).unwrap();
                let text = text.split("#[cfg(test)]").next().unwrap().to_string();
                out.insert(module, text);
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), "", &mut out);
    for binary in ["main", "cli", "cli::bench", "cli::eval", "cli::reconstruct", "cli::verify", "lib"] {
        out.remove(binary);
    }
    out
}

/// The longest module path that `path` starts with.
fn resolve<'a>(mods: &'a BTreeMap<String, String>, path: &str) -> Option<&'a str> {
    let parts: Vec<&str> = path.split("::").collect();
    (1..=parts.len()).rev().map(|i| parts[..i].join("::")).find_map(|c| mods.get_key_value(&c).map(|(k, _)| k.as_str()))
}

fn dependencies(mods: &BTreeMap<String, String>) -> BTreeMap<&str, BTreeSet<&str>> {
    let mut deps = BTreeMap::new();
    for (m, text) in mods {
        let parent = m.rsplit_once("::").map_or("", |p| p.0);
        let mut set = BTreeSet::new();
        for (prefix, base) in [("crate::", String::new()), ("super::", if parent.is_empty() { String::new() } else { format!("{parent}::") })] {
            for (i, _) in text.match_indices(prefix) {
                if text[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_') {
                    continue;
                }
                let rest: String = text[i + prefix.len()..].chars().take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':').collect();
                let full = format!("{base}{}", rest.trim_end_matches(':'));
                if let Some(dep) = resolve(mods, &full).filter(|d| d != m && !m.starts_with(&format!("{d}::"))) {
                    set.insert(dep);
                }
            }
        }
        deps.insert(m.as_str(), set);
    }
    deps
}

/// An import circle, as "a -> b -> a", if there is one.
fn circle(deps: &BTreeMap<&str, BTreeSet<&str>>) -> Option<String> {
    // Depth-first search for a back edge: the circle it closes.
    fn visit<'a>(m: &'a str, deps: &BTreeMap<&'a str, BTreeSet<&'a str>>, state: &mut BTreeMap<&'a str, bool>, stack: &mut Vec<&'a str>) -> Option<String> {
        state.insert(m, false);
        stack.push(m);
        for &d in deps.get(m).into_iter().flatten() {
            match state.get(d) {
                Some(false) => {
                    let from = stack.iter().position(|&s| s == d).unwrap();
                    return Some(format!("{} -> {d}", stack[from..].join(" -> ")));
                }
                Some(true) => {}
                None => {
                    if let Some(c) = visit(d, deps, state, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        state.insert(m, true);
        None
    }
    let mut state = BTreeMap::new();
    deps.keys().find_map(|&m| if state.contains_key(m) { None } else { visit(m, deps, &mut state, &mut Vec::new()) })
}

#[test]
fn no_import_circle_between_library_files() {
    let mods = modules();
    assert!(mods.len() > 40, "found only {} modules", mods.len());
    let deps = dependencies(&mods);
    assert!(deps["pipeline"].contains("associate") && deps["bp::cpu::chain"].contains("crf"), "{deps:?}");
    if let Some(c) = circle(&deps) {
        panic!("import circle: {c}");
    }
}

/// The check sees a circle where there is one, through `super::` too.
#[test]
fn a_circle_is_found() {
    let mut mods = BTreeMap::new();
    mods.insert("a".to_string(), "use crate::b::X;".to_string());
    mods.insert("b".to_string(), "fn f() { crate::c::d::g() }".to_string());
    mods.insert("c".to_string(), "mod d;".to_string());
    mods.insert("c::d".to_string(), "use super::e;".to_string());
    mods.insert("c::e".to_string(), String::new());
    let deps = dependencies(&mods);
    assert!(deps["c::d"].contains("c::e") && deps["b"].contains("c::d"), "{deps:?}");
    assert_eq!(circle(&deps), None);
    mods.insert("c::e".to_string(), "use crate::a;".to_string());
    assert_eq!(circle(&dependencies(&mods)).as_deref(), Some("a -> b -> c::d -> c::e -> a"));
}
