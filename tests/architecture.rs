//! The crate graph is the one ARCHITECTURE.md draws, and it has layers: a crate depends only on
//! crates of lower layers, so the stages (generate, train, evaluate) never depend on each other
//! and only the orchestration and the binary see all of them.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

const ARCHITECTURE: &str = include_str!("../ARCHITECTURE.md");

/// (layer, dependencies) of every crate in ARCHITECTURE.md's dependency table.
fn drawn() -> BTreeMap<String, (u32, BTreeSet<String>)> {
    let section = ARCHITECTURE.split("## Dependency graph").nth(1).expect("a Dependency graph section");
    section
        .lines()
        .take_while(|l| !l.starts_with("## "))
        .filter_map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            let layer: u32 = cells.get(1)?.parse().ok()?;
            let name = cells.get(2)?.trim_matches('`').to_owned();
            let deps = cells.get(3)?.split(',').map(|d| d.trim().trim_matches('`').to_owned());
            Some((name, (layer, deps.filter(|d| d.starts_with("lodestar-")).collect())))
        })
        .collect()
}

/// The workspace's own dependencies of every crate (normal ones: dev-dependencies may reach
/// anywhere), from `cargo metadata`.
fn actual() -> BTreeMap<String, BTreeSet<String>> {
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/../../Cargo.toml");
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline", "--manifest-path", manifest])
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null())
                .filter_map(|d| d["name"].as_str())
                .filter(|n| n.starts_with("lodestar-"))
                .map(str::to_owned)
                .collect();
            (p["name"].as_str().unwrap().to_owned(), deps)
        })
        .collect()
}

#[test]
fn the_crate_graph_is_the_drawn_one_and_has_no_upward_edge() {
    let (drawn, actual) = (drawn(), actual());
    assert_eq!(
        drawn.keys().collect::<Vec<_>>(),
        actual.keys().collect::<Vec<_>>(),
        "ARCHITECTURE.md's dependency table and the workspace list different crates"
    );
    for (name, deps) in &actual {
        let (layer, drawn_deps) = &drawn[name];
        assert_eq!(deps, drawn_deps, "{name}: cargo metadata's dependencies differ from ARCHITECTURE.md's");
        for d in deps {
            let below = drawn[d].0;
            assert!(
                below < *layer,
                "{name} (layer {layer}) depends on {d} (layer {below}): an upward or sideways edge"
            );
        }
    }
}

/// `(crate folder, source text)` of every source file of the library crates (the binary's crate,
/// tests and benches left out).
fn library_sources() -> Vec<(String, String)> {
    let crates = concat!(env!("CARGO_MANIFEST_DIR"), "/../../crates");
    let mut found = Vec::new();
    let mut stack = vec![std::path::PathBuf::from(crates)];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.starts_with(format!("{crates}/cli")) {
                continue;
            }
            if path.is_dir() && !path.ends_with("tests") && !path.ends_with("benches") {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let krate = path.strip_prefix(crates).unwrap().iter().next().unwrap().to_string_lossy().into_owned();
                found.push((krate, std::fs::read_to_string(&path).unwrap()));
            }
        }
    }
    found
}

/// The type names a source defines with `#[derive(… thiserror::Error …)]`.
fn error_types(text: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        if line.starts_with("#[derive(") && line.contains("thiserror::Error") {
            let item = lines.find(|l| !l.starts_with("#[")).unwrap_or_default();
            let name = item.split_whitespace().nth(2).unwrap_or_default();
            names.push(name.split(['{', '(', '<', ';']).next().unwrap().to_owned());
        }
    }
    names
}

/// Exit codes come from one error kind: every library error reports its `ErrorKind`
/// (`lodestar_world::Classify`), and the binary's list names every one of them, so that no new
/// error type falls through to exit 1 unclassified.
#[test]
fn every_library_error_reports_its_kind_and_the_binary_knows_it() {
    let exit = include_str!("../crates/cli/src/exit.rs");
    let sources = library_sources();
    let types: Vec<(&str, String)> = sources
        .iter()
        .flat_map(|(krate, text)| error_types(text).into_iter().map(move |n| (krate.as_str(), n)))
        .collect();
    assert!(types.len() >= 20, "found only {types:?}");
    for (krate, name) in &types {
        let implemented = format!("Classify for {name} {{");
        let classified = sources.iter().any(|(k, text)| k == krate && text.contains(&implemented));
        assert!(classified, "crates/{krate}: {name} does not implement Classify");
        let named = exit.contains(&format!("::{name},")) || exit.contains(&format!("::{name}\n"));
        assert!(named, "crates/cli/src/exit.rs does not list {name} (crates/{krate})");
    }
}
