//! The error of the orchestration: a stage's error, kept with its source, or the cycle's own.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("{lock}: another retrain cycle of this run is in progress; this one did nothing (run it again later)")]
    Locked { lock: PathBuf },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    State { path: PathBuf, message: String },
    #[error("training.device: {message}")]
    Device { message: String },
    #[error(
        "generation.robot = \"car\": `{command}` does not retrain car models yet; train one with `lodestar run` \
         or `lodestar train` (model.conditioning = \"pose\")"
    )]
    CarNotTrainable { command: &'static str },
    #[error(
        "generation.robot = \"car\" with model.conditioning = \"point\": a car's model must see the start and \
         goal headings; set model.conditioning = \"pose\" under [model] (as pipeline/car.toml does)"
    )]
    PointModelForCar,
    #[error("generation: {0}")]
    Generate(Box<lodestar_generate::PoolError>),
    #[error("generation: {0}")]
    Manifest(Box<lodestar_shards::ManifestError>),
    // Boxed: these errors are large, and this one travels by value through every stage.
    #[error(transparent)]
    Train(Box<lodestar_trainer::TrainError>),
    #[error(transparent)]
    Dataset(Box<lodestar_shards::DatasetError>),
    #[error(transparent)]
    RunDir(Box<lodestar_trainer::RunDirError>),
    #[error(transparent)]
    Eval(Box<lodestar_evaluator::EvalError>),
}

macro_rules! boxed_from {
    ($($variant:ident: $t:ty),*) => {$(
        impl From<$t> for PipelineError {
            fn from(e: $t) -> Self {
                Self::$variant(Box::new(e))
            }
        }
    )*};
}
boxed_from!(Train: lodestar_trainer::TrainError, Dataset: lodestar_shards::DatasetError,
    RunDir: lodestar_trainer::RunDirError, Eval: lodestar_evaluator::EvalError,
    Generate: lodestar_generate::PoolError, Manifest: lodestar_shards::ManifestError);

impl lodestar_world::Classify for PipelineError {
    /// A stage's error is what the stage's own command exits with; the cycle's lock is temporary
    /// (another cycle holds it: running again later is the answer).
    fn kind(&self) -> lodestar_world::ErrorKind {
        use lodestar_world::ErrorKind;
        match self {
            Self::Locked { .. } => ErrorKind::Temporary,
            Self::State { .. } | Self::Device { .. } | Self::CarNotTrainable { .. } | Self::PointModelForCar => {
                ErrorKind::BadInput
            }
            Self::Io { .. } => ErrorKind::Failed,
            Self::Generate(e) => e.kind(),
            Self::Manifest(e) => e.kind(),
            Self::Train(e) => e.kind(),
            Self::Dataset(e) => e.kind(),
            Self::RunDir(e) => e.kind(),
            Self::Eval(e) => e.kind(),
        }
    }
}
