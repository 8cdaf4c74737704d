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
use super::index::{IndexStrategy, Pruner, box_min_sq, tighten};
use crate::space::ResetSpace;

/// Target number of candidates per box.
const LEAF: u32 = 32;

/// How many fixed points nearest a box's centre give it its first upper bounds.
const SEED_POINTS: usize = 4;

/// Relative slack when skipping a pick for a box: a pick is applied unless it is clearly too far.
const SLACK: f64 = 1e-9;

/// Score of a picked candidate: below every real score.
const PICKED: f64 = -1.0;

/// A dyadic grid over the unit cube with 2^bits cells. Cell ids interleave the coordinates'
/// bits (Morton order, dimensions round-robin), so cells close in id are close in space and
/// dropping low bits of an id gives the enclosing coarser cell. Which cell a point falls in only
/// decides how candidates are grouped, never a distance.
struct Grid {
    bits: u32,
    /// `spread[k][c]`: the id bits contributed by cell `c` along dimension `k`.
    spread: Vec<Vec<u32>>,
    scale: Vec<f32>,
}

impl Grid {
    /// About `cells` cells (rounded down to a power of two).
    fn new(d: usize, cells: u32) -> Self {
        let total = 31 - cells.max(1).leading_zeros();
        let mut per_dim = vec![0u32; d];
        for l in 0..total as usize {
            per_dim[l % d] += 1;
        }
        // Level l of the id (most significant first) is bit `per_dim[k] − 1 − l / d` of
        // dimension k = l % d.
        let spread = (0..d)
            .map(|k| {
                (0..1u32 << per_dim[k])
                    .map(|c| {
                        let mut id = 0u32;
                        for l in (k..total as usize).step_by(d) {
                            let bit = (c >> (per_dim[k] - 1 - (l / d) as u32)) & 1;
                            id |= bit << (total as usize - 1 - l);
                        }
                        id
                    })
                    .collect()
            })
            .collect();
        let scale = per_dim.iter().map(|&b| (1u32 << b) as f32).collect();
        Self { bits: total, spread, scale }
    }

    /// The cell of a point of the unit cube.
    fn cell(&self, p: impl Iterator<Item = f32>) -> u32 {
        let mut id = 0u32;
        for ((v, table), &scale) in p.zip(&self.spread).zip(&self.scale) {
            // v < 1, so v · 2^b < 2^b (scaling by a power of two is exact); min() guards v = 1.
            id |= table[((v * scale) as usize).min(table.len() - 1)];
        }
        id
    }
}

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

        let grid = Grid::new(d, (count / LEAF).max(1));
        let total_bits = grid.bits;
        let cells = 1usize << total_bits;
        let mut cell_ids = Vec::with_capacity(n);
        let mut counts = vec![0u32; cells + 1];
        for p in aos.chunks_exact(d) {
            let c = grid.cell(p.iter().copied());
            cell_ids.push(c);
            counts[c as usize + 1] += 1;
        }
        for c in 0..cells {
            counts[c + 1] += counts[c];
        }
        // Non-empty cells only.
        let mut start: Vec<u32> = counts.to_vec();
        start.dedup();
        // Stable counting sort by cell (within a cell, ascending original index), in two passes
        // so that memory is touched in a cache-friendly order: first by the top bits of the
        // cell id into buckets (sequential writes to a few hundred streams), then within each
        // bucket to the final position (writes confined to the bucket's range).
        let top = total_bits.min(8);
        let low = total_bits - top;
        let mut bucket_start = vec![0u32; (1usize << top) + 1];
        for &c in &cell_ids {
            bucket_start[(c >> low) as usize + 1] += 1;
        }
        for b in 0..1usize << top {
            bucket_start[b + 1] += bucket_start[b];
        }
        let (mut b_index, mut b_cell, mut b_aos) = (vec![0u32; n], vec![0u32; n], vec![0f32; n * d]);
        let mut fill = bucket_start.clone();
        for (i, (&c, p)) in cell_ids.iter().zip(aos.chunks_exact(d)).enumerate() {
            let at = &mut fill[(c >> low) as usize];
            let q = *at as usize;
            *at += 1;
            b_index[q] = i as u32;
            b_cell[q] = c;
            b_aos[q * d..(q + 1) * d].copy_from_slice(p);
        }
        drop(cell_ids);
        drop(aos);
        let mut index = vec![0u32; n];
        let mut coords = vec![0f32; n * d];
        let mut next = counts;
        for q in 0..n {
            let c = b_cell[q] as usize;
            let pos = next[c] as usize;
            next[c] += 1;
            index[pos] = b_index[q];
            for k in 0..d {
                coords[k * n + pos] = b_aos[q * d + k];
            }
        }
        drop((b_index, b_cell, b_aos));
        let boxes = start.len() - 1;
        let (mut lo, mut hi) = (vec![f64::INFINITY; boxes * d], vec![f64::NEG_INFINITY; boxes * d]);
        for b in 0..boxes {
            for k in 0..d {
                let (mut l, mut h) = (f32::INFINITY, f32::NEG_INFINITY);
                for &v in &coords[k * n + start[b] as usize..k * n + start[b + 1] as usize] {
                    l = if v < l { v } else { l };
                    h = if v > h { v } else { h };
                }
                lo[b * d + k] = l as f64;
                hi[b * d + k] = h as f64;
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
    /// Returns the box's new largest squared distance.
    fn apply(&self, b: usize, periodic: &[bool], p: &[f64], dsq: &mut [f64], acc: &mut Vec<f64>) -> f64 {
        match self.d {
            1 => self.apply_fixed::<1>(b, periodic, p, dsq),
            2 => self.apply_fixed::<2>(b, periodic, p, dsq),
            3 => self.apply_fixed::<3>(b, periodic, p, dsq),
            4 => self.apply_fixed::<4>(b, periodic, p, dsq),
            5 => self.apply_fixed::<5>(b, periodic, p, dsq),
            6 => self.apply_fixed::<6>(b, periodic, p, dsq),
            7 => self.apply_fixed::<7>(b, periodic, p, dsq),
            8 => self.apply_fixed::<8>(b, periodic, p, dsq),
            _ => self.apply_any(b, periodic, p, dsq, acc),
        }
    }

    /// [`Self::apply`] for `D` dimensions known at compile time: one pass over the candidates,
    /// the per-dimension sum unrolled. Same arithmetic, in the same order, as `apply_any`.
    #[inline(always)]
    fn apply_fixed<const D: usize>(&self, b: usize, periodic: &[bool], p: &[f64], dsq: &mut [f64]) -> f64 {
        let r = self.range(b);
        let len = r.len();
        let cols: [&[f32]; D] = core::array::from_fn(|k| &self.coords[k * self.n + r.start..][..len]);
        // min(g, wrap − g) is g.min(1 − g) on periodic axes and g elsewhere (∞ − g = ∞), with
        // no branch, so the loop over candidates vectorizes.
        let wrap: [f64; D] = core::array::from_fn(|k| if periodic[k] { 1.0 } else { f64::INFINITY });
        let pk: [f64; D] = core::array::from_fn(|k| p[k]);
        let out = &mut dsq[r];
        for i in 0..len {
            let mut s = 0.0;
            for k in 0..D {
                let g = (cols[k][i] as f64 - pk[k]).abs();
                let w = wrap[k] - g;
                let g = if w < g { w } else { g };
                s += g * g;
            }
            out[i] = if s < out[i] { s } else { out[i] };
        }
        out.iter().fold(PICKED, |max, &m| if m > max { m } else { max })
    }

    /// [`Self::apply`] for any number of dimensions, a pass per dimension into `acc`.
    fn apply_any(&self, b: usize, periodic: &[bool], p: &[f64], dsq: &mut [f64], acc: &mut Vec<f64>) -> f64 {
        let r = self.range(b);
        acc.clear();
        acc.resize(r.len(), 0.0);
        for k in 0..self.d {
            let col = &self.coords[k * self.n + r.start..k * self.n + r.end];
            let (pk, wrap) = (p[k], if periodic[k] { 1.0 } else { f64::INFINITY });
            for (a, &v) in acc.iter_mut().zip(col) {
                let g = (v as f64 - pk).abs();
                let w = wrap - g;
                let g = if w < g { w } else { g };
                *a += g * g;
            }
        }
        let mut max = PICKED;
        for (x, &a) in dsq[r].iter_mut().zip(acc.iter()) {
            let m = if a < *x { a } else { *x };
            *x = m;
            max = if m > max { m } else { max };
        }
        max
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
    /// Largest squared distance of an unpicked candidate (an upper bound until `exact`).
    max_dsq: f64,
    /// How many picks have been applied.
    applied: u32,
    /// Whether the candidates' distances to the fixed points have been computed.
    exact: bool,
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

    // Exact distances to the fixed points wait until a box nears the top; until then each box
    // holds upper bounds: the distances to the few fixed points nearest its centre.
    let pruner = (!fixed.is_empty()).then(|| Pruner::new(strategy, periodic, fixed));
    let standing_of = |b: usize, dsq: &[f64], applied: u32, exact: bool| -> (Standing, Key) {
        let r = boxes.range(b);
        let mut max_dsq = PICKED;
        let mut best = Key { score: f64::NEG_INFINITY, index: u32::MAX, pos: r.start as u32, block: b as u32 };
        for pos in r.clone() {
            let x = dsq[pos];
            if x > max_dsq {
                max_dsq = x;
            }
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
        (Standing { max_dsq, applied, exact }, best)
    };

    let mut centre = vec![0.0; d];
    let mut superset = Vec::new();
    let mut standing = Vec::with_capacity(boxes.count());
    let mut heap = BinaryHeap::with_capacity(boxes.count());
    for b in 0..boxes.count() {
        let r = boxes.range(b);
        let first = Key { score: f64::INFINITY, index: boxes.index[r.start], pos: r.start as u32, block: b as u32 };
        match &pruner {
            // Nothing to be far from: every distance is +inf and already exact.
            None => standing.push(Standing { max_dsq: f64::INFINITY, applied: 0, exact: true }),
            Some(pruner) => {
                let (lo, hi) = boxes.bounds(b);
                for k in 0..d {
                    centre[k] = 0.5 * (lo[k] + hi[k]);
                }
                pruner.nearest(&centre, SEED_POINTS, &mut near);
                for &j in &near {
                    boxes.apply(b, periodic, &fixed[j as usize * d..(j as usize + 1) * d], &mut dsq, &mut acc);
                }
                let (st, key) = standing_of(b, &dsq, 0, false);
                standing.push(st);
                heap.push(key);
                continue;
            }
        }
        heap.push(first);
    }

    let mut picks: Vec<(u32, Vec<f64>)> = Vec::with_capacity(n);
    while picks.len() < n {
        let Some(top) = heap.pop() else { break };
        let b = top.block as usize;
        let st = standing[b];
        if !st.exact || (st.applied as usize) < picks.len() {
            let (lo, hi) = boxes.bounds(b);
            let mut max_dsq = st.max_dsq;
            let mut from = st.applied as usize;
            if !st.exact {
                // First time near the top: exact distances to the fixed points, then every pick.
                // Every candidate's nearest fixed point is within its bound, so within
                // √max_dsq + r of the box centre (r: the box's half diagonal).
                if let Some(pruner) = &pruner {
                    let (mut r2, mut centre) = (0.0, Vec::with_capacity(d));
                    for k in 0..d {
                        centre.push(0.5 * (lo[k] + hi[k]));
                        r2 += 0.25 * (hi[k] - lo[k]) * (hi[k] - lo[k]);
                    }
                    pruner.within(&centre, libm::sqrt(max_dsq) + libm::sqrt(r2), &mut superset);
                    tighten(periodic, fixed, &superset, lo, hi, &mut near);
                }
                for &j in &near {
                    max_dsq =
                        boxes.apply(b, periodic, &fixed[j as usize * d..(j as usize + 1) * d], &mut dsq, &mut acc);
                }
                from = 0;
            }
            // Apply the picks made since the last refresh, skipping those too far to matter.
            for (_, p) in &picks[from..] {
                if box_min_sq(periodic, p, lo, hi) <= max_dsq * (1.0 + SLACK) {
                    max_dsq = boxes.apply(b, periodic, p, &mut dsq, &mut acc);
                }
            }
            let (s, key) = standing_of(b, &dsq, picks.len() as u32, true);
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
        let (s, key) = standing_of(b, &dsq, picks.len() as u32, true);
        standing[b] = s;
        heap.push(key);
    }
    picks
}
