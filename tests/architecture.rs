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
