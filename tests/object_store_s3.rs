//! Generation into a real S3-compatible server on loopback (moto, from PyPI): create-only
//! commits, a lost race that exits cleanly, and readers on the same URL.

mod common;

use common::text;
use std::net::TcpListener;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const TINY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipeline/tiny.toml");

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

fn moto() -> Moto {
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let child = Command::new("python3")
        .args(["-m", "moto.server", "-H", "127.0.0.1", "-p", &port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("python3 -m moto.server (CI installs it: pip install 'moto[server]')");
    let endpoint = format!("http://127.0.0.1:{port}");
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(start.elapsed() < Duration::from_secs(30), "moto did not start (pip install 'moto[server]')");
        std::thread::sleep(Duration::from_millis(100));
    }
    // CreateBucket is a plain PUT on the bucket.
    let ok = Command::new("curl").args(["-sf", "-X", "PUT", &format!("{endpoint}/lodestar-test")]).status().unwrap();
    assert!(ok.success(), "creating the bucket failed");
    Moto { child, endpoint }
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
    let options = [
        ("aws_access_key_id", "testing"),
        ("aws_secret_access_key", "testing"),
        ("aws_region", "us-east-1"),
        ("aws_endpoint", m.endpoint.as_str()),
        ("aws_allow_http", "true"),
    ]
    .map(|(k, v)| (k.to_owned(), v.to_owned()));
    let store = lodestar_generate::Dest::parse_with(url, options).unwrap();
    for name in ["shard-00000.mcap", "shard-00001.mcap", "shard-00002.mcap", "manifest.json"] {
        let remote = store.store().read(name).unwrap().unwrap();
        assert_eq!(remote, std::fs::read(local.path().join(name)).unwrap(), "{name} differs");
    }
    // A create-only put on an existing shard is refused (moto answers 412).
    let lodestar_generate::Dest::Object(dir) = &store else { panic!("not an object store") };
    assert_eq!(dir.put_create("shard-00000.mcap", b"junk").unwrap(), lodestar_generate::store::Created::AlreadyExists);
    assert_eq!(dir.put_create("scratch.bin", b"a").unwrap(), lodestar_generate::store::Created::Created);

    // Two workers race for one shard of a fresh dataset: one commits, the other exits cleanly.
    let slow = tempfile::tempdir().unwrap();
    let cfg = slow.path().join("slow.toml");
    std::fs::write(
        &cfg,
        std::fs::read_to_string(TINY)
            .unwrap()
            .replace("maps_per_shard = 2", "maps_per_shard = 8")
            .replace("runs = 10", "runs = 50"),
    )
    .unwrap();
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
