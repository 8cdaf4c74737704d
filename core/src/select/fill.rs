//! The coverage-fill engine: exact farthest-point selection over up to millions of Sobol
//! candidates, fast.
//!
//! The plain method keeps every candidate's distance to the nearest chosen point and, per pick,
//! rescans all C candidates: O(C·M). Here candidates are sorted into small boxes (a dyadic grid
//! over the unit cube — Sobol points fill it almost perfectly evenly), and
//!
//! - initial distances to the fixed points (collected ∪ promoted) are computed per box against
//!   only the points that can be nearest to something in the box ([`super::index`]);
//! - boxes sit in a max-heap keyed by their best score at their last refresh. Distances only
//!   shrink, so a key is an upper bound; a box is brought up to date (the picks made since its
//!   last refresh applied) only when it reaches the top, and a pick farther from the box than
//!   the box's current maximum cannot change it and is skipped without touching its candidates.
//!   When the top box is up to date its best candidate is the global argmax.
//!
//! Heap keys order by (score, lowest candidate index), and within a box candidates are stored in
//! ascending index order, so ties go to the lowest candidate index exactly as in the plain method.
//! Distances are squared normalized distances summed in dimension order, the same arithmetic as
//! [`unit_sq_distance`](crate::space::unit_sq_distance), so the picks equal the plain method's
//! bit for bit.

use alloc::collections::BinaryHeap;
use alloc::vec;
use alloc::vec::Vec;
use core::cmp::{Ordering, Reverse};

use super::hardness::Weights;
use super::index::{IndexStrategy, Pruner, box_min_sq};
use crate::space::ResetSpace;

/// Target number of candidates per box.
const LEAF: u32 = 128;

/// Relative slack when skipping a pick for a box: a pick is applied unless it is clearly too far.
const SLACK: f64 = 1e-9;

/// Score of a picked candidate: below every real score.
const PICKED: f64 = -1.0;

/// Candidates sorted into boxes, coordinates stored per dimension (structure of arrays).
struct Boxes {
    d: usize,
    n: usize,
    /// `coords[k * n + pos]`: dimension `k` of the candidate at sorted position `pos`.
    coords: Vec<f32>,
    /// Original (Sobol) index of the candidate at each sorted position.
    index: Vec<u32>,
    /// Box `b` holds positions `start[b] .. start[b + 1]`.
    start: Vec<u32>,
    /// Bounding boxes, `d` values per box.
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl Boxes {
    fn new(d: usize, count: u32, seed: u32) -> Self {
        let n = count as usize;
        let mut aos = Vec::new();
        crate::sobol::unit_points_f32(d, seed, 0, count, &mut aos);

        // A dyadic grid with about n / LEAF cells, bits dealt to dimensions round-robin.
        let cells_wanted = (count / LEAF).max(1);
        let total_bits = 31 - cells_wanted.leading_zeros();
        let mut bits = vec![0u32; d];
        for b in 0..total_bits as usize {
            bits[b % d] += 1;
        }
        let cell_of = |p: &[f32]| -> u32 {
            let mut id = 0u32;
            for k in 0..d {
                if bits[k] > 0 {
                    let m = 1u32 << bits[k];
                    let c = ((p[k] as f64 * m as f64) as u32).min(m - 1);
                    id = (id << bits[k]) | c;
                }
            }
            id
        };
        let cells = 1usize << total_bits;
        let mut cell_ids = Vec::with_capacity(n);
        let mut counts = vec![0u32; cells + 1];
        for p in aos.chunks_exact(d) {
            let c = cell_of(p);
            cell_ids.push(c);
            counts[c as usize + 1] += 1;
        }
        for c in 0..cells {
            counts[c + 1] += counts[c];
        }
        let mut start: Vec<u32> = counts.to_vec();
        start.dedup();
        // Stable counting sort: within a cell, ascending original index.
        let mut index = vec![0u32; n];
        let mut next = counts;
        for (i, &c) in cell_ids.iter().enumerate() {
            index[next[c as usize] as usize] = i as u32;
            next[c as usize] += 1;
        }
        drop(cell_ids);
        let mut coords = vec![0f32; n * d];
        for (pos, &i) in index.iter().enumerate() {
            for k in 0..d {
                coords[k * n + pos] = aos[i as usize * d + k];
            }
        }
        drop(aos);
        let boxes = start.len() - 1;
        let (mut lo, mut hi) = (vec![f64::INFINITY; boxes * d], vec![f64::NEG_INFINITY; boxes * d]);
        for b in 0..boxes {
            for k in 0..d {
                for &v in &coords[k * n + start[b] as usize..k * n + start[b + 1] as usize] {
                    lo[b * d + k] = lo[b * d + k].min(v as f64);
                    hi[b * d + k] = hi[b * d + k].max(v as f64);
                }
            }
        }
        Self { d, n, coords, index, start, lo, hi }
    }

    fn count(&self) -> usize {
        self.start.len() - 1
    }

    fn range(&self, b: usize) -> core::ops::Range<usize> {
        self.start[b] as usize..self.start[b + 1] as usize
    }

    fn bounds(&self, b: usize) -> (&[f64], &[f64]) {
        (&self.lo[b * self.d..(b + 1) * self.d], &self.hi[b * self.d..(b + 1) * self.d])
    }

    fn unit(&self, pos: usize) -> Vec<f64> {
        (0..self.d).map(|k| self.coords[k * self.n + pos] as f64).collect()
    }

    /// `dsq[i] = min(dsq[i], ‖candidate i − p‖²)` for the positions of box `b`; `acc` is scratch.
    fn apply(&self, b: usize, periodic: &[bool], p: &[f64], dsq: &mut [f64], acc: &mut Vec<f64>) {
        let r = self.range(b);
        acc.clear();
        acc.resize(r.len(), 0.0);
        for k in 0..self.d {
            let col = &self.coords[k * self.n + r.start..k * self.n + r.end];
            let pk = p[k];
            if periodic[k] {
                for (a, &v) in acc.iter_mut().zip(col) {
                    let g = (v as f64 - pk).abs();
                    let g = g.min(1.0 - g);
                    *a += g * g;
                }
            } else {
                for (a, &v) in acc.iter_mut().zip(col) {
                    let g = (v as f64 - pk).abs();
                    *a += g * g;
                }
            }
        }
        for (x, &a) in dsq[r].iter_mut().zip(acc.iter()) {
            *x = x.min(a);
        }
    }
}

/// A box's standing in the heap: its best score and that candidate's original index.
#[derive(Clone, Copy, Debug)]
struct Key {
    score: f64,
    /// Original index of the best candidate (tie-break: lower first).
    index: u32,
    /// Its sorted position.
    pos: u32,
    block: u32,
}

impl PartialEq for Key {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Key {
    fn cmp(&self, other: &Self) -> Ordering {
        self.score.total_cmp(&other.score).then(Reverse(self.index).cmp(&Reverse(other.index)))
    }
}

/// Per-box state between refreshes.
#[derive(Clone, Copy)]
struct Standing {
    /// Largest squared distance of an unpicked candidate (for skipping far picks).
    max_dsq: f64,
    /// How many picks have been applied.
    applied: u32,
}

/// Picks `n` candidates of the Sobol set `(seed, 0..count)` by farthest-point selection from
/// `fixed` (point-major unit coordinates) and from each other. Returns each pick's candidate
/// index and unit coordinates, in pick order. `count ≥ n`.
pub(crate) fn farthest_points(
    space: &ResetSpace,
    fixed: &[f64],
    count: u32,
    seed: u32,
    n: usize,
    weights: &Weights,
    strategy: IndexStrategy,
) -> Vec<(u32, Vec<f64>)> {
    if n == 0 {
        return Vec::new();
    }
    let periodic = space.periodic_mask();
    let d = space.len();
    let boxes = Boxes::new(d, count, seed);
    let mut dsq = vec![f64::INFINITY; boxes.n];
    let mut acc = Vec::new();
    let mut near = Vec::new();

    // Initial distances to the fixed points, box by box.
    let pruner = Pruner::new(strategy, periodic, fixed);
    if !fixed.is_empty() {
        for b in 0..boxes.count() {
            let (lo, hi) = boxes.bounds(b);
            pruner.for_box(lo, hi, &mut near);
            for &j in &near {
                boxes.apply(b, periodic, &fixed[j as usize * d..(j as usize + 1) * d], &mut dsq, &mut acc);
            }
        }
    }
    drop(pruner);

    // Score factors (1 + bias·h)² per candidate, when the fill is biased.
    let factor: Option<Vec<f64>> = (!weights.is_uniform()).then(|| {
        let mut f = vec![1.0; boxes.n];
        let hist = weights.points();
        let reach = weights.bandwidth_sq() * (1.0 + SLACK);
        for b in 0..boxes.count() {
            let (lo, hi) = boxes.bounds(b);
            near.clear();
            near.extend(
                (0..(hist.len() / d) as u32)
                    .filter(|&i| box_min_sq(periodic, &hist[i as usize * d..(i as usize + 1) * d], lo, hi) <= reach),
            );
            for pos in boxes.range(b) {
                let h = weights.hardness_over(&boxes.unit(pos), near.iter().copied());
                f[pos] = weights.score_factor(h);
            }
        }
        f
    });

    let standing_of = |b: usize, dsq: &[f64], applied: u32| -> (Standing, Key) {
        let r = boxes.range(b);
        let mut max_dsq = PICKED;
        let mut best = Key { score: f64::NEG_INFINITY, index: u32::MAX, pos: r.start as u32, block: b as u32 };
        for pos in r.clone() {
            let x = dsq[pos];
            max_dsq = max_dsq.max(x);
            let s = match &factor {
                Some(f) if x >= 0.0 => x * f[pos],
                _ => x,
            };
            // Ascending positions are ascending indices: a strict `>` keeps the lowest on ties.
            if s > best.score {
                best.score = s;
                best.index = boxes.index[pos];
                best.pos = pos as u32;
            }
        }
        (Standing { max_dsq, applied }, best)
    };

    let mut standing = Vec::with_capacity(boxes.count());
    let mut heap = BinaryHeap::with_capacity(boxes.count());
    for b in 0..boxes.count() {
        let (s, key) = standing_of(b, &dsq, 0);
        standing.push(s);
        heap.push(key);
    }

    let mut picks: Vec<(u32, Vec<f64>)> = Vec::with_capacity(n);
    while picks.len() < n {
        let Some(top) = heap.pop() else { break };
        let b = top.block as usize;
        let st = standing[b];
        if (st.applied as usize) < picks.len() {
            // Stale: apply the picks made since the last refresh, skipping those too far to matter.
            let (lo, hi) = boxes.bounds(b);
            let mut max_dsq = st.max_dsq;
            for (_, p) in &picks[st.applied as usize..] {
                if box_min_sq(periodic, p, lo, hi) <= max_dsq * (1.0 + SLACK) {
                    boxes.apply(b, periodic, p, &mut dsq, &mut acc);
                    max_dsq = boxes.range(b).map(|pos| dsq[pos]).fold(PICKED, f64::max);
                }
            }
            let (s, key) = standing_of(b, &dsq, picks.len() as u32);
            standing[b] = s;
            heap.push(key);
            continue;
        }
        // Up to date and on top: its best candidate is the global argmax.
        let pos = top.pos as usize;
        let unit = boxes.unit(pos);
        dsq[pos] = PICKED; // `apply` keeps it: min(PICKED, distance) = PICKED
        boxes.apply(b, periodic, &unit, &mut dsq, &mut acc);
        picks.push((top.index, unit));
        let (s, key) = standing_of(b, &dsq, picks.len() as u32);
        standing[b] = s;
        heap.push(key);
    }
    picks
}
