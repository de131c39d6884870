//! The learners of one training job, one thread each, and what they share: a barrier and an
//! all-reduce of gradients, DD-PPO's scheme (Wijmans et al. 2019) inside one process. Every
//! learner steps its own agents, computes gradients on its own samples, and applies the same
//! summed gradients, so their weights stay identical without ever being copied.
//!
//! The sum is reduce-scattered (learner r adds up chunk r of every learner's buffer) and then
//! gathered, so each learner reads and writes O(parameters) per exchange whatever the group's
//! size, and adds in a fixed order, so a seeded run is reproducible.

use std::sync::{Condvar, Mutex, RwLock};

/// A learner left the group (its error or panic); the others stop at their next exchange.
#[derive(Debug, thiserror::Error)]
#[error("another learner of this job stopped")]
pub struct Aborted;

pub(crate) struct Group {
    size: usize,
    /// Each learner's contribution to the exchange under way.
    slots: Vec<RwLock<Vec<f32>>>,
    /// Chunk r of the sum, added up by learner r.
    sums: Vec<Mutex<Vec<f32>>>,
    barrier: Barrier,
}

impl Group {
    pub(crate) fn new(size: usize) -> Group {
        Group {
            size,
            slots: (0..size).map(|_| RwLock::new(Vec::new())).collect(),
            sums: (0..size).map(|_| Mutex::new(Vec::new())).collect(),
            barrier: Barrier::new(size),
        }
    }

    /// Replaces `data` by the element-wise sum of every learner's `data`. Every learner calls
    /// it with buffers of the same length, in the same order of exchanges.
    pub(crate) fn all_reduce(&self, rank: usize, data: &mut [f32]) -> Result<(), Aborted> {
        {
            let mut slot = self.slots[rank].write().map_err(|_| Aborted)?;
            slot.clear();
            slot.extend_from_slice(data);
        }
        self.barrier.wait()?;
        let len = data.len();
        let chunk = len.div_ceil(self.size).max(1);
        let range = |r: usize| (r * chunk).min(len)..((r + 1) * chunk).min(len);
        {
            let mine = range(rank);
            let mut sum = self.sums[rank].lock().map_err(|_| Aborted)?;
            sum.clear();
            sum.resize(mine.len(), 0.0);
            for slot in &self.slots {
                let slot = slot.read().map_err(|_| Aborted)?;
                if slot.len() != len {
                    // Learners disagree on what they exchange: a bug, never a silent average.
                    self.abort();
                    return Err(Aborted);
                }
                for (total, value) in sum.iter_mut().zip(&slot[mine.clone()]) {
                    *total += value;
                }
            }
        }
        self.barrier.wait()?;
        for r in 0..self.size {
            let sum = self.sums[r].lock().map_err(|_| Aborted)?;
            data[range(r)].copy_from_slice(&sum);
        }
        Ok(())
    }

    /// Wakes every waiting learner with [`Aborted`], and fails every later exchange.
    pub(crate) fn abort(&self) {
        self.barrier.abort();
    }

    /// Aborts the group when dropped unless [`AbortGuard::disarm`]ed: a learner that returns
    /// early, by error or panic, never leaves the others waiting.
    pub(crate) fn guard(&self) -> AbortGuard<'_> {
        AbortGuard {
            group: self,
            armed: true,
        }
    }
}

pub(crate) struct AbortGuard<'a> {
    group: &'a Group,
    armed: bool,
}

impl AbortGuard<'_> {
    pub(crate) fn disarm(mut self) {
        self.armed = false;
    }
}

impl Drop for AbortGuard<'_> {
    fn drop(&mut self) {
        if self.armed {
            self.group.abort();
        }
    }
}

/// `std::sync::Barrier` that can be broken: waiting learners return instead of hanging when
/// one of them is gone.
struct Barrier {
    size: usize,
    state: Mutex<BarrierState>,
    turn: Condvar,
}

struct BarrierState {
    waiting: usize,
    generation: u64,
    aborted: bool,
}

impl Barrier {
    fn new(size: usize) -> Barrier {
        Barrier {
            size,
            state: Mutex::new(BarrierState {
                waiting: 0,
                generation: 0,
                aborted: false,
            }),
            turn: Condvar::new(),
        }
    }

    fn wait(&self) -> Result<(), Aborted> {
        let mut state = self.state.lock().map_err(|_| Aborted)?;
        if state.aborted {
            return Err(Aborted);
        }
        state.waiting += 1;
        if state.waiting == self.size {
            state.waiting = 0;
            state.generation += 1;
            self.turn.notify_all();
            return Ok(());
        }
        let generation = state.generation;
        while state.generation == generation && !state.aborted {
            state = self.turn.wait(state).map_err(|_| Aborted)?;
        }
        if state.generation == generation {
            return Err(Aborted);
        }
        Ok(())
    }

    fn abort(&self) {
        if let Ok(mut state) = self.state.lock() {
            state.aborted = true;
        }
        self.turn.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_reduce_sums_every_learners_buffer_in_place() {
        let group = Group::new(3);
        let results: Vec<Vec<f32>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..3)
                .map(|rank| {
                    let group = &group;
                    scope.spawn(move || {
                        // 7 values over 3 learners: chunks of 3, 3 and 1.
                        let mut data: Vec<f32> = (0..7).map(|i| (i * 10 + rank) as f32).collect();
                        group.all_reduce(rank, &mut data).unwrap();
                        let mut again = vec![rank as f32];
                        group.all_reduce(rank, &mut again).unwrap();
                        data.extend(again);
                        data
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let expected: Vec<f32> = (0..7)
            .map(|i| (3 * i * 10 + 3) as f32)
            .chain([3.0])
            .collect();
        for result in results {
            assert_eq!(result, expected);
        }
    }

    #[test]
    fn a_learner_that_leaves_releases_the_others() {
        let group = Group::new(2);
        std::thread::scope(|scope| {
            let waiting = scope.spawn(|| group.all_reduce(0, &mut [1.0]));
            {
                let _gone = group.guard();
            }
            assert!(waiting.join().unwrap().is_err());
        });
        assert!(group.all_reduce(1, &mut [1.0]).is_err());
    }

    #[test]
    fn mismatched_buffers_abort_the_exchange() {
        let group = Group::new(2);
        std::thread::scope(|scope| {
            let a = scope.spawn(|| group.all_reduce(0, &mut [1.0, 2.0]));
            let b = scope.spawn(|| group.all_reduce(1, &mut [1.0]));
            assert!(a.join().unwrap().is_err() || b.join().unwrap().is_err());
        });
    }
}
