//! Breadth-first search, the one every grid and transition table in scenes goes through: a
//! scene's shortest paths, a random room's connectedness and the renderer's rooms and groups.

/// Breadth-first search from the nodes in `queue`, which the caller has already marked as
/// reached. Each node taken from the queue offers its `neighbours`; `reach(from, to)` tells
/// whether `to` is reached for the first time (and records it), which queues it. On return
/// `queue` holds every node reached, in the order found.
pub(crate) fn breadth_first<N: IntoIterator<Item = usize>>(
    queue: &mut Vec<usize>,
    mut neighbours: impl FnMut(usize) -> N,
    mut reach: impl FnMut(usize, usize) -> bool,
) {
    let mut head = 0;
    while head < queue.len() {
        let here = queue[head];
        head += 1;
        for next in neighbours(here) {
            if reach(here, next) {
                queue.push(next);
            }
        }
    }
}
