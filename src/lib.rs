//! hausr: target-driven visual navigation with Hybrid Asynchronous Universal Successor
//! Representations (Siriwardhana et al.), as a library, a CLI and a service.
//!
//! Data flows one way: [`scene`] → [`env`] → [`nets`] → [`train`] → jobs → HTTP; the records
//! they share (job kinds and configs, checkpoint metadata, progress reports) live in [`domain`],
//! below all of them.

pub mod api;
pub mod bench;
pub mod cli;
pub mod device;
pub mod domain;
pub mod env;
pub mod infer;
pub mod jobs;
pub mod nets;
pub mod planner;
pub mod robot;
pub mod scene;
pub mod scene_cache;
pub mod server;
pub mod store;
pub mod train;
