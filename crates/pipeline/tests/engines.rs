//! The engine recipes in pipeline/ agree with the worker's contract and, for Kubernetes, with the
//! API's own schemas (a Kubernetes cluster and kubectl are not available here; Slurm's recipes run
//! for real in tests/slurm/array_vs_local.sh and tests/cluster/run.sh).

use lodestar_generate::PERMANENT_FAILURE_CODE;

fn yaml(name: &str) -> serde_yaml_ng::Value {
    let path = format!("{}/../../pipeline/k8s/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_yaml_ng::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn indexed_job_fails_an_index_on_the_permanent_exit_code() {
    let job = yaml("generate-job.yaml");
    let spec = &job["spec"];
    assert_eq!(job["kind"], "Job");
    assert_eq!(spec["completionMode"], "Indexed");
    assert!(spec["backoffLimitPerIndex"].as_u64().is_some());
    let rule = &spec["podFailurePolicy"]["rules"][0];
    assert_eq!(rule["action"], "FailIndex");
    assert_eq!(rule["onExitCodes"]["values"][0].as_i64(), Some(PERMANENT_FAILURE_CODE as i64));
    let container = &spec["template"]["spec"]["containers"][0];
    assert_eq!(rule["onExitCodes"]["containerName"], container["name"]);
    let args: Vec<&str> = container["args"].as_sequence().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
    assert_eq!(args[0], "generate");
    assert!(args.windows(2).any(|w| w == ["--shard-index", "auto"]));
    let shards: u64 = args.windows(2).find(|w| w[0] == "--num-shards").unwrap()[1].parse().unwrap();
    assert_eq!(spec["completions"].as_u64(), Some(shards), "completions must equal --num-shards");
    assert_eq!(spec["template"]["spec"]["restartPolicy"], "Never");
    let manifest = yaml("manifest-job.yaml");
    let margs = &manifest["spec"]["template"]["spec"]["containers"][0]["args"];
    assert_eq!(margs[0], "shards");
    assert_eq!(margs[1], "index");
}

#[test]
fn the_retrain_cronjob_runs_one_cycle_at_a_time() {
    let cron = yaml("retrain-cronjob.yaml");
    assert_eq!(cron["kind"], "CronJob");
    assert_eq!(cron["spec"]["concurrencyPolicy"], "Forbid");
    let container = &cron["spec"]["jobTemplate"]["spec"]["template"]["spec"]["containers"][0];
    assert_eq!(container["args"][0], "retrain");
    // Exit 3 (bad input) is never retried.
    let rules = cron["spec"]["jobTemplate"]["spec"]["podFailurePolicy"]["rules"].as_sequence().unwrap();
    assert!(rules.iter().any(|r| r["action"] == "FailJob"
        && r["onExitCodes"]["containerName"] == container["name"]
        && r["onExitCodes"]["values"].as_sequence().unwrap().iter().any(|v| v.as_i64() == Some(3))));
    let text = std::fs::read_to_string(format!("{}/../../pipeline/retrain.toml", env!("CARGO_MANIFEST_DIR"))).unwrap();
    lodestar_pipeline::Config::from_toml(&text, "pipeline/retrain.toml").unwrap();
}

#[test]
fn every_manifest_names_the_image_the_dockerfile_builds() {
    let image = |doc: &serde_yaml_ng::Value, path: &[&str]| {
        let mut v = doc;
        for p in path {
            v = &v[*p];
        }
        v["containers"][0]["image"].as_str().unwrap().to_owned()
    };
    let images = [
        image(&yaml("generate-job.yaml"), &["spec", "template", "spec"]),
        image(&yaml("manifest-job.yaml"), &["spec", "template", "spec"]),
        image(&yaml("retrain-cronjob.yaml"), &["spec", "jobTemplate", "spec", "template", "spec"]),
        image(&yaml("train-job.yaml"), &["spec", "template", "spec"]),
    ];
    assert!(images.iter().all(|i| i == "lodestar:latest"), "{images:?}");
    let dockerfile = std::fs::read_to_string(format!("{}/../../Dockerfile", env!("CARGO_MANIFEST_DIR"))).unwrap();
    assert!(dockerfile.contains("lodestar:latest") && dockerfile.contains("ENTRYPOINT [\"lodestar\"]"));
}

#[test]
fn the_training_job_resumes_from_the_store_and_never_retries_bad_input() {
    let job = yaml("train-job.yaml");
    let container = &job["spec"]["template"]["spec"]["containers"][0];
    let args: Vec<&str> = container["args"].as_sequence().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
    assert_eq!(args[0], "train");
    assert!(args.contains(&"--resume"), "a new pod must continue the run");
    let at = |flag: &str| args.windows(2).find(|w| w[0] == flag).map(|w| w[1]).unwrap();
    assert!(at("--checkpoints").contains("://"), "checkpoints must be in a store every node sees");
    let rules = job["spec"]["podFailurePolicy"]["rules"].as_sequence().unwrap();
    let on_code = |action: &str, code: i64| {
        rules.iter().any(|r| {
            r["action"] == action
                && r["onExitCodes"]["containerName"] == container["name"]
                && r["onExitCodes"]["values"].as_sequence().unwrap().iter().any(|v| v.as_i64() == Some(code))
        })
    };
    assert!(on_code("FailJob", 3), "exit 3 is bad input");
    assert!(on_code("Ignore", 75), "exit 75 is a stop with a checkpoint: resume, do not count it");
    assert_eq!(job["spec"]["template"]["spec"]["restartPolicy"], "Never");
}

/// Every manifest against the Kubernetes 1.37 OpenAPI schemas, rejecting unknown fields
/// (`kubernetes-validate --strict`, pinned in scripts/test-requirements.txt): what
/// `kubectl apply --dry-run=client` would check, without a kubectl.
#[test]
fn every_manifest_validates_against_the_kubernetes_schemas() {
    let dir = format!("{}/../../pipeline/k8s", env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path().display().to_string())
        .filter(|p| p.ends_with(".yaml"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{files:?}");
    let out = std::process::Command::new("kubernetes-validate")
        .args(["--strict", "--kubernetes-version", "1.37.0"])
        .args(&files)
        .output()
        .expect("kubernetes-validate (scripts/test.sh installs it into .venv)");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{text}");
    assert_eq!(text.matches(" passed for resource ").count(), files.len(), "{text}");
}
