//! The learners of one training job, one thread each, and what they share: a barrier and an
//! all-reduce of gradients, DD-PPO's scheme (Wijmans et al. 2019) inside one process. Every
//! learner steps its own agents, computes gradients on its own samples, and applies the same
//! summed gradients, so their weights stay identical without ever being copied.
//!
//! The sum runs in place over the learners' own buffers: learner r adds up chunk r of every
//! learner's buffer and writes the total back into each of them, so each learner reads and
//! writes O(parameters) per exchange whatever the group's size, copies nothing else, and adds
//! in a fixed order, so a seeded run is reproducible.

use std::sync::{Condvar, Mutex};

/// A learner left the group (its error or panic); the others stop at their next exchange.
#[derive(Debug, thiserror::Error)]
#[error("another learner of this job stopped")]
pub struct Aborted;

pub(crate) struct Group {
    size: usize,
    /// Each learner's buffer in the exchange under way, as (address, length) spans.
    published: Vec<Mutex<Vec<(usize, usize)>>>,
    /// Learner r's running total of a segment of its chunk.
    scratch: Vec<Mutex<Vec<f32>>>,
    barrier: Barrier,
}

impl Group {
    pub(crate) fn new(size: usize) -> Group {
        Group {
            size,
            published: (0..size).map(|_| Mutex::new(Vec::new())).collect(),
            scratch: (0..size).map(|_| Mutex::new(Vec::new())).collect(),
            barrier: Barrier::new(size),
        }
    }

    /// Replaces `data` by the element-wise sum of every learner's `data`. Every learner calls
    /// it with buffers of the same length, in the same order of exchanges.
    pub(crate) fn all_reduce(&self, rank: usize, data: &mut [f32]) -> Result<(), Aborted> {
        // SAFETY: `data` is borrowed for the whole call and reached only through this span.
        unsafe { self.all_reduce_spans(rank, &[(data.as_mut_ptr(), data.len())]) }
    }

    /// Replaces the floats of `spans`, taken in order as one buffer, by their element-wise
    /// sum over every learner's spans. Every learner calls it with spans of the same lengths,
    /// in the same order of exchanges.
    ///
    /// # Safety
    /// Each span is valid for reads and writes of its length in `f32`s, the spans do not
    /// overlap, and nothing but this call reads or writes them until it returns: the other
    /// learners write their totals into them meanwhile.
    pub(crate) unsafe fn all_reduce_spans(
        &self,
        rank: usize,
        spans: &[(*mut f32, usize)],
    ) -> Result<(), Aborted> {
        *self.published[rank].lock().map_err(|_| Aborted)? = spans
            .iter()
            .map(|&(ptr, len)| (ptr as usize, len))
            .collect();
        self.barrier.wait()?;
        let peers = self
            .published
            .iter()
            .map(|p| p.lock().map(|p| p.clone()).map_err(|_| Aborted))
            .collect::<Result<Vec<_>, _>>()?;
        let lengths = |p: &Vec<(usize, usize)>| p.iter().map(|s| s.1).collect::<Vec<_>>();
        if peers.iter().any(|p| lengths(p) != lengths(&peers[rank])) {
            // Learners disagree on what they exchange: a bug, never a silent average.
            self.abort();
            return Err(Aborted);
        }
        let len: usize = spans.iter().map(|s| s.1).sum();
        let chunk = len.div_ceil(self.size).max(1);
        let mine = (rank * chunk).min(len)..((rank + 1) * chunk).min(len);
        let mut total = self.scratch[rank].lock().map_err(|_| Aborted)?;
        let mut offset = 0;
        for (span, &(_, span_len)) in spans.iter().enumerate() {
            // The part of this span inside this learner's chunk, relative to the span.
            let from = mine.start.clamp(offset, offset + span_len) - offset;
            let to = mine.end.clamp(offset, offset + span_len) - offset;
            offset += span_len;
            if from == to {
                continue;
            }
            let at = |peer: &Vec<(usize, usize)>| (peer[span].0 as *mut f32).add(from);
            total.clear();
            total.resize(to - from, 0.0);
            for peer in &peers {
                // SAFETY: only this learner touches its chunk of any learner's buffer
                // between the two barriers.
                let values = std::slice::from_raw_parts(at(peer), to - from);
                for (sum, value) in total.iter_mut().zip(values) {
                    *sum += value;
                }
            }
            for peer in &peers {
                std::slice::from_raw_parts_mut(at(peer), to - from).copy_from_slice(&total);
            }
        }
        drop(total);
        // Every chunk is summed everywhere before anyone goes on to use its buffer.
        self.barrier.wait()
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
    fn spans_are_summed_as_one_buffer_whose_chunks_cross_them() {
        // 2 + 5 values over 3 learners: the first chunk ends inside the second span.
        let group = Group::new(3);
        let results: Vec<(Vec<f32>, Vec<f32>)> = std::thread::scope(|scope| {
            let group = &group;
            let handles: Vec<_> = (0..3)
                .map(|rank| {
                    scope.spawn(move || {
                        let value = |i: usize| (i * 10 + rank) as f32;
                        let mut head: Vec<f32> = (0..2).map(value).collect();
                        let mut tail: Vec<f32> = (2..7).map(value).collect();
                        let spans = [(head.as_mut_ptr(), 2), (tail.as_mut_ptr(), 5)];
                        // SAFETY: both vectors outlive the call and are not touched during it.
                        unsafe { group.all_reduce_spans(rank, &spans) }.unwrap();
                        (head, tail)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let sum = |i: usize| (3 * i * 10 + 3) as f32;
        for (head, tail) in results {
            assert_eq!(head, (0..2).map(sum).collect::<Vec<_>>());
            assert_eq!(tail, (2..7).map(sum).collect::<Vec<_>>());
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
