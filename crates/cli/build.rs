//! Stamps the binary with the commit it was built from, for `lodestar --version`.

use std::path::Path;
use std::process::Command;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let git = root.join(".git");
    // Rebuild when HEAD moves: HEAD itself, the branch it names, and packed refs.
    if git.is_dir() {
        println!("cargo:rerun-if-changed={}", git.join("HEAD").display());
        println!("cargo:rerun-if-changed={}", git.join("packed-refs").display());
        if let Ok(head) = std::fs::read_to_string(git.join("HEAD"))
            && let Some(branch) = head.trim().strip_prefix("ref: ")
        {
            println!("cargo:rerun-if-changed={}", git.join(branch).display());
        }
    }
    // A build without .git (a container build) can say its commit through the environment.
    println!("cargo:rerun-if-env-changed=LODESTAR_COMMIT");
    if let Ok(commit) = std::env::var("LODESTAR_COMMIT")
        && !commit.is_empty()
    {
        println!("cargo:rustc-env=LODESTAR_COMMIT={commit}");
        return;
    }
    let commit = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(&root)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .filter(|c| !c.is_empty())
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=LODESTAR_COMMIT={commit}");
}
