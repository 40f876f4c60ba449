//! The shape of the code, checked: no import cycle between source files, only the commands
//! (and the config itself) see the whole `Config`, the drivers never import Hydra.

use std::collections::{BTreeMap, BTreeSet};

use super::util::*;

/// Every `.rs` file below `dir`, in order.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = walk(dir)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|x| x == "rs"))
        .collect();
    out.sort();
    out
}

/// The file's code without its unit tests and comments.
fn code(text: &str) -> String {
    let text = match text.find("#[cfg(test)]") {
        Some(i) => &text[..i],
        None => text,
    };
    text.lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The module path of a file below `src/`: `src/a/b.rs` and `src/a/b/mod.rs` are `a::b`.
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let mut m: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if matches!(m.last().map(String::as_str), Some("mod" | "lib" | "main")) {
        m.pop();
    }
    m
}

fn ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The segments of the path at the start of `rest` (`a::b::c`), and what follows it.
fn segments(mut rest: &str) -> (Vec<String>, &str) {
    let mut segs = Vec::new();
    loop {
        let n = rest.find(|c: char| !ident(c)).unwrap_or(rest.len());
        if n == 0 {
            break;
        }
        segs.push(rest[..n].to_string());
        rest = &rest[n..];
        match rest.strip_prefix("::") {
            Some(r) => rest = r.trim_start(),
            None => break,
        }
    }
    (segs, rest)
}

/// A use tree `prefix::{a, b::c, d::{e, f}}` expanded into its paths.
fn expand(prefix: Vec<String>, rest: &str, out: &mut Vec<Vec<String>>) {
    let Some(inner) = rest.strip_prefix('{') else {
        out.push(prefix);
        return;
    };
    let (mut depth, mut start) = (0, 0);
    for (i, c) in inner.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth > 0 => depth -= 1,
            ',' | '}' if depth == 0 => {
                let item = inner[start..i].trim();
                if !item.is_empty() {
                    let (segs, tail) = segments(item);
                    let mut p = prefix.clone();
                    p.extend(segs.into_iter().filter(|s| s != "self"));
                    expand(p, tail.trim_start(), out);
                }
                if c == '}' {
                    return;
                }
                start = i + 1;
            }
            _ => {}
        }
    }
}

/// Paths in `code` that start with `crate`, `super` or `self`, as segments (use trees
/// expanded).
fn paths(code: &str) -> Vec<(String, Vec<String>)> {
    let mut out = Vec::new();
    let b = code.as_bytes();
    for start in ["crate::", "super::", "self::"] {
        let mut from = 0;
        while let Some(i) = code[from..].find(start) {
            let i = from + i;
            from = i + start.len();
            if i > 0 && ident(b[i - 1] as char) {
                continue;
            }
            let (segs, rest) = segments(&code[i + start.len()..]);
            let mut all = Vec::new();
            expand(segs, rest, &mut all);
            let kind = start.trim_end_matches("::").to_string();
            out.extend(all.into_iter().map(|p| (kind.clone(), p)));
        }
    }
    out
}

/// File-to-file imports of the crate below `src`, including a module's re-exports of its
/// children (`pub use child::...`).
fn import_graph(src: &Path) -> BTreeMap<PathBuf, BTreeSet<PathBuf>> {
    let files = sources(src);
    let modules: BTreeMap<Vec<String>, PathBuf> = files
        .iter()
        .map(|f| (module_of(src, f), f.clone()))
        .collect();
    let resolve = |segs: &[String]| {
        (0..=segs.len())
            .rev()
            .find_map(|k| modules.get(&segs[..k]).cloned())
    };
    let mut graph = BTreeMap::new();
    for f in &files {
        let text = code(&std::fs::read_to_string(f).unwrap());
        let me = module_of(src, f);
        let mut to = BTreeSet::new();
        for (kind, segs) in paths(&text) {
            let mut base = match kind.as_str() {
                "crate" => Vec::new(),
                "super" => me[..me.len().saturating_sub(1)].to_vec(),
                _ => me.clone(),
            };
            let mut segs = segs.as_slice();
            while segs.first().is_some_and(|s| s == "super") {
                base.pop();
                segs = &segs[1..];
            }
            base.extend(segs.iter().cloned());
            if let Some(t) = resolve(&base) {
                to.insert(t);
            }
        }
        for line in text.lines() {
            let l = line.trim_start().trim_start_matches("pub ");
            if let Some(rest) = l.strip_prefix("use ") {
                let first: String = rest.chars().take_while(|c| ident(*c)).collect();
                let mut child = me.clone();
                child.push(first);
                if let Some(t) = modules.get(&child) {
                    to.insert(t.clone());
                }
            }
        }
        to.remove(f);
        graph.insert(f.clone(), to);
    }
    graph
}

/// The strongly connected components with more than one file (Tarjan).
fn cycles(g: &BTreeMap<PathBuf, BTreeSet<PathBuf>>) -> Vec<Vec<PathBuf>> {
    struct T<'a> {
        g: &'a BTreeMap<PathBuf, BTreeSet<PathBuf>>,
        index: BTreeMap<&'a PathBuf, usize>,
        low: BTreeMap<&'a PathBuf, usize>,
        stack: Vec<&'a PathBuf>,
        on: BTreeSet<&'a PathBuf>,
        out: Vec<Vec<PathBuf>>,
    }
    fn visit<'a>(t: &mut T<'a>, v: &'a PathBuf) {
        let n = t.index.len();
        t.index.insert(v, n);
        t.low.insert(v, n);
        t.stack.push(v);
        t.on.insert(v);
        for w in &t.g[v] {
            if !t.index.contains_key(w) {
                visit(t, w);
                let lw = t.low[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if t.on.contains(w) {
                let iw = t.index[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if t.low[v] == t.index[v] {
            let mut scc = Vec::new();
            loop {
                let w = t.stack.pop().unwrap();
                t.on.remove(w);
                scc.push(w.clone());
                if w == v {
                    break;
                }
            }
            if scc.len() > 1 {
                t.out.push(scc);
            }
        }
    }
    let mut t = T {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in g.keys() {
        if !t.index.contains_key(v) {
            visit(&mut t, v);
        }
    }
    t.out
}

#[test]
fn no_source_file_imports_itself_through_others() {
    let src = root().join("src");
    let g = import_graph(&src);
    assert!(g.len() > 50, "{} files", g.len());
    // The graph sees what it should: use trees, and facades re-exporting their children.
    let edge = |a: &str, b: &str| g[&src.join(a)].contains(&src.join(b));
    assert!(edge("pipeline/configurations.rs", "pipeline/decode.rs"));
    assert!(edge("pipeline/calibrate.rs", "register/mod.rs"));
    assert!(edge("register/mod.rs", "register/estimate.rs"));
    let c = cycles(&g);
    assert!(c.is_empty(), "import cycles: {c:#?}");
    // And it finds a cycle when there is one.
    let mut bad = g.clone();
    bad.get_mut(&src.join("register/estimate.rs"))
        .unwrap()
        .insert(src.join("pipeline/calibrate.rs"));
    assert_eq!(cycles(&bad).len(), 1);
}

#[test]
fn only_the_commands_see_the_whole_config() {
    let src = root().join("src");
    let mut seen = Vec::new();
    for f in sources(&src) {
        let rel = f.strip_prefix(&src).unwrap();
        if rel.starts_with("commands") || rel.starts_with("config") || rel == Path::new("main.rs") {
            continue;
        }
        let text = code(&std::fs::read_to_string(&f).unwrap());
        let whole = paths(&text).iter().any(|(kind, p)| {
            kind == "crate" && p.len() == 2 && p[0] == "config" && p[1] == "Config"
        });
        if whole {
            seen.push(rel.to_path_buf());
        }
    }
    assert!(
        seen.is_empty(),
        "modules below the commands use Config: {seen:?}"
    );
}

#[test]
fn the_drivers_never_import_hydra() {
    let drivers = root().join("drivers");
    let manifest = std::fs::read_to_string(drivers.join("Cargo.toml")).unwrap();
    assert!(
        !manifest.contains("hydra"),
        "drivers/Cargo.toml names hydra"
    );
    for f in sources(&drivers.join("src")) {
        let text = code(&std::fs::read_to_string(&f).unwrap());
        assert!(!text.contains("hydra::"), "{} imports hydra", f.display());
    }
}
