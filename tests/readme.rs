//! The README and the docs cannot drift from the program or from each other: every config key
//! is documented, every subcommand they show exists, and every link between them resolves.

use std::path::{Path, PathBuf};

const GUIDE: &str = include_str!("../docs/guide.md");

/// The README and every page under docs/ (a page added later is checked without being named).
fn pages() -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut pages = vec![root.join("README.md"), root.join("ARCHITECTURE.md")];
    let mut dirs = vec![root.join("docs")];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path);
            } else if path.extension().is_some_and(|e| e == "md") {
                pages.push(path);
            }
        }
    }
    pages.sort();
    pages.into_iter().map(|p| (p.clone(), std::fs::read_to_string(&p).unwrap())).collect()
}

/// GitHub's anchor for a heading: lower case, spaces to hyphens, other punctuation dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The anchors of a page's headings (outside code blocks).
fn anchors(text: &str) -> Vec<String> {
    let mut fenced = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.starts_with("```") {
            fenced = !fenced;
        } else if !fenced && line.starts_with('#') {
            out.push(anchor(line.trim_start_matches('#').replace('\\', "").as_str()));
        }
    }
    out
}

#[test]
fn the_readme_is_a_page_a_newcomer_reads_in_minutes() {
    let (_, readme) = pages().into_iter().find(|(p, _)| p.ends_with("README.md")).unwrap();
    let lines = readme.lines().count();
    assert!(lines <= 210, "README.md has {lines} lines: the manual belongs in docs/");
    for section in ["## The two commands", "## Quickstart", "## Results", "## Performance"] {
        assert!(readme.contains(section), "README.md lacks {section}");
    }
}

#[test]
fn every_link_between_the_pages_resolves() {
    let mut checked = 0;
    for (page, text) in pages() {
        let mut rest = text.as_str();
        while let Some(at) = rest.find("](") {
            rest = &rest[at + 2..];
            let target = &rest[..rest.find(')').unwrap_or(rest.len())];
            if target.contains("://") || target.starts_with("mailto:") || target.contains(' ') {
                continue;
            }
            let (file, fragment) = target.split_once('#').unwrap_or((target, ""));
            let linked = if file.is_empty() { page.clone() } else { page.parent().unwrap().join(file) };
            assert!(linked.exists(), "{}: the link ({target}) names no file", page.display());
            if !fragment.is_empty() {
                let text = std::fs::read_to_string(&linked).unwrap();
                assert!(
                    anchors(&text).iter().any(|a| a == fragment),
                    "{}: the link ({target}) names no heading of {}",
                    page.display(),
                    linked.display()
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 30, "{checked} links");
}

#[test]
fn every_config_key_is_in_the_reference_table() {
    // Every key of the effective config, the optional ones set so that they are written too.
    let mut c = lodestar_pipeline::Config::default_pipeline();
    c.evaluation.rrt_star_seconds = Some(1.0);
    c.evaluation.range = Some(1.0);
    let config: toml::Table = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
    let mut keys = 0;
    for (section, table) in &config {
        for key in table.as_table().unwrap().keys() {
            let row = format!("| `{section}.{key}` |");
            assert!(GUIDE.contains(&row), "docs/guide.md's config reference lacks {section}.{key}");
            keys += 1;
        }
    }
    assert!(keys > 70, "{keys} keys");
    // The embedded default shown in the guide is the file itself.
    let shown = GUIDE.split("```toml\n").nth(1).and_then(|s| s.split("```").next()).unwrap_or_default();
    assert_eq!(shown, include_str!("../pipeline/default.toml"), "docs/guide.md's copy of pipeline/default.toml");
}

#[test]
fn every_cli_line_in_the_readme_and_the_docs_parses() {
    // Lines of the CLI block start with `lodestar SUBCOMMAND`; ask the binary for each one's help.
    let mut seen = 0;
    let pages = pages();
    for line in pages.iter().flat_map(|(_, text)| text.lines()).filter(|l| l.starts_with("lodestar ")) {
        let words: Vec<&str> =
            line.split_whitespace().skip(1).take_while(|w| !w.starts_with('-') && !w.starts_with('[')).collect();
        let sub: Vec<&str> =
            words.into_iter().take_while(|w| w.chars().all(|c| c.is_ascii_lowercase() || c == '-')).collect();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_lodestar")).args(&sub).arg("--help").output().unwrap();
        assert!(out.status.success(), "the docs show `lodestar {}` but it does not exist", sub.join(" "));
        seen += 1;
    }
    assert!(seen >= 6);
}
