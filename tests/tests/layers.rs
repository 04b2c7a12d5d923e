//! `saner-native` is layered as the README's Layout section lists it: each top-level module
//! imports only modules of lower layers, and command-line flag structs live only in `cli`, so
//! every subsystem is driven by plain settings types and could become its own crate.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the repository")
        .to_path_buf()
}

/// The README's layer list: layer number by module name.
fn layers(readme: &str) -> BTreeMap<String, usize> {
    let start = readme
        .find("Layers of `saner-native`")
        .expect("the README's Layout section lists the layers of saner-native");
    let mut layers = BTreeMap::new();
    let mut seen_item = false;
    for line in readme[start..].lines().skip(1) {
        let Some((number, rest)) = line.split_once(". ") else {
            if seen_item && line.trim().is_empty() {
                break;
            }
            continue;
        };
        let Ok(layer) = number.trim().parse::<usize>() else {
            continue;
        };
        seen_item = true;
        // The names before the first colon, each in backticks.
        let names = rest.split(':').next().unwrap_or("");
        for name in names.split('`').skip(1).step_by(2) {
            assert!(
                layers.insert(name.to_owned(), layer).is_none(),
                "{name} is listed twice"
            );
        }
    }
    layers
}

/// Every `.rs` file under `path` (or `path` itself).
fn rust_files(path: &Path) -> Vec<PathBuf> {
    if path.is_file() {
        return vec![path.to_owned()];
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(path).expect("a readable source folder") {
        let entry = entry.expect("a readable folder entry").path();
        if entry.is_dir() {
            files.extend(rust_files(&entry));
        } else if entry.extension().is_some_and(|e| e == "rs") {
            files.push(entry);
        }
    }
    files.sort();
    files
}

/// The top-level modules of the crate rooted at `src`: its folders and files but the roots.
fn top_level_modules(src: &Path) -> BTreeMap<String, PathBuf> {
    std::fs::read_dir(src)
        .expect("native/src is readable")
        .map(|e| e.expect("a readable folder entry").path())
        .filter_map(|p| {
            let name = p.file_stem()?.to_str()?.to_owned();
            let module = p.is_dir() || p.extension().is_some_and(|e| e == "rs");
            (module && name != "lib" && name != "main").then_some((name, p))
        })
        .collect()
}

/// Source with comments and string literals blanked, so that a path in a doc comment or a
/// message is not taken for an import.
fn code_only(source: &str) -> String {
    let mut out = String::with_capacity(source.len());
    let mut chars = source.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '/' if chars.peek() == Some(&'/') => {
                for c in chars.by_ref() {
                    if c == '\n' {
                        out.push('\n');
                        break;
                    }
                }
            }
            // A character literal ('"', '\'', 'x'), not a lifetime: kept out of the string
            // reader, whose quote it would otherwise open.
            '\'' if chars.peek() == Some(&'\\') => {
                for c in chars.by_ref() {
                    if c == '\'' {
                        break;
                    }
                }
                out.push_str("' '");
            }
            '\'' if chars.clone().nth(1) == Some('\'') => {
                chars.nth(1);
                out.push_str("' '");
            }
            // A raw string, r"..." or r#"..."#: no escapes, ends at the quote and its hashes.
            'r' if matches!(chars.peek(), Some('"' | '#'))
                && !out.ends_with(|p: char| p.is_alphanumeric() || p == '_') =>
            {
                let mut hashes = 0;
                while chars.peek() == Some(&'#') {
                    chars.next();
                    hashes += 1;
                }
                if chars.peek() != Some(&'"') {
                    out.push('r');
                    out.push_str(&"#".repeat(hashes));
                    continue;
                }
                chars.next();
                let closing: String = std::iter::once('"')
                    .chain(std::iter::repeat_n('#', hashes))
                    .collect();
                let mut body = String::new();
                for c in chars.by_ref() {
                    body.push(c);
                    if body.ends_with(&closing) {
                        break;
                    }
                }
                out.extend(body.chars().filter(|&c| c == '\n'));
                out.push_str("\"\"");
            }
            '"' => {
                let mut escaped = false;
                for c in chars.by_ref() {
                    if c == '\n' {
                        out.push('\n');
                    }
                    if escaped {
                        escaped = false;
                    } else if c == '\\' {
                        escaped = true;
                    } else if c == '"' {
                        break;
                    }
                }
                out.push_str("\"\"");
            }
            _ => out.push(c),
        }
    }
    out
}

/// The top-level modules `code` names through `crate::`: `crate::a::..` and each first name
/// in a `crate::{a, b::c}` group.
fn crate_references(code: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut rest = code;
    while let Some(at) = rest.find("crate::") {
        let before = rest[..at].chars().last();
        rest = &rest[at + "crate::".len()..];
        // `saner_crate::` or `$crate::` are not this crate's root.
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            // The group's items, split at its own commas, not its nested groups'.
            let mut depth = 0;
            let mut items = vec![String::new()];
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        items.push(String::new());
                        continue;
                    }
                    _ => {}
                }
                if let Some(item) = items.last_mut() {
                    item.push(c);
                }
            }
            for item in items {
                let name: String = item
                    .trim_start()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    names.push(name);
                }
            }
        } else {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            names.push(name);
        }
    }
    names
}

#[test]
fn the_reference_reader_finds_paths_and_groups_and_skips_comments_and_strings() {
    let code = code_only(
        "use crate::sim::task::Task;\nuse crate::{agent, store::labels::{self, read}, robot};\n\
         // crate::cli in a comment\nlet s = \"crate::link in a string\";\nx = saner_crate::ros2::y;\n",
    );
    assert_eq!(crate_references(&code), ["sim", "agent", "store", "robot"]);
}

#[test]
fn character_literals_and_raw_strings_do_not_hide_the_code_after_them() {
    let code = code_only(
        "let q = '\"'; use crate::sim::Task;\nlet e = '\\''; use crate::store::x;\n\
         let j = r#\"{\"crate::cli\": 1}\"#; use crate::robot::Arm;\nfn f<'a>(x: &'a str) { crate::clock::unix_ns(); }\n",
    );
    assert_eq!(crate_references(&code), ["sim", "store", "robot", "clock"]);
}

#[test]
fn every_top_level_module_imports_only_lower_layers() {
    let root = repository();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let layers = layers(&readme);
    let src = root.join("native/src");
    let modules = top_level_modules(&src);
    let listed: Vec<&String> = layers.keys().collect();
    let present: Vec<&String> = modules.keys().collect();
    assert_eq!(
        present, listed,
        "the README's layer list and native/src's top-level modules differ"
    );
    let mut violations = Vec::new();
    for (module, path) in &modules {
        let own = layers[module];
        for file in rust_files(path) {
            let code = code_only(&std::fs::read_to_string(&file).unwrap());
            for name in crate_references(&code) {
                let Some(&layer) = layers.get(&name) else {
                    continue;
                };
                if name != *module && layer <= own {
                    violations.push(format!(
                        "{} (layer {own}) imports {name} (layer {layer})",
                        file.strip_prefix(&root).unwrap().display()
                    ));
                }
            }
        }
    }
    assert!(
        violations.is_empty(),
        "imports against the layers:\n{}",
        violations.join("\n")
    );
}

#[test]
fn flag_structs_live_only_in_the_command_line_module() {
    let root = repository();
    let src = root.join("native/src");
    let mut found = Vec::new();
    for (module, path) in top_level_modules(&src) {
        if module == "cli" {
            continue;
        }
        for file in rust_files(&path) {
            let code = code_only(&std::fs::read_to_string(&file).unwrap());
            for line in code.lines().filter(|l| l.trim_start().starts_with("#[derive(")) {
                let derives = line.replace(' ', "");
                if ["Args", "Parser", "Subcommand"]
                    .iter()
                    .any(|d| derives.split([',', '(', ')']).any(|w| w == *d))
                {
                    found.push(format!(
                        "{}: {}",
                        file.strip_prefix(&root).unwrap().display(),
                        line.trim()
                    ));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "command-line flag structs outside native/src/cli (subsystems take plain settings types):\n{}",
        found.join("\n")
    );
}

/// A source file over this many lines says in its first five why it stays whole.
const LONG_FILE: usize = 700;

#[test]
fn a_long_source_file_says_why_it_stays_whole() {
    let root = repository();
    let mut unexplained = Vec::new();
    for dir in ["shared/src", "native/src", "web/src"] {
        for file in rust_files(&root.join(dir)) {
            let text = std::fs::read_to_string(&file).unwrap();
            if text.lines().count() <= LONG_FILE {
                continue;
            }
            let explained = text
                .lines()
                .take(5)
                .any(|l| l.trim_start().starts_with("//") && l.contains("Kept whole:"));
            if !explained {
                unexplained.push(format!(
                    "{} ({} lines)",
                    file.strip_prefix(&root).unwrap().display(),
                    text.lines().count()
                ));
            }
        }
    }
    assert!(
        unexplained.is_empty(),
        "files over {LONG_FILE} lines without a \"Kept whole:\" comment in their first five lines:\n{}",
        unexplained.join("\n")
    );
}
