//! A real S3-compatible server on loopback (moto, from PyPI): generation's create-only commits, a
//! lost race that exits cleanly, and readers on the same URL; training runs kept in the store,
//! killed while publishing a checkpoint and resumed from the store to the same bytes; `eval`,
//! `plan` and `shards inspect|export` on URLs.

use crate::common::{TINY, ok, text, train_steps, write_config};
use lodestar_shards::{Created, DatasetStore};
use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Moto {
    child: Child,
    endpoint: String,
}

impl Drop for Moto {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A moto server on a free port with the test bucket made. A port can be taken between the probe
/// and moto's bind, and moto can answer its first requests with an error while it loads its
/// backends, so this retries the bucket's creation and starts over on a new port when the server
/// exits (CI once saw "creating the bucket failed" on a server that was not ready).
fn moto() -> Moto {
    let mut last = String::new();
    for _attempt in 0..3 {
        let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let log = tempfile::NamedTempFile::new().unwrap();
        let mut child = Command::new("python3")
            .args(["-m", "moto.server", "-H", "127.0.0.1", "-p", &port.to_string()])
            .stdout(Stdio::null())
            .stderr(log.reopen().unwrap())
            .spawn()
            .expect("python3 -m moto.server (CI installs it: pip install 'moto[server]')");
        let endpoint = format!("http://127.0.0.1:{port}");
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(60) {
            if let Some(status) = child.try_wait().unwrap() {
                last = format!("moto exited ({status}): {}", std::fs::read_to_string(log.path()).unwrap_or_default());
                break;
            }
            // CreateBucket is a plain PUT on the bucket; moto answers 200 again for one it has.
            let created = Command::new("curl")
                .args(["-sf", "--max-time", "10", "-X", "PUT", &format!("{endpoint}/lodestar-test")])
                .stdout(Stdio::null())
                .status()
                .unwrap();
            if created.success() {
                return Moto { child, endpoint };
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        if child.try_wait().unwrap().is_none() {
            last = format!(
                "moto did not create the bucket in 60 s: {}",
                std::fs::read_to_string(log.path()).unwrap_or_default()
            );
            let _ = child.kill();
            let _ = child.wait();
        }
    }
    panic!("could not start moto with the test bucket (pip install 'moto[server]'): {last}");
}

/// The store at `url`, as the test (not the binary) sees it.
fn store_at(m: &Moto, url: &str) -> lodestar_store::Dest {
    let options = [
        ("aws_access_key_id", "testing"),
        ("aws_secret_access_key", "testing"),
        ("aws_region", "us-east-1"),
        ("aws_endpoint", m.endpoint.as_str()),
        ("aws_allow_http", "true"),
    ]
    .map(|(k, v)| (k.to_owned(), v.to_owned()));
    lodestar_store::Dest::parse_with(url, options).unwrap()
}

fn lodestar(m: &Moto) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lodestar"));
    c.env("LODESTAR_LOG", "info")
        .env("AWS_ACCESS_KEY_ID", "testing")
        .env("AWS_SECRET_ACCESS_KEY", "testing-secret-never-printed")
        .env("AWS_REGION", "us-east-1")
        .env("AWS_ENDPOINT", &m.endpoint)
        .env("AWS_ALLOW_HTTP", "true")
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX");
    c
}

#[test]
fn s3_dataset_matches_local_and_create_only_puts_pick_one_winner() {
    let m = moto();
    let local = tempfile::tempdir().unwrap();
    let o = lodestar(&m)
        .args(["generate", "--config", TINY, "--out", local.path().to_str().unwrap(), "--jobs", "2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let url = "s3://lodestar-test/datasets/tiny";
    let o = lodestar(&m).args(["generate", "--config", TINY, "--out", url, "--jobs", "2"]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(!text(&o).contains("testing-secret"), "a credential leaked: {}", text(&o));
    let o = lodestar(&m).args(["shards", "verify", url]).output().unwrap();
    assert!(o.status.success() && text(&o).contains("3 of 3 shards good"), "{}", text(&o));
    // Byte-identical to the local engine's dataset.
    let store = store_at(&m, url);
    for name in ["shard-00000.mcap", "shard-00001.mcap", "shard-00002.mcap", "manifest.json"] {
        let remote = store.store().read(name).unwrap().unwrap();
        assert_eq!(remote, std::fs::read(local.path().join(name)).unwrap(), "{name} differs");
    }
    // A create-only put on an existing shard is refused (moto answers 412).
    let lodestar_store::Dest::Object(dir) = &store else { panic!("not an object store") };
    assert_eq!(dir.put_create("shard-00000.mcap", b"junk").unwrap(), Created::AlreadyExists);
    assert_eq!(dir.put_create("scratch.bin", b"a").unwrap(), Created::Created);

    // Two workers race for one shard of a fresh dataset: one commits, the other exits cleanly.
    let slow = tempfile::tempdir().unwrap();
    let cfg = slow.path().join("slow.toml");
    write_config(cfg.clone(), TINY, &[("dataset.maps_per_shard", "8"), ("generation.runs", "50")]);
    let race = "s3://lodestar-test/datasets/race";
    let spawn = || {
        lodestar(&m)
            .args([
                "generate",
                "--config",
                cfg.to_str().unwrap(),
                "--out",
                race,
                "--shard-index",
                "0",
                "--log-format",
                "text",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    assert!(a.status.success() && b.status.success(), "{}\n{}", text(&a), text(&b));
    let logs = format!("{}\n{}", text(&a), text(&b));
    let committed = logs.matches("shard committed").count();
    let lost = logs.matches("another attempt committed this shard first").count();
    let skipped = logs.matches("already committed; skipped").count();
    assert_eq!(committed, 1, "{logs}");
    assert_eq!(lost + skipped, 1, "{logs}");
}

const WEIGHTS: [&str; 4] =
    ["generator.safetensors", "d_map.safetensors", "d_point.safetensors", "optimizer.safetensors"];

fn train(m: &Moto, data: &Path, checkpoints: &str, run: &str, extra: &[&str]) -> std::process::Output {
    lodestar(m)
        .env("RAYON_NUM_THREADS", "2")
        .args(["train", "--config", TINY, "--data", data.to_str().unwrap(), "--checkpoints", checkpoints])
        .args(["--run", run])
        .args(extra)
        .output()
        .unwrap()
}

fn pointer(store: &dyn DatasetStore, name: &str) -> String {
    String::from_utf8(store.read(name).unwrap().unwrap_or_default()).unwrap().trim().to_owned()
}

#[test]
fn a_run_in_the_store_survives_a_kill_mid_publish_and_resumes_to_the_same_bytes() {
    let m = moto();
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("data");
    ok(lodestar(&m)
        .args(["generate", "--config", TINY, "--out", data.to_str().unwrap(), "--jobs", "2"])
        .output()
        .unwrap());
    // The reference: one uninterrupted local run of 3 steps.
    let local = t.path().join("ck");
    ok(train(&m, &data, local.to_str().unwrap(), "straight", &[]));
    let straight: Vec<Vec<u8>> =
        WEIGHTS.iter().map(|f| std::fs::read(local.join("straight/step-000003").join(f)).unwrap()).collect();

    // An open 201×201 map for `plan`.
    let map = t.path().join("open.png");
    image::GrayImage::from_pixel(201, 201, image::Luma([255])).save(&map).unwrap();
    let runs = "s3://lodestar-test/runs";
    for (run, fault, step2_complete) in
        [("mid", "abort-in-publish-before-meta@2", false), ("late", "abort-in-publish-before-latest@2", true)]
    {
        let killed = lodestar(&m)
            .env("LODESTAR_FAULT", fault)
            .args(["train", "--config", TINY, "--data", data.to_str().unwrap(), "--checkpoints", runs, "--run", run])
            .output()
            .unwrap();
        assert!(
            !killed.status.success() && killed.status.code().is_none(),
            "{fault} did not kill it (a build with --features lodestar-cli/fault-injection, as scripts/test.sh makes)\n{}",
            text(&killed)
        );
        let dest = store_at(&m, &format!("{runs}/{run}"));
        let store = dest.store();
        // `latest` never moved past the complete checkpoint; step 2 is there in part (or whole
        // but unnamed), and a reader of the run gets step 1.
        assert_eq!(pointer(store, "latest"), "step-000001", "{fault}");
        assert!(store.read("step-000002/generator.safetensors").unwrap().is_some(), "{fault}");
        assert_eq!(store.read("step-000002/meta.json").unwrap().is_some(), step2_complete, "{fault}");
        let o = ok(lodestar(&m)
            .args(["plan", "--map", map.to_str().unwrap()])
            .args(["--start", "10.5,10.5", "--goal", "190.5,190.5", "--checkpoint", &format!("{runs}/{run}")])
            .args(["--time", "1"])
            .output()
            .unwrap());
        assert!(text(&o).contains(&format!("predicted by {runs}/{run}/step-000001")), "{}", text(&o));
        // Without --resume the run is refused, naming the store.
        let o = train(&m, &data, runs, run, &[]);
        assert_eq!(o.status.code(), Some(3), "{}", text(&o));
        assert!(text(&o).contains(&format!("{runs}/{run}: already has checkpoints")), "{}", text(&o));
        // Resumed from the store into a fresh staging folder: the same bytes as one local run.
        let o = ok(train(&m, &data, runs, run, &["--resume"]));
        assert!(text(&o).contains(&format!("checkpoint {runs}/{run}/step-000003")), "{}", text(&o));
        assert!(!text(&o).contains("testing-secret"), "a credential leaked: {}", text(&o));
        assert_eq!(pointer(store, "latest"), "step-000003");
        for (f, want) in WEIGHTS.iter().zip(&straight) {
            assert!(store.read(&format!("step-000003/{f}")).unwrap().as_ref() == Some(want), "{run}: {f} differs");
        }
        // keep_checkpoints = 2 holds in the store; the metrics have each step once.
        let names = store.list("").unwrap();
        assert!(!names.iter().any(|n| n.starts_with("step-000001/")), "{names:?}");
        let metrics = String::from_utf8(store.read("metrics.jsonl").unwrap().unwrap()).unwrap();
        assert_eq!(train_steps(&metrics), vec![1, 2, 3], "{run}");
        assert!(names.iter().any(|n| n.starts_with("tensorboard/events.out.tfevents")), "{names:?}");
    }

    // Evaluation of a checkpoint in the store: fetched, scored, named by its URL.
    let out = t.path().join("eval");
    let o = ok(lodestar(&m)
        .current_dir(t.path())
        .args(["eval", "--config", TINY, "--checkpoint", &format!("{runs}/mid/step-000003")])
        .args(["--data", data.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--max-tasks", "4", "--rrt-star-tasks", "1", "--runs", "2"])
        .output()
        .unwrap());
    assert!(text(&o).contains(&format!("{runs}/mid/step-000003 (step 3)")), "{}", text(&o));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(report["checkpoint"], format!("{runs}/mid/step-000003"));
    assert!(out.join("leaderboard.jsonl").is_file(), "the leaderboard goes beside the report for a stored checkpoint");
    assert!(!t.path().join("leaderboard.jsonl").exists(), "nothing is written into the working directory");

    // Shards on URLs: a dataset folder and one shard; a missing object is named.
    let url = "s3://lodestar-test/datasets/inspect";
    ok(lodestar(&m).args(["generate", "--config", TINY, "--out", url, "--jobs", "2"]).output().unwrap());
    let o = ok(lodestar(&m).args(["shards", "inspect", url]).output().unwrap());
    assert!(text(&o).contains("total: 3 shards"), "{}", text(&o));
    let o = ok(lodestar(&m).args(["shards", "inspect", &format!("{url}/shard-00001.mcap")]).output().unwrap());
    assert!(
        text(&o).contains(&format!("{url}/shard-00001.mcap: ")) && text(&o).contains("total: 1 shards"),
        "{}",
        text(&o)
    );
    let png = t.path().join("sample.png");
    ok(lodestar(&m)
        .args(["shards", "export", &format!("{url}/shard-00000.mcap"), "--sample", "0", "--png", png.to_str().unwrap()])
        .output()
        .unwrap());
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    let o = lodestar(&m).args(["shards", "inspect", &format!("{url}/shard-00009.mcap")]).output().unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains(&format!("{url}/shard-00009.mcap: no such object")), "{}", text(&o));
}
