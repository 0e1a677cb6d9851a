//! Hostile files, each run through the release-built binary under a 2 GiB address-space limit
//! (`ulimit -v`): every one gets a named error and exit 3 (bad input) or 4 (bad data), never an
//! abort, a panic or a hang. Each of these once allocated gigabytes to terabytes, panicked or
//! ran for minutes.

use crate::common::{TINY, quiet, text};
use lodestar_shards::{Manifest, ShardInfo, ShardOptions, ShardReader, ShardWriter};
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// `lodestar ARGS` with at most 2 GiB of address space and 60 s.
fn limited(args: &[&str]) -> (Output, Duration) {
    let t = Instant::now();
    let o = quiet(Command::new("bash"))
        .arg("-c")
        .arg("ulimit -v 2097152 && exec timeout 60 \"$@\"")
        .arg("bash")
        .arg(env!("CARGO_BIN_EXE_lodestar"))
        .args(args)
        .output()
        .unwrap();
    (o, t.elapsed())
}

fn png(path: &Path, w: u32, h: u32, rgb: [u8; 3]) {
    image::RgbImage::from_pixel(w, h, image::Rgb(rgb)).save(path).unwrap();
}

/// The case must fail cleanly: `code`, the named file or field in the message, no panic.
fn refused(name: &str, args: &[&str], code: i32, names: &[&str]) {
    let (o, took) = limited(args);
    let out = text(&o);
    assert_eq!(o.status.code(), Some(code), "{name}: {out}");
    for n in names {
        assert!(out.contains(n), "{name}: the message should name {n:?}: {out}");
    }
    assert!(!out.contains("panicked") && !out.contains("memory allocation"), "{name}: {out}");
    assert!(took < Duration::from_secs(50), "{name}: took {took:?}");
}

#[test]
fn hostile_files_get_named_errors_under_a_memory_limit() {
    let t = tempfile::tempdir().unwrap();
    let p = |name: &str| t.path().join(name).to_str().unwrap().to_owned();
    png(Path::new(&p("open.png")), 48, 48, [255, 255, 255]);
    let plan = |map: &str| {
        vec![
            "plan".to_owned(),
            "--map".into(),
            map.to_owned(),
            "--start".into(),
            "2.5,2.5".into(),
            "--goal".into(),
            "40.5,40.5".into(),
        ]
    };
    let run = |name: &str, v: Vec<String>, code: i32, names: &[&str]| {
        let a: Vec<&str> = v.iter().map(String::as_str).collect();
        refused(name, &a, code, names);
    };

    // A 1 × 70,000 region picture (it expanded to 70,000² bits, and overflowed u32 beyond 65,536).
    png(Path::new(&p("thin.png")), 1, 70_000, [0, 255, 0]);
    let mut v = plan(&p("open.png"));
    v.extend(["--region".into(), p("thin.png")]);
    run("region 1×70000", v, 3, &["thin.png", "4096"]);
    // A 20,000 × 1 map picture (a 12,000² one took 2.9 GB).
    png(Path::new(&p("wide.png")), 20_000, 1, [255, 255, 255]);
    run("map 20000×1", plan(&p("wide.png")), 3, &["wide.png", "16384"]);
    // A MovingAI header claiming 16,384² cells, with no rows.
    std::fs::write(p("huge.map"), "type octile\nheight 16384\nwidth 16384\nmap\n").unwrap();
    run("map header", plan(&p("huge.map")), 3, &["huge.map", "map rows"]);
    // A ROS map whose image climbs out of its folder.
    std::fs::write(p("out.yaml"), "image: ../../etc/passwd\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    run("ros image path", plan(&p("out.yaml")), 3, &["out.yaml", "image"]);

    // Datasets: a real tiny one, then hostile copies of its manifest and shards.
    let data = p("data");
    let o = quiet(Command::new(env!("CARGO_BIN_EXE_lodestar")))
        .args(["generate", "--config", TINY, "--out", &data])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let manifest_path = Path::new(&data).join("manifest.json");
    let original = std::fs::read(&manifest_path).unwrap();
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut m: serde_json::Value = serde_json::from_slice(&original).unwrap();
        f(&mut m);
        std::fs::write(&manifest_path, serde_json::to_vec(&m).unwrap()).unwrap();
    };
    let ck = p("ck");
    let train_one: Vec<String> =
        ["train", "--data", &data, "--checkpoints", &ck, "--steps", "1"].iter().map(|a| a.to_string()).collect();
    // A shard claiming 10¹¹ samples (eval allocated 1.6 TB).
    edit(&|m| {
        m["shards"][0]["samples"] = serde_json::json!(100_000_000_000u64);
        let total: u64 = m["shards"].as_array().unwrap().iter().map(|s| s["samples"].as_u64().unwrap()).sum();
        m["total_samples"] = serde_json::json!(total);
    });
    run(
        "samples 1e11",
        vec!["eval".into(), "--checkpoint".into(), ck.clone(), "--data".into(), data.clone()],
        3,
        &["shards[0].samples"],
    );
    // maps_per_shard of 2³²−1 (train allocated 68 GB).
    edit(&|m| m["config"]["dataset"]["maps_per_shard"] = serde_json::json!(u32::MAX));
    run("maps_per_shard", train_one.clone(), 3, &["maps_per_shard"]);
    std::fs::write(&manifest_path, &original).unwrap();
    // A shard of 4096² all-free maps: a few KB on disk that passed verify and decoded to
    // gigabytes in the loader. Rewritten with the dataset's own metadata (map_size 201).
    let shard = Path::new(&data).join("shard-00000.mcap");
    let shard0 = std::fs::read(&shard).unwrap();
    let reader = ShardReader::open(&shard).unwrap();
    let meta = reader.meta().clone();
    let samples: Vec<_> = reader.samples().map(|s| s.unwrap()).collect();
    std::fs::remove_file(&shard).unwrap();
    let info = ShardInfo {
        dataset_id: meta.dataset_id.clone(),
        dataset_seed: meta.dataset_seed,
        shard_index: 0,
        num_shards: meta.num_shards,
        config_json: meta.config_json.clone(),
        config_hash: meta.config_hash.clone(),
        code_version: meta.code_version.clone(),
    };
    let mut w = ShardWriter::create(Path::new(&data), info, ShardOptions::default().preview(false)).unwrap();
    for mut s in samples {
        s.grid = lodestar_world::Grid::new(4096, 4096);
        w.write(&s).unwrap();
    }
    w.finish().unwrap();
    Manifest::build(Path::new(&data)).unwrap().write(Path::new(&data)).unwrap();
    run(
        "map bomb: verify",
        vec!["shards".into(), "verify".into(), data.clone()],
        4,
        &["shard-00000.mcap", "map_width"],
    );
    run("map bomb: train", train_one.clone(), 4, &["shard-00000.mcap", "map_width"]);
    // A shard whose metadata claims one sample more than it holds (eval and the loader indexed
    // out of bounds): the same records rewritten without the last sample message.
    std::fs::write(&shard, &shard0).unwrap();
    let shard1 = Path::new(&data).join("shard-00001.mcap");
    let bytes = std::fs::read(&shard1).unwrap();
    std::fs::write(&shard1, drop_last_sample(&bytes)).unwrap();
    Manifest::build(Path::new(&data)).unwrap().write(Path::new(&data)).unwrap();
    run(
        "short shard: eval",
        vec!["eval".into(), "--checkpoint".into(), ck.clone(), "--data".into(), data.clone()],
        4,
        &["shard-00001.mcap", "the manifest says"],
    );
    // A config that would run for ever (step 1e-9 with an unbounded iteration cap).
    let cfg = p("forever.toml");
    std::fs::write(
        &cfg,
        std::fs::read_to_string(TINY).unwrap().replacen(
            "[generation]\n",
            "[generation]\nmax_iterations = 4294967295\n",
            1,
        ),
    )
    .unwrap();
    run(
        "config",
        vec!["generate".into(), "--config".into(), cfg, "--out".into(), p("g")],
        3,
        &["forever.toml", "generation.max_iterations"],
    );
}

/// The shard's MCAP records again, less the last message of the sample channel, with the
/// metadata record (and so its sample count) unchanged.
fn drop_last_sample(bytes: &[u8]) -> Vec<u8> {
    let messages: Vec<mcap::Message> = mcap::MessageStream::new(bytes).unwrap().map(|m| m.unwrap()).collect();
    let last = messages.iter().rposition(|m| m.channel.topic == lodestar_shards::SAMPLE_TOPIC).unwrap();
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let mut out = Vec::new();
    {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .create(std::io::Cursor::new(&mut out))
            .unwrap();
        for (i, m) in messages.iter().enumerate() {
            if i != last {
                w.write(m).unwrap();
            }
        }
        for index in &summary.metadata_indexes {
            w.write_metadata(&mcap::read::metadata(bytes, index).unwrap()).unwrap();
        }
        w.finish().unwrap();
    }
    out
}
