//! No secret in a location ever reaches stdout or stderr: user:password in a URL, query tokens
//! and SAS signatures, through every command that prints a location, on its error path.

use std::process::Command;

const SECRETS: [&str; 4] = ["AKIAEXAMPLE", "SUPERSECRET", "TOKENVALUE", "SASSIGNATURE"];
const URLS: [&str; 3] = [
    "minio://AKIAEXAMPLE:SUPERSECRET@host/bucket/data",
    "minio://host/bucket/data?token=TOKENVALUE",
    "az://account/container/data?sv=2022-11-02&sig=SASSIGNATURE",
];

#[test]
fn secrets_in_urls_never_print() {
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck");
    for url in URLS {
        let runs: [Vec<&str>; 6] = [
            vec!["generate", "--out", url, "--num-shards", "1"],
            vec!["generate", "--out", url, "--shard-index", "0", "--num-shards", "1"],
            vec!["shards", "verify", url],
            vec!["shards", "index", url],
            vec!["train", "--data", url, "--steps", "1", "--checkpoints", ck.to_str().unwrap()],
            vec!["eval", "--checkpoint", ck.to_str().unwrap(), "--data", url],
        ];
        for args in runs {
            let o = Command::new(env!("CARGO_BIN_EXE_lodestar"))
                .args(&args)
                .env("LODESTAR_LOG", "debug")
                .env("AZURE_STORAGE_ACCOUNT_KEY", "c2VjcmV0a2V5")
                .env_remove("SLURM_ARRAY_TASK_ID")
                .env_remove("JOB_COMPLETION_INDEX")
                .output()
                .unwrap();
            let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
            assert!(!o.status.success(), "{args:?} should fail: {text}");
            for secret in SECRETS.iter().chain(&["c2VjcmV0a2V5"]) {
                assert!(!text.contains(secret), "{args:?} printed {secret}: {text}");
            }
            assert!(!text.contains("panicked"), "{args:?}: {text}");
        }
    }
}
