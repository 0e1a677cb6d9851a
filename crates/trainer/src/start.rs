//! How a run starts (fresh, a fine-tune, a warm start, a resume), chosen by a pure function of
//! the options and the run's `latest`, and the checks that a checkpoint may start it.

use crate::config::TrainingConfig;
use crate::train::{CheckpointMeta, TrainError, TrainOptions};
use lodestar_checkpoint::META;
use lodestar_gan::ModelConfig;
use lodestar_shards::Dataset;
use std::path::Path;

/// How a run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StartMode<'p> {
    /// A new run with freshly initialised networks.
    Fresh,
    /// A new run from `training.init_from`'s weights (a fine-tune).
    FineTune(&'p Path),
    /// The weights, optimiser and step of another checkpoint (`TrainOptions::warm_start`, the
    /// retrain cycle's); later checkpoints of the run are replaced as training reaches them.
    WarmStart(&'p Path),
    /// `--resume`: the run's own latest checkpoint, trajectory and all.
    Resume(&'p Path),
    /// The run has checkpoints and nothing asked to resume it: refused.
    Exists(&'p Path),
}

/// The start a run's options and its `latest` checkpoint call for: a warm start whatever the run
/// holds; else the run's own checkpoints, resumed or refused; else a fine-tune or a fresh start.
pub(crate) fn start_mode<'p>(
    warm_start: Option<&'p Path>,
    init_from: Option<&'p Path>,
    latest: Option<&'p Path>,
    resume: bool,
) -> StartMode<'p> {
    match (warm_start, latest, init_from) {
        (Some(dir), _, _) => StartMode::WarmStart(dir),
        (None, Some(dir), _) if resume => StartMode::Resume(dir),
        (None, Some(dir), _) => StartMode::Exists(dir),
        (None, None, Some(dir)) => StartMode::FineTune(dir),
        (None, None, None) => StartMode::Fresh,
    }
}

/// A warm start needs the same network and inputs; the read-out (threshold, repair) is the new
/// run's own. A fine-tune may also change what the condition image shows (a point model's weights
/// start a pose model: the same layers, new marks to learn).
pub(crate) fn same_model(
    dir: &Path,
    meta: &CheckpointMeta,
    model: &ModelConfig,
    fine_tune: bool,
) -> Result<(), TrainError> {
    let network = |m: &ModelConfig| {
        let mut v = serde_json::to_value(m).expect("ser");
        if let Some(o) = v.as_object_mut() {
            o.remove("threshold");
            o.remove("repair");
            if fine_tune {
                o.remove("conditioning");
            }
        }
        v
    };
    match diff("model", &network(&meta.model), &network(model)) {
        Some((field, found, expected)) if fine_tune => {
            Err(TrainError::FineTuneMismatch { path: dir.join(META), field, found, expected })
        }
        Some((field, found, expected)) => Err(TrainError::Mismatch { path: dir.join(META), field, found, expected }),
        None => Ok(()),
    }
}

/// Refuses to resume with settings that would change the trajectory, naming the first field.
pub(crate) fn check_resumable(
    meta: &CheckpointMeta,
    dir: &Path,
    opts: &TrainOptions,
    dataset: &Dataset,
) -> Result<(), TrainError> {
    let path = dir.join(META);
    let mismatch = |field: String, found: String, expected: String| TrainError::Mismatch {
        path: path.clone(),
        field,
        found,
        expected,
    };
    // The format version was checked when the file was read (`Meta::load`).
    let (was, now) = (serde_json::to_value(&meta.model).expect("ser"), serde_json::to_value(&opts.model).expect("ser"));
    diff("model", &was, &now).map_or(Ok(()), |(f, a, b)| Err(mismatch(f, a, b)))?;
    let json = |t: &TrainingConfig| serde_json::to_value(t.trajectory()).expect("config serialises");
    let (was, now) = (json(&meta.training), json(&opts.training));
    diff("training", &was, &now).map_or(Ok(()), |(f, a, b)| Err(mismatch(f, a, b)))?;
    if meta.dataset.manifest_digest != dataset.digest() {
        return Err(mismatch(
            "dataset.manifest_digest".into(),
            meta.dataset.manifest_digest.clone(),
            format!("{} ({})", dataset.digest(), dataset.location()),
        ));
    }
    Ok(())
}

/// The first differing key of two JSON objects, as `section.key`.
fn diff(section: &str, a: &serde_json::Value, b: &serde_json::Value) -> Option<(String, String, String)> {
    let (a, b) = (a.as_object()?, b.as_object()?);
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter().find_map(|k| {
        let (x, y) = (a.get(k).cloned().unwrap_or_default(), b.get(k).cloned().unwrap_or_default());
        (x != y).then(|| (format!("{section}.{k}"), x.to_string(), y.to_string()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_start_follows_the_options_and_the_run() {
        let (warm, init, latest) = (Path::new("warm"), Path::new("init"), Path::new("run/step-000004"));
        // A warm start wins, whatever the run holds or asks for.
        for run_latest in [None, Some(latest)] {
            for resume in [false, true] {
                for init_from in [None, Some(init)] {
                    assert_eq!(start_mode(Some(warm), init_from, run_latest, resume), StartMode::WarmStart(warm));
                }
            }
        }
        // A run with checkpoints resumes only when asked to, whatever `init_from` says.
        for init_from in [None, Some(init)] {
            assert_eq!(start_mode(None, init_from, Some(latest), true), StartMode::Resume(latest));
            assert_eq!(start_mode(None, init_from, Some(latest), false), StartMode::Exists(latest));
        }
        // A new run, with `--resume` or without, fine-tunes `init_from` or starts fresh.
        for resume in [false, true] {
            assert_eq!(start_mode(None, Some(init), None, resume), StartMode::FineTune(init));
            assert_eq!(start_mode(None, None, None, resume), StartMode::Fresh);
        }
    }
}
