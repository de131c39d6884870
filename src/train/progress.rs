//! How a running job tells the world what it is doing, and learns that it should stop.

use crate::domain::ProgressReport;

/// A sink for progress. Jobs call `report` every few thousand steps and poll `should_stop`
/// between updates, so cancellation takes effect within one update.
pub trait Progress {
    fn report(&mut self, report: &ProgressReport);

    fn should_stop(&mut self) -> bool {
        false
    }

    /// Called after each checkpoint is durably written.
    fn checkpoint_written(&mut self, _path: &std::path::Path, _step: u64) {}
}

/// Discards everything (tests, benchmarks).
pub struct NoProgress;

impl Progress for NoProgress {
    fn report(&mut self, _report: &ProgressReport) {}
}

/// Keeps every report (tests).
#[derive(Default)]
pub struct RecordingProgress {
    pub reports: Vec<ProgressReport>,
}

impl Progress for RecordingProgress {
    fn report(&mut self, report: &ProgressReport) {
        self.reports.push(report.clone());
    }
}

/// A moving window of the last `capacity` values.
#[derive(Debug, Clone)]
pub struct Window {
    values: std::collections::VecDeque<f64>,
    capacity: usize,
}

impl Window {
    pub fn new(capacity: usize) -> Window {
        Window {
            values: std::collections::VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    pub fn push(&mut self, value: f64) {
        if self.values.len() == self.capacity {
            self.values.pop_front();
        }
        self.values.push_back(value);
    }

    pub fn mean(&self) -> Option<f64> {
        (!self.values.is_empty())
            .then(|| self.values.iter().sum::<f64>() / self.values.len() as f64)
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}
