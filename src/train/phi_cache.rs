//! φ of a four-frame state stack, remembered for the length of a training run.
//!
//! The pretrained representation is frozen while the agent trains (only ω keeps learning),
//! and a scene has a bounded number of distinct stacks, so after the first updates nearly
//! every φ(s_{t+1}) that Âψ and the ψ targets need is a row lookup instead of an encoder pass
//! (`hausr bench train` measures the difference). The table stops growing at a memory cap;
//! stacks beyond it are computed every time, as without the cache.

use std::collections::HashMap;

use tch::{Device, Kind, Tensor};

/// Memory the table may take on its device.
const MAX_TABLE_BYTES: usize = 64 << 20;
const INITIAL_ROWS: i64 = 1024;

pub struct PhiCache {
    rows: HashMap<[i64; 4], i64>,
    /// `[capacity, d]`; rows `0..len` hold φ of the stacks in `rows`.
    table: Tensor,
    len: i64,
    max_rows: i64,
    device: Device,
}

impl PhiCache {
    pub fn new(dim: i64, device: Device) -> PhiCache {
        let max_rows = (MAX_TABLE_BYTES as i64 / (4 * dim.max(1))).max(1);
        PhiCache {
            rows: HashMap::new(),
            table: Tensor::zeros([INITIAL_ROWS.min(max_rows), dim], (Kind::Float, device)),
            len: 0,
            max_rows,
            device,
        }
    }

    /// Distinct stacks remembered.
    #[cfg(test)]
    fn len(&self) -> usize {
        self.rows.len()
    }

    /// φ `[B, d]` of `stacks` (state indices, four per stack, oldest first); `compute` maps a
    /// `[n, 4]` i64 tensor of the stacks not yet known to their φ `[n, d]`. Call it without
    /// gradients: the rows are stored values.
    pub fn phi(&mut self, stacks: &[i64], compute: impl FnOnce(&Tensor) -> Tensor) -> Tensor {
        let mut index = Vec::with_capacity(stacks.len() / 4);
        let mut missing: Vec<i64> = Vec::new();
        let mut uncached = false;
        for stack in stacks.chunks_exact(4) {
            let key = [stack[0], stack[1], stack[2], stack[3]];
            let row = match self.rows.get(&key) {
                Some(&row) => row,
                None => {
                    let row = self.len + (missing.len() / 4) as i64;
                    if row >= self.max_rows {
                        uncached = true;
                        break;
                    }
                    self.rows.insert(key, row);
                    missing.extend_from_slice(stack);
                    row
                }
            };
            index.push(row);
        }
        if uncached {
            // Past the cap: undo this call's insertions and compute the whole batch.
            let first_new = self.len;
            self.rows.retain(|_, row| *row < first_new);
            let count = (stacks.len() / 4) as i64;
            return compute(&Tensor::from_slice(stacks).reshape([count, 4]));
        }
        if !missing.is_empty() {
            let count = (missing.len() / 4) as i64;
            let computed = compute(&Tensor::from_slice(&missing).reshape([count, 4]));
            let needed = self.len + count;
            let capacity = self.table.size()[0];
            if needed > capacity {
                let grown = (capacity * 2).max(needed).min(self.max_rows);
                let table =
                    Tensor::zeros([grown, self.table.size()[1]], (Kind::Float, self.device));
                table
                    .narrow(0, 0, self.len)
                    .copy_(&self.table.narrow(0, 0, self.len));
                self.table = table;
            }
            self.table
                .narrow(0, self.len, count)
                .copy_(&computed.to_kind(Kind::Float));
            self.len = needed;
        }
        self.table
            .index_select(0, &Tensor::from_slice(&index).to_device(self.device))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stand-in encoder with a known answer: φ of a stack is its four indices.
    fn encode(stacks: &Tensor) -> Tensor {
        stacks.to_kind(Kind::Float)
    }

    #[test]
    fn lookups_equal_fresh_computation_and_compute_each_stack_once() {
        let mut cache = PhiCache::new(4, Device::Cpu);
        let first = [1, 2, 3, 4, 5, 6, 7, 8, 1, 2, 3, 4];
        let mut computed = 0;
        let phi = cache.phi(&first, |s| {
            computed += s.size()[0];
            encode(s)
        });
        assert_eq!(computed, 2, "the repeated stack is computed once");
        assert_eq!(phi, encode(&Tensor::from_slice(&first).reshape([3, 4])));

        let second = [5, 6, 7, 8, 9, 9, 9, 9];
        let mut computed = 0;
        let phi = cache.phi(&second, |s| {
            computed += s.size()[0];
            encode(s)
        });
        assert_eq!(computed, 1, "only the new stack is computed");
        assert_eq!(phi, encode(&Tensor::from_slice(&second).reshape([2, 4])));
        assert_eq!(cache.len(), 3);
    }

    #[test]
    fn the_table_grows_past_its_first_capacity() {
        let mut cache = PhiCache::new(4, Device::Cpu);
        let stacks: Vec<i64> = (0..3000).flat_map(|i| [i, i, i, i + 1]).collect();
        let phi = cache.phi(&stacks, encode);
        assert_eq!(phi, encode(&Tensor::from_slice(&stacks).reshape([3000, 4])));
        let again = cache.phi(&stacks[..8], |_| panic!("both stacks are cached"));
        assert_eq!(
            again,
            encode(&Tensor::from_slice(&stacks[..8]).reshape([2, 4]))
        );
    }

    #[test]
    fn past_the_cap_stacks_are_computed_and_the_cache_stays_consistent() {
        let mut cache = PhiCache::new(4, Device::Cpu);
        cache.max_rows = 3;
        let phi = cache.phi(&[1, 1, 1, 1, 2, 2, 2, 2], encode);
        assert_eq!(phi.size(), [2, 4]);
        let stacks = [3, 3, 3, 3, 4, 4, 4, 4, 1, 1, 1, 1];
        let phi = cache.phi(&stacks, encode);
        assert_eq!(phi, encode(&Tensor::from_slice(&stacks).reshape([3, 4])));
        assert_eq!(
            cache.len(),
            2,
            "the batch that crossed the cap added nothing"
        );
        let phi = cache.phi(&[2, 2, 2, 2], |_| panic!("cached"));
        assert_eq!(
            phi,
            encode(&Tensor::from_slice(&[2i64, 2, 2, 2]).reshape([1, 4]))
        );
    }
}
