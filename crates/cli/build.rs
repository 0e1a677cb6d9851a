//! Stamps the binary with the commit it was built from, for `lodestar --version`.

use std::path::Path;
use std::process::Command;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let git = root.join(".git");
    // Rebuild when HEAD moves: HEAD itself, packed refs, the branch it names and the folder of
    // that branch's ref (which a commit on a packed branch writes a loose ref into). Only paths
    // that exist: cargo counts a missing one as changed, which rebuilt the binary on every
    // cargo command.
    if git.is_dir() {
        let mut watch = vec![git.join("HEAD"), git.join("packed-refs")];
        if let Ok(head) = std::fs::read_to_string(git.join("HEAD"))
            && let Some(branch) = head.trim().strip_prefix("ref: ")
        {
            let branch = git.join(branch);
            watch.extend(branch.parent().map(Path::to_path_buf));
            watch.push(branch);
        }
        for path in watch.iter().filter(|p| p.exists()) {
            println!("cargo:rerun-if-changed={}", path.display());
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
