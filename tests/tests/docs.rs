//! The repository documents itself: anyone who clones it alone (without the folder it was
//! developed beside) finds every file the README and the design notes point to.

use std::path::{Path, PathBuf};

fn repository() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the repository")
        .to_path_buf()
}

/// The targets of a Markdown text's inline links, `[text](target)`, without any `#anchor`.
fn link_targets(markdown: &str) -> Vec<String> {
    let mut targets = Vec::new();
    let mut rest = markdown;
    while let Some(at) = rest.find("](") {
        rest = &rest[at + 2..];
        if let Some(end) = rest.find(')') {
            let target = rest[..end].split('#').next().unwrap_or("").trim();
            if !target.is_empty() {
                targets.push(target.to_owned());
            }
            rest = &rest[end..];
        }
    }
    targets
}

#[test]
fn the_readme_and_design_notes_point_only_inside_the_repository() {
    let root = repository();
    for doc in [
        "README.md",
        "DESIGN.md",
        "RESULTS.md",
        "BENCHMARKS.md",
        "data/README.md",
    ] {
        let text = std::fs::read_to_string(root.join(doc)).unwrap_or_else(|e| panic!("{doc}: {e}"));
        for (n, line) in text.lines().enumerate() {
            assert!(
                !line.contains("../"),
                "{doc}:{}: points outside the repository: {line}",
                n + 1
            );
        }
        let base = root.join(doc).parent().expect("a folder").to_path_buf();
        for target in link_targets(&text) {
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            assert!(
                base.join(&target).exists(),
                "{doc} links to {target}, which is not in the repository"
            );
        }
    }
}

#[test]
fn link_targets_finds_inline_links_and_drops_anchors() {
    assert_eq!(
        link_targets("see [`DESIGN.md`](DESIGN.md#layout) and [x](data/README.md), not [y]"),
        ["DESIGN.md", "data/README.md"]
    );
}
