//! What jobs and checkpoints are, as records: a job's kind, method and configuration, what a
//! checkpoint says about itself, and a progress report. [`train`](crate::train) produces
//! them, [`store`](crate::store) keeps them, [`jobs`](crate::jobs) and the API pass them on,
//! so they live below all of those and know nothing of the learning code.

mod arrival;
mod checkpoint;
mod config;
mod kind;
mod net;
mod preprocessing;
mod preset;
mod progress;
mod route;

pub use arrival::{ArrivalCalibration, ARRIVAL_SIGNAL};
pub use checkpoint::{now_rfc3339, CheckpointMeta, Provenance, SceneRecord, GIT_COMMIT, META_FILE};
pub use config::{
    AidsConfig, EvaluationConfig, GoalsConfig, JobConfig, PlannerConfig, PretrainConfig,
    RoomsConfig, RunConfig, SuccessorConfig, UpdateConfig,
};
pub use kind::{DeviceChoice, JobKind, Method, Preset};
pub use net::{
    Encoder, Fusion, NetConfig, DEFAULT_RESOLUTION, ENCODER_FEATURES, ENCODER_RESOLUTION,
    MIN_RESOLUTION,
};
pub use preprocessing::{
    preprocessing_description, FrameFormat, COLOUR, COLOUR_PREPROCESSING, NORMALISATION,
    NORMALISED_PREPROCESSING, PREPROCESSING, PREPROCESSING_VERSION, SERVED_PREPROCESSING,
};
pub use progress::ProgressReport;
pub use route::RoomRoute;
