//! A car's model end to end: `lodestar run` on a car config generates, trains a pose-conditioned
//! generator and scores it in SE(2); `lodestar eval` and `lodestar plan --robot car` use it.

use crate::common::{run, text, write_config};
use lodestar_evaluator::car::{CAR_REPORT_JSON, CarRegion};
use lodestar_evaluator::{CarMethod, CarReport};

#[test]
fn a_car_pipeline_trains_a_pose_model_and_scores_it_against_the_classical_car_planners() {
    let root = tempfile::tempdir().unwrap();
    let base = crate::generate_cli::car_config(root.path());
    let config = write_config(
        root.path().join("car-run.toml"),
        base.to_str().unwrap(),
        &[
            ("model.preset", "\"tiny\""),
            ("model.conditioning", "\"pose\""),
            ("model.repair", "\"connect\""),
            ("training.steps", "4"),
            ("training.batch_size", "2"),
            ("training.validate_every", "2"),
            ("training.checkpoint_every", "2"),
            ("training.validation_samples", "2"),
            ("training.validation_fraction", "0.5"),
            ("evaluation.max_tasks", "4"),
            ("evaluation.rrt_star_tasks", "2"),
            ("evaluation.car_runs", "1"),
            ("evaluation.car_budget", "0.05"),
        ],
    );
    let config = config.to_str().unwrap();
    let work = root.path().join("w");
    let args = ["run", "--config", config, "--workdir", work.to_str().unwrap(), "--jobs", "2"];
    let o = run(&args);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("lodestar run (car)"), "{}", text(&o));
    let ck = lodestar_checkpoint::resolve(&work.join("checkpoints/car-test")).unwrap();
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ck.join(lodestar_checkpoint::META)).unwrap()).unwrap();
    assert_eq!(meta["model"]["conditioning"], "pose", "{meta}");

    let report: CarReport =
        serde_json::from_slice(&std::fs::read(ck.join("eval").join(CAR_REPORT_JSON)).unwrap()).unwrap();
    assert_eq!(report.conditioning, "pose");
    let set = &report.sets[0];
    assert_eq!(set.planning_tasks, 2.min(set.tasks));
    // Every method ran every task once; the oracles too, since a car dataset holds both regions.
    assert_eq!(set.methods.len(), CarMethod::ALL.len());
    for (method, stats) in &set.methods {
        assert_eq!(stats.runs, set.planning_tasks, "{method:?}");
        for reach in stats.targets.values() {
            let (Some(e2e), Some(alone)) = (&reach.seconds, &reach.planner_only_seconds) else { continue };
            // End to end counts the prediction: never faster than the planner alone.
            assert!(
                e2e.median.unwrap_or(f64::INFINITY) >= alone.median.unwrap_or(f64::INFINITY) || e2e.median.is_none()
            );
        }
    }
    for strongest in set.strongest.values() {
        assert!(strongest.region().is_none(), "the strongest classical planner is given no region: {strongest:?}");
    }
    assert!(set.connectivity.contains_key(&CarRegion::Predicted) && set.connectivity.contains_key(&CarRegion::Swept));
    assert!(set.overlap.contains_key("swept") && set.overlap.contains_key("band"));
    // Per family, the tasks add up to the set's.
    assert_eq!(set.per_family.values().map(|f| f.tasks).sum::<usize>(), set.tasks);
    assert!(set.per_family.values().all(|f| f.iou_swept.is_some()));
    let p = report.prediction.as_ref().expect("the prediction is timed");
    assert_eq!((p.batch, p.threads, p.queries), (1, 1, set.planning_tasks));

    // A rerun finds the evaluation done; `lodestar eval` scores it again on request.
    let o = run(&args);
    assert!(o.status.success() && text(&o).contains("already evaluated"), "{}", text(&o));
    let data = work.join("shards/car-test-eval");
    let out = root.path().join("again");
    let o = run(&[
        "eval",
        "--config",
        config,
        "--checkpoint",
        ck.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("car connectivity"), "{}", text(&o));
    let again: CarReport = serde_json::from_slice(&std::fs::read(out.join(CAR_REPORT_JSON)).unwrap()).unwrap();
    assert_eq!(again.eval_set_digest, report.eval_set_digest);

    // The model steers a car's query; a point query is refused with what to do instead.
    let map = crate::plan_cli::gap_map(root.path());
    let ck = ck.to_str().unwrap();
    let o = run(&[
        "plan",
        "--map",
        &map,
        "--robot",
        "car",
        "--checkpoint",
        ck,
        "--start",
        "20.5,20.5,0",
        "--goal",
        "80.5,80.5,1.5",
        "--time",
        "0.5",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("(pose conditioning)") && text(&o).contains("hybrid-informed"), "{}", text(&o));
    let o = run(&["plan", "--map", &map, "--checkpoint", ck, "--start", "20.5,20.5", "--goal", "80.5,80.5"]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("--robot car"), "{}", text(&o));
}

#[test]
fn a_pose_model_on_a_point_dataset_is_refused_naming_the_key() {
    let root = tempfile::tempdir().unwrap();
    let config = write_config(root.path().join("c.toml"), crate::common::TINY, &[("model.conditioning", "\"pose\"")]);
    let o = run(&["config", "--config", config.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("model.conditioning") && text(&o).contains("generation.robot"), "{}", text(&o));
}
