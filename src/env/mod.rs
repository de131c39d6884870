//! The navigation MDP of the paper over a [`Scene`](crate::scene::Scene): preprocessing of views
//! into the network's frames ([`preprocess`]; image files straight to frames: [`decode`]), one
//! environment ([`nav`]) and M of them stepped together into preallocated batches ([`vec`]).

pub mod arrival;
pub mod decode;
pub mod goal_match;
pub mod nav;
pub mod preprocess;
pub mod vec;

pub use nav::{EnvConfig, EnvError, NavEnv, StepOutcome};
pub use preprocess::{luma, preprocess_gray, preprocess_view, SceneFrames, DEFAULT_RESOLUTION};
pub use vec::{EpisodeEnd, VecNavEnv};
