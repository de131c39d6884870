//! The navigation MDP of the paper over a [`Scene`](crate::scene::Scene): preprocessing of views
//! into the network's frames ([`preprocess`]; image files straight to frames: [`decode`]), one
//! environment ([`nav`]) and M of them stepped together into preallocated batches ([`vec`]).

pub mod arrival;
pub mod decode;
pub mod goal_match;
mod nav;
mod preprocess;
mod vec;

pub use nav::{EnvConfig, EnvError, NavEnv, StepOutcome, STACK};
pub use preprocess::{
    luma, normalise, planar, preprocess_at, preprocess_colour, preprocess_gray, preprocess_view,
    to_version, SceneFrames,
};
pub use vec::{EpisodeEnd, VecNavEnv};
