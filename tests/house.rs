//! The shape of src/, held as a test: no file over 800 lines of code, no
//! function over 120 lines, no import cycle between files, config.rs not
//! reaching into can/, and no tracked file that points at what a clone
//! does not have (the first contract's file, the tracker's numbers).
//!
//! What counts, and how it is read (as text: the crate is not compiled
//! here, so the rules are kept simple enough to read exactly):
//! - A file's code is its lines up to a top-level `#[cfg(test)]` followed
//!   by `mod …`; the unit tests after it do not count.
//! - A function runs from the line of its `fn` to the line of its closing
//!   brace, comments and string literals blanked first.
//! - An arrow goes from file A to file B when A names an item of B's
//!   module in a `use` (`pub use` included) or in a path (`crate::…`,
//!   `super::…`). A name that a module re-exports (`pub use x::Y`) is
//!   followed to the file that defines it. `mod` declarations are not
//!   arrows. A cycle is a set of files each reachable from every other.
//!
//! `cargo test --test house -- --nocapture` prints the module graph (every
//! file and the files it imports from).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const MAX_FILE_LINES: usize = 800;
const MAX_FN_LINES: usize = 120;

/// One source file of src/, read.
struct File {
    /// The path from the repository's root, e.g. `src/can/route.rs`.
    rel: String,
    /// Its module path, e.g. `["can", "route"]`; `[]` for lib.rs and main.rs.
    module: Vec<String>,
    /// The code before its test module, comments and strings blanked.
    code: String,
    /// The same lines as written (for the comment checks).
    raw: String,
}

fn src_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            src_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

fn module_of(rel: &str) -> Vec<String> {
    let inner = rel.trim_start_matches("src/").trim_end_matches(".rs");
    let mut parts: Vec<String> = inner.split('/').map(str::to_owned).collect();
    if matches!(parts.last().map(String::as_str), Some("mod" | "lib" | "main")) {
        parts.pop();
    }
    parts
}

/// The lines before a top-level `#[cfg(test)]` that opens a module.
fn without_tests(text: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let end = (0..lines.len())
        .find(|&i| {
            lines[i].trim_end() == "#[cfg(test)]"
                && lines[i + 1..]
                    .iter()
                    .find(|l| !l.trim_start().starts_with("#["))
                    .is_some_and(|l| l.starts_with("mod ") || l.starts_with("pub mod "))
        })
        .unwrap_or(lines.len());
    lines[..end].iter().map(|l| format!("{l}\n")).collect()
}

/// `text` with comments, string and character literals replaced by spaces
/// (newlines kept), so that braces and paths are the code's own.
fn blank(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let keep = |ch: char| if ch == '\n' { '\n' } else { ' ' };
    let mut i = 0;
    while i < c.len() {
        if c[i] == '/' && c.get(i + 1) == Some(&'/') {
            while i < c.len() && c[i] != '\n' {
                out.push(' ');
                i += 1;
            }
        } else if c[i] == '/' && c.get(i + 1) == Some(&'*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(keep(c[i]));
                    i += 1;
                }
            }
        } else if c[i] == 'r'
            && (c.get(i + 1) == Some(&'#') || c.get(i + 1) == Some(&'"'))
            && !ident_char(c.get(i.wrapping_sub(1)))
        {
            let hashes = c[i + 1..].iter().take_while(|&&h| h == '#').count();
            if c.get(i + 1 + hashes) != Some(&'"') {
                out.push(c[i]);
                i += 1;
                continue;
            }
            let close: String = std::iter::once('"').chain(std::iter::repeat_n('#', hashes)).collect();
            let start = i + 2 + hashes;
            let rest: String = c[start..].iter().collect();
            let len = rest.find(&close).map(|n| rest[..n].chars().count()).unwrap_or(c.len() - start);
            for &ch in &c[i..(start + len + close.len()).min(c.len())] {
                out.push(keep(ch));
            }
            i = start + len + close.len();
        } else if c[i] == '"' {
            out.push(' ');
            i += 1;
            while i < c.len() && c[i] != '"' {
                if c[i] == '\\' {
                    out.push(' ');
                    i += 1;
                }
                if i < c.len() {
                    out.push(keep(c[i]));
                    i += 1;
                }
            }
            out.push(' ');
            i += 1;
        } else if c[i] == '\'' {
            // A character literal ('x', '\n', '\u{…}'), not a lifetime.
            let len = if c.get(i + 1) == Some(&'\\') {
                c[i + 2..].iter().position(|&ch| ch == '\'').map(|n| n + 3)
            } else if c.get(i + 2) == Some(&'\'') {
                Some(3)
            } else {
                None
            };
            match len {
                Some(n) => {
                    out.extend(std::iter::repeat_n(' ', n));
                    i += n;
                }
                None => {
                    out.push('\'');
                    i += 1;
                }
            }
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

fn ident_char(c: Option<&char>) -> bool {
    c.is_some_and(|c| c.is_alphanumeric() || *c == '_')
}

fn read_files() -> Vec<File> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut paths = Vec::new();
    src_files(&root.join("src"), &mut paths);
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            let text = std::fs::read_to_string(p).unwrap();
            let raw = without_tests(&text);
            File { module: module_of(&rel), code: blank(&raw), raw, rel }
        })
        .collect()
}

/// Every `fn` of `code` with its name, first line and length in lines.
fn functions(code: &str) -> Vec<(String, usize, usize)> {
    let bytes = code.as_bytes();
    let line_at = |pos: usize| code[..pos].matches('\n').count() + 1;
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(n) = code[from..].find("fn ") {
        let at = from + n;
        from = at + 3;
        if at > 0 && (bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_') {
            continue;
        }
        let name: String =
            code[at + 3..].trim_start().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
        if name.is_empty() {
            continue; // `fn(` in a type
        }
        // The body's `{`, or a `;` first for a declaration without one.
        let mut depth = 0i32;
        let mut open = None;
        for (k, &b) in bytes.iter().enumerate().skip(at) {
            match b {
                b'(' | b'[' => depth += 1,
                b')' | b']' => depth -= 1,
                b';' if depth == 0 => break,
                b'{' if depth == 0 => {
                    open = Some(k);
                    break;
                }
                _ => {}
            }
        }
        let Some(open) = open else { continue };
        let mut level = 0i32;
        let close = bytes[open..]
            .iter()
            .position(|&b| {
                level += match b {
                    b'{' => 1,
                    b'}' => -1,
                    _ => 0,
                };
                level == 0
            })
            .map(|k| open + k)
            .unwrap_or(bytes.len() - 1);
        out.push((name, line_at(at), line_at(close) - line_at(at) + 1));
    }
    out
}

/// The paths of one `use` tree (`a::{b, c::{d as e}, self}` gives `a::b`,
/// `a::c::d`, `a`), each as its segments.
fn expand_use(tree: &str) -> Vec<Vec<String>> {
    fn parse(s: &[char], i: &mut usize, prefix: &[String], out: &mut Vec<Vec<String>>) {
        let mut path = prefix.to_vec();
        let mut word = String::new();
        let push_word = |path: &mut Vec<String>, word: &mut String| {
            let w = std::mem::take(word);
            if !w.is_empty() && w != "self" {
                path.push(w);
            }
        };
        while *i < s.len() {
            let c = s[*i];
            *i += 1;
            match c {
                '{' => {
                    push_word(&mut path, &mut word);
                    loop {
                        parse(s, i, &path, out);
                        if *i >= s.len() || s[*i - 1] == '}' {
                            break;
                        }
                    }
                    path.clear(); // consumed by the group
                }
                ',' | '}' => {
                    push_word(&mut path, &mut word);
                    if !path.is_empty() {
                        out.push(path);
                    }
                    return;
                }
                ':' => push_word(&mut path, &mut word),
                c if c.is_whitespace() => {
                    // `x as y`: the alias names nothing new.
                    let rest: String = s[*i..].iter().collect();
                    if let Some(after) = rest.trim_start().strip_prefix("as ") {
                        let alias_len = after
                            .trim_start()
                            .chars()
                            .take_while(|c| c.is_alphanumeric() || *c == '_')
                            .count();
                        let skip =
                            rest.len() - after.len() + (after.len() - after.trim_start().len()) + alias_len;
                        *i += rest[..skip].chars().count();
                    }
                }
                c => word.push(c),
            }
        }
        push_word(&mut path, &mut word);
        if !path.is_empty() {
            out.push(path);
        }
    }
    let s: Vec<char> = tree.trim().trim_start_matches("::").chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    parse(&s, &mut i, &[], &mut out);
    out
}

/// Every `use` of `code`: its paths and whether it is `pub` (a re-export).
fn uses(code: &str) -> Vec<(bool, Vec<Vec<String>>)> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(n) = code[from..].find("use ") {
        let at = from + n;
        from = at + 4;
        let before = code[..at].trim_end();
        if at > 0 && ident_char(code[..at].chars().last().as_ref()) {
            continue;
        }
        let Some(end) = code[at..].find(';') else { break };
        let public = before.ends_with("pub") || before.ends_with(')') && before.contains("pub(");
        out.push((public, expand_use(&code[at + 4..at + end])));
    }
    out
}

/// Paths written in the code itself: `crate::a::b`, `super::c`, `self::d`.
fn inline_paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for head in ["crate::", "super::", "self::"] {
        let mut from = 0;
        while let Some(n) = code[from..].find(head) {
            let at = from + n;
            from = at + head.len();
            if at > 0 && (ident_char(code[..at].chars().last().as_ref()) || code[..at].ends_with("::")) {
                continue;
            }
            let path: String =
                code[at..].chars().take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':').collect();
            out.push(path.split("::").filter(|s| !s.is_empty()).map(str::to_owned).collect());
        }
    }
    out
}

struct House {
    files: Vec<File>,
    /// Module path to the index of its file.
    by_module: BTreeMap<Vec<String>, usize>,
    /// Per module, the names it re-exports and the paths they stand for.
    reexports: BTreeMap<Vec<String>, BTreeMap<String, Vec<String>>>,
}

impl House {
    fn new(files: Vec<File>) -> House {
        let by_module = files
            .iter()
            .enumerate()
            .filter(|(_, f)| f.rel != "src/main.rs")
            .map(|(i, f)| (f.module.clone(), i))
            .collect();
        let mut house = House { files, by_module, reexports: BTreeMap::new() };
        for i in 0..house.files.len() {
            let module = house.files[i].module.clone();
            let mut names = BTreeMap::new();
            for (public, paths) in uses(&house.files[i].code) {
                for path in paths.into_iter().filter(|_| public) {
                    if let Some(abs) = house.absolute(&module, &path) {
                        names.insert(abs.last().unwrap().clone(), abs);
                    }
                }
            }
            house.reexports.insert(module, names);
        }
        house
    }

    /// `path` as written in `module`, made absolute; `None` outside the crate.
    fn absolute(&self, module: &[String], path: &[String]) -> Option<Vec<String>> {
        let (first, rest) = path.split_first()?;
        let mut base: Vec<String> = match first.as_str() {
            "crate" | "epb_estimator" => vec![],
            "super" => module[..module.len().saturating_sub(1)].to_vec(),
            "self" => module.to_vec(),
            child => {
                let mut m = module.to_vec();
                m.push(child.to_owned());
                if !self.by_module.contains_key(&m) {
                    return None; // std or another crate
                }
                return Some([m, rest.to_vec()].concat());
            }
        };
        let mut rest = rest;
        while rest.first().map(String::as_str) == Some("super") {
            base.pop();
            rest = &rest[1..];
        }
        Some([base, rest.to_vec()].concat())
    }

    /// The file that defines what the absolute `path` names.
    fn file_of(&self, path: &[String], depth: usize) -> Option<usize> {
        let k = (0..=path.len()).rev().find(|&k| self.by_module.contains_key(&path[..k]))?;
        let module = &path[..k];
        if let Some(name) = path.get(k)
            && depth < 8
            && let Some(target) = self.reexports.get(module).and_then(|r| r.get(name))
            && target.as_slice() != path
        {
            return self.file_of(target, depth + 1).or(self.by_module.get(module).copied());
        }
        self.by_module.get(module).copied()
    }

    /// Per file, the files it imports from and the names that tie them.
    fn arrows(&self) -> Vec<BTreeMap<usize, BTreeSet<String>>> {
        self.files
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let mut to: BTreeMap<usize, BTreeSet<String>> = BTreeMap::new();
                let paths = uses(&f.code).into_iter().flat_map(|(_, p)| p).chain(inline_paths(&f.code));
                for path in paths {
                    let Some(abs) = self.absolute(&f.module, &path) else { continue };
                    if let Some(j) = self.file_of(&abs, 0).filter(|&j| j != i) {
                        to.entry(j).or_default().insert(abs.join("::"));
                    }
                }
                to
            })
            .collect()
    }
}

/// The strongly connected components of more than one file (Tarjan).
fn cycles(arrows: &[BTreeMap<usize, BTreeSet<String>>]) -> Vec<Vec<usize>> {
    struct T<'a> {
        arrows: &'a [BTreeMap<usize, BTreeSet<String>>],
        index: Vec<Option<usize>>,
        low: Vec<usize>,
        on: Vec<bool>,
        stack: Vec<usize>,
        next: usize,
        out: Vec<Vec<usize>>,
    }
    fn visit(t: &mut T, v: usize) {
        t.index[v] = Some(t.next);
        t.low[v] = t.next;
        t.next += 1;
        t.stack.push(v);
        t.on[v] = true;
        for &w in t.arrows[v].keys() {
            match t.index[w] {
                None => {
                    visit(t, w);
                    t.low[v] = t.low[v].min(t.low[w]);
                }
                Some(iw) if t.on[w] => t.low[v] = t.low[v].min(iw),
                _ => {}
            }
        }
        if Some(t.low[v]) == t.index[v] {
            let mut scc = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on[w] = false;
                scc.push(w);
                if w == v {
                    break;
                }
            }
            if scc.len() > 1 {
                t.out.push(scc);
            }
        }
    }
    let n = arrows.len();
    let mut t = T {
        arrows,
        index: vec![None; n],
        low: vec![0; n],
        on: vec![false; n],
        stack: vec![],
        next: 0,
        out: vec![],
    };
    for v in 0..n {
        if t.index[v].is_none() {
            visit(&mut t, v);
        }
    }
    t.out
}

#[test]
fn no_file_of_src_has_more_than_800_lines_of_code() {
    let long: Vec<String> = read_files()
        .iter()
        .map(|f| (f.rel.clone(), f.raw.lines().count()))
        .filter(|(_, n)| *n > MAX_FILE_LINES)
        .map(|(rel, n)| format!("{rel}: {n} lines of code"))
        .collect();
    assert!(long.is_empty(), "over {MAX_FILE_LINES} lines:\n{}", long.join("\n"));
}

#[test]
fn no_function_of_src_has_more_than_120_lines() {
    let mut long = Vec::new();
    for f in read_files() {
        for (name, line, len) in functions(&f.code) {
            if len > MAX_FN_LINES {
                long.push(format!("{}:{line}: fn {name}: {len} lines", f.rel));
            }
        }
    }
    assert!(long.is_empty(), "over {MAX_FN_LINES} lines:\n{}", long.join("\n"));
}

#[test]
fn no_import_cycle_between_files_of_src() {
    let house = House::new(read_files());
    let arrows = house.arrows();
    println!("the module graph (file -> the files it imports from):");
    for (i, to) in arrows.iter().enumerate() {
        let names: Vec<&str> = to.keys().map(|&j| house.files[j].rel.as_str()).collect();
        println!(
            "  {} -> {}",
            house.files[i].rel,
            if names.is_empty() { "-".to_owned() } else { names.join(", ") }
        );
    }
    let found = cycles(&arrows);
    let text: Vec<String> = found
        .iter()
        .map(|scc| {
            let mut lines = vec![format!(
                "a cycle of {} files: {}",
                scc.len(),
                scc.iter().map(|&i| house.files[i].rel.as_str()).collect::<Vec<_>>().join(", ")
            )];
            for &a in scc {
                for (b, names) in &arrows[a] {
                    if scc.contains(b) {
                        let names: Vec<&str> = names.iter().map(String::as_str).collect();
                        lines.push(format!(
                            "  {} -> {}: {}",
                            house.files[a].rel,
                            house.files[*b].rel,
                            names.join(", ")
                        ));
                    }
                }
            }
            lines.join("\n")
        })
        .collect();
    assert!(found.is_empty(), "{}", text.join("\n"));
}

#[test]
fn the_configuration_does_not_import_from_can() {
    let house = House::new(read_files());
    let arrows = house.arrows();
    let config = house.files.iter().position(|f| f.rel == "src/config.rs").unwrap();
    let into_can: Vec<&str> = arrows[config]
        .keys()
        .map(|&j| house.files[j].rel.as_str())
        .filter(|rel| rel.starts_with("src/can/"))
        .collect();
    assert!(into_can.is_empty(), "src/config.rs imports from {}", into_can.join(", "));
}

#[test]
fn no_file_names_a_file_outside_the_repository_or_an_issue_number() {
    // Every tracked text file, not only src/: scripts, tests, docs and the
    // unit are read by the next maintainer too. This file names the
    // patterns, so it is left out.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let listed = std::process::Command::new("git")
        .args(["ls-files", "-z"])
        .current_dir(root)
        .output()
        .expect("git ls-files: this test reads the tracked files");
    assert!(listed.status.success(), "git ls-files failed in {}", root.display());
    let mut found = Vec::new();
    let mut read = 0;
    for rel in String::from_utf8_lossy(&listed.stdout).split('\0').filter(|r| !r.is_empty()) {
        if rel == "tests/house.rs" {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(root.join(rel)) else { continue };
        read += 1;
        for (n, line) in text.lines().enumerate() {
            if names_outside_or_issue(line) {
                found.push(format!("{rel}:{}: {}", n + 1, line.trim()));
            }
        }
    }
    assert!(read > 100, "only {read} tracked text files read");
    assert!(found.is_empty(), "references a clone cannot follow:\n{}", found.join("\n"));
}

/// True if `line` names SPEC.md, ../shared or an issue by number.
fn names_outside_or_issue(line: &str) -> bool {
    let lower = line.to_lowercase();
    let issue = lower.match_indices("issue").any(|(at, _)| {
        let word_start = !lower[..at].ends_with(|c: char| c.is_alphanumeric());
        let rest = lower[at + 5..].trim_start_matches(['s', ' ', '#']);
        word_start && rest.starts_with(|c: char| c.is_ascii_digit())
    });
    line.contains("SPEC.md") || line.contains("../shared") || issue
}

/// The readers above, on small cases with known answers.
mod readers {
    use super::*;

    #[test]
    fn issue_numbers_and_outside_files_are_found() {
        for yes in ["(issue 12 item 3)", "Issues #4", "see SPEC.md", "../shared/MODEL.md", "issue#7"] {
            assert!(names_outside_or_issue(yes), "{yes}");
        }
        for no in ["an issue number", "the issue is the delay", "tissue 3 mm"] {
            assert!(!names_outside_or_issue(no), "{no}");
        }
    }

    #[test]
    fn a_use_tree_expands_to_its_paths() {
        let paths = expand_use("crate::can::{codec::{dbc::X, layout as l}, route::Route as R, self}");
        let text: Vec<String> = paths.iter().map(|p| p.join("::")).collect();
        assert_eq!(
            text,
            [
                "crate::can::codec::dbc::X",
                "crate::can::codec::layout",
                "crate::can::route::Route",
                "crate::can"
            ]
        );
    }

    #[test]
    fn function_lengths_count_from_fn_to_its_closing_brace() {
        let code = blank(
            "fn a() {\n    let s = \"}\";\n    // }\n}\nfn b(x: fn(u8)) -> u8 { 1 }\ntrait T { fn c(&self); }\n",
        );
        assert_eq!(functions(&code), [("a".to_owned(), 1, 4), ("b".to_owned(), 5, 1)]);
    }

    #[test]
    fn the_test_module_is_left_out() {
        let code = without_tests("fn a() {}\n#[cfg(test)]\nmod tests {\n    fn b() {}\n}\n");
        assert_eq!(code, "fn a() {}\n");
    }

    #[test]
    fn a_cycle_of_two_files_through_a_reexport_is_found() {
        let file = |rel: &str, text: &str| File {
            rel: rel.into(),
            module: module_of(rel),
            code: blank(text),
            raw: text.into(),
        };
        let house = House::new(vec![
            file("src/lib.rs", "pub mod a;\n"),
            file("src/a/mod.rs", "mod x;\nmod y;\npub use x::X;\n"),
            file("src/a/x.rs", "use super::y::Y;\npub struct X;\n"),
            file("src/a/y.rs", "pub struct Y(crate::a::X);\n"),
        ]);
        let arrows = house.arrows();
        let found = cycles(&arrows);
        assert_eq!(found.len(), 1);
        let mut names: Vec<&str> = found[0].iter().map(|&i| house.files[i].rel.as_str()).collect();
        names.sort();
        assert_eq!(names, ["src/a/x.rs", "src/a/y.rs"]);
    }
}
