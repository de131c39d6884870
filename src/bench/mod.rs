//! Benchmarks that print their figures (`hausr bench ...`): learning in CPU-minutes
//! ([`learn`]) and training throughput against the compute bound ([`train_speed`]). Speed
//! targets live here, not in timed tests.

pub mod act;
pub mod capture;
pub mod learn;
pub mod train_speed;
pub mod transfer;
