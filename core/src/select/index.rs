//! Spatial pruning for the coverage fill: for a box of candidates, which fixed points (collected
//! states and promoted failures) can be the nearest one of some candidate in the box.
//!
//! The answer is a *superset*; exact distances are then computed by
//! [`unit_sq_distance`](crate::space::unit_sq_distance) over it. So every strategy yields the same
//! minimum distances, bit for bit, and the same picks — the index changes only the speed.
//!
//! - [`IndexStrategy::Scan`] (always available, `no_std`): for each box, one pass over the points.
//!   Let U be the smallest over points of the farthest a box point can be from it; a point whose
//!   box distance exceeds U cannot be nearest to anything in the box.
//! - [`IndexStrategy::KdTree`] (feature `std`): a `kiddo` k-d tree over the points (periodic axes
//!   through kiddo's periodic boundary conditions): the nearest point to the box centre `c` at
//!   distance `d1` bounds every box point's nearest distance by `d1 + r` (r = the box's half
//!   diagonal), so all candidates lie within `d1 + 2r` of `c`. Used for up to 8 dimensions.

use alloc::vec::Vec;

use crate::space::axis_gap;

/// Which spatial index prunes the nearest-point search. All give identical picks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IndexStrategy {
    /// k-d tree when available and worthwhile (feature `std`, ≤ 8 dimensions, ≥ 64 points), else scan.
    #[default]
    Auto,
    /// The `kiddo` k-d tree; falls back to the scan without feature `std` or above 8 dimensions.
    KdTree,
    /// The `no_std` scan.
    Scan,
}

/// Relative slack on pruning radii, far above the rounding error of any distance computed here
/// or in kiddo, so rounding can never drop a true nearest point.
const SLACK: f64 = 1e-9;

/// The smallest and largest separation, on one axis, between `x` and a point of `[lo, hi]`.
#[inline]
pub(crate) fn axis_range(periodic: bool, x: f64, lo: f64, hi: f64) -> (f64, f64) {
    let far_end = axis_gap(periodic, x, lo).max(axis_gap(periodic, x, hi));
    if periodic {
        let inside = x >= lo && x <= hi;
        let near = if inside { 0.0 } else { axis_gap(true, x, lo).min(axis_gap(true, x, hi)) };
        // The point antipodal to x is half a period away; if the interval holds it, that is the max.
        let anti = if x < 0.5 { x + 0.5 } else { x - 0.5 };
        let far = if anti >= lo && anti <= hi { 0.5 } else { far_end };
        (near, far)
    } else {
        let near = if x < lo { lo - x } else if x > hi { x - hi } else { 0.0 };
        (near, far_end)
    }
}

/// Squared smallest distance from `x` to the box `[lo, hi]`.
#[inline]
pub(crate) fn box_min_sq(periodic: &[bool], x: &[f64], lo: &[f64], hi: &[f64]) -> f64 {
    let mut s = 0.0;
    for k in 0..periodic.len() {
        let g = axis_range(periodic[k], x[k], lo[k], hi[k]).0;
        s += g * g;
    }
    s
}

/// A source of candidate nearest points for boxes.
pub(crate) enum Pruner<'a> {
    Scan(Scan<'a>),
    #[cfg(feature = "std")]
    Kd(std::boxed::Box<dyn kd::BoxQuery + 'a>),
}

impl<'a> Pruner<'a> {
    /// Builds the index over `points` (point-major unit coordinates, `periodic.len()` per point).
    pub(crate) fn new(strategy: IndexStrategy, periodic: &'a [bool], points: &'a [f64]) -> Self {
        let n = points.len() / periodic.len();
        let want_kd = match strategy {
            IndexStrategy::Auto => n >= 64,
            IndexStrategy::KdTree => true,
            IndexStrategy::Scan => false,
        };
        #[cfg(feature = "std")]
        if want_kd
            && n > 0
            && let Some(q) = kd::build(periodic, points)
        {
            return Pruner::Kd(q);
        }
        let _ = want_kd;
        Pruner::Scan(Scan { periodic, points })
    }

    /// Appends to `out` the indices of every point that may be nearest to some point of the box.
    pub(crate) fn for_box(&self, lo: &[f64], hi: &[f64], out: &mut Vec<u32>) {
        out.clear();
        match self {
            Pruner::Scan(s) => s.for_box(lo, hi, out),
            #[cfg(feature = "std")]
            Pruner::Kd(q) => q.for_box(lo, hi, out),
        }
    }
}

pub(crate) struct Scan<'a> {
    periodic: &'a [bool],
    points: &'a [f64],
}

impl Scan<'_> {
    fn for_box(&self, lo: &[f64], hi: &[f64], out: &mut Vec<u32>) {
        let d = self.periodic.len();
        let mut best_far = f64::INFINITY;
        for p in self.points.chunks_exact(d) {
            let mut far = 0.0;
            for k in 0..d {
                let g = axis_range(self.periodic[k], p[k], lo[k], hi[k]).1;
                far += g * g;
            }
            best_far = best_far.min(far);
        }
        let limit = best_far * (1.0 + SLACK) + f64::MIN_POSITIVE;
        for (i, p) in self.points.chunks_exact(d).enumerate() {
            if box_min_sq(self.periodic, p, lo, hi) <= limit {
                out.push(i as u32);
            }
        }
    }
}

#[cfg(feature = "std")]
mod kd {
    use super::SLACK;
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use std::boxed::Box;
    use std::vec::Vec;

    pub(crate) trait BoxQuery {
        fn for_box(&self, lo: &[f64], hi: &[f64], out: &mut Vec<u32>);
    }

    struct Tree<const K: usize> {
        tree: ImmutableKdTree<f64, K>,
        /// The period of each axis: 1 for periodic axes, far beyond the unit cube otherwise.
        period: [f64; K],
        any_periodic: bool,
    }

    impl<const K: usize> BoxQuery for Tree<K> {
        fn for_box(&self, lo: &[f64], hi: &[f64], out: &mut Vec<u32>) {
            let mut c = [0.0; K];
            let mut r2 = 0.0;
            for k in 0..K {
                c[k] = 0.5 * (lo[k] + hi[k]);
                let h = 0.5 * (hi[k] - lo[k]);
                r2 += h * h;
            }
            let r = libm::sqrt(r2);
            let d1 = if self.any_periodic {
                self.tree.query(&c).periodic_boundary_condition(&self.period).nearest_one::<SquaredEuclidean<f64>>().execute().distance
            } else {
                self.tree.query(&c).nearest_one::<SquaredEuclidean<f64>>().execute().distance
            };
            let reach = (libm::sqrt(d1) + 2.0 * r) * (1.0 + SLACK) + 1e-12;
            let reach2 = reach * reach;
            let found = if self.any_periodic {
                self.tree.query(&c).periodic_boundary_condition(&self.period).within::<SquaredEuclidean<f64>>(reach2).execute()
            } else {
                self.tree.query(&c).within::<SquaredEuclidean<f64>>(reach2).execute()
            };
            out.extend(found.into_iter().map(|hit| hit.item));
        }
    }

    fn build_k<const K: usize>(periodic: &[bool], points: &[f64]) -> Option<Box<dyn BoxQuery>> {
        // Periodic coordinates are wrapped into [0, 1) (1 and 0 are the same point on the circle).
        let wrap = |k: usize, v: f64| if periodic[k] && v >= 1.0 { v - 1.0 } else { v };
        let arrays: Vec<[f64; K]> =
            points.chunks_exact(K).map(|p| core::array::from_fn(|k| wrap(k, p[k]))).collect();
        let tree = ImmutableKdTree::<f64, K>::new_from_slice(&arrays).ok()?;
        let period = core::array::from_fn(|k| if periodic[k] { 1.0 } else { 64.0 });
        Some(Box::new(Tree { tree, period, any_periodic: periodic.iter().any(|&p| p) }))
    }

    /// A k-d tree for 1 to 8 dimensions; `None` above that (the caller scans instead).
    pub(crate) fn build(periodic: &[bool], points: &[f64]) -> Option<Box<dyn BoxQuery>> {
        match periodic.len() {
            1 => build_k::<1>(periodic, points),
            2 => build_k::<2>(periodic, points),
            3 => build_k::<3>(periodic, points),
            4 => build_k::<4>(periodic, points),
            5 => build_k::<5>(periodic, points),
            6 => build_k::<6>(periodic, points),
            7 => build_k::<7>(periodic, points),
            8 => build_k::<8>(periodic, points),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_range_matches_brute_force() {
        let mut g = crate::rng::SplitMix64::new(3);
        for _ in 0..20_000 {
            let periodic = g.next_f64() < 0.5;
            let (a, b) = (g.next_f64(), g.next_f64());
            let (lo, hi) = (a.min(b), a.max(b));
            let x = g.next_f64();
            let (near, far) = axis_range(periodic, x, lo, hi);
            let (mut bn, mut bf) = (f64::INFINITY, 0.0f64);
            for j in 0..=1000 {
                let y = lo + (hi - lo) * j as f64 / 1000.0;
                let s = axis_gap(periodic, x, y);
                bn = bn.min(s);
                bf = bf.max(s);
            }
            assert!(near <= bn + 1e-15 && bn - near <= (hi - lo) / 1000.0 + 1e-12, "{periodic} {x} [{lo},{hi}] {near} {bn}");
            assert!(far >= bf - 1e-15 && far - bf <= (hi - lo) / 1000.0 + 1e-12, "{periodic} {x} [{lo},{hi}] {far} {bf}");
        }
    }
}
