//! Spatial pruning for the coverage fill: for a box of candidates, which fixed points (collected
//! states and promoted failures) can be the nearest one of some candidate in the box.
//!
//! The answer is a *superset*; exact distances are then computed by
//! [`unit_sq_distance`](crate::space::unit_sq_distance) over it. So every strategy yields the same
//! minimum distances, bit for bit, and the same picks — the index changes only the speed.
//!
//! The rule that decides ([`tighten`]): let U be the smallest, over points, of the farthest a box
//! point can be from that point; a point whose nearest approach to the box exceeds U cannot be
//! nearest to anything in the box. It is applied to a superset of the candidates:
//!
//! - [`IndexStrategy::Scan`] (always available, `no_std`): all points.
//! - [`IndexStrategy::KdTree`] (feature `std`): a `kiddo` k-d tree over the points (periodic axes
//!   through kiddo's periodic boundary conditions): the nearest point to the box centre `c` at
//!   distance `d1` bounds every box point's nearest distance by `d1 + r` (r = the box's half
//!   diagonal), so all candidates — and the point attaining U — lie within `d1 + 2r` of `c`.
//!   Used for up to 8 dimensions.
//!
//! Both give the same list (the rule's result does not depend on the superset it starts from).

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
        let near = if x < lo {
            lo - x
        } else if x > hi {
            x - hi
        } else {
            0.0
        };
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

    /// Replaces `out` with the (up to) `k` points nearest to `x` (ties and order unspecified).
    pub(crate) fn nearest(&self, x: &[f64], k: usize, out: &mut Vec<u32>) {
        out.clear();
        match self {
            Pruner::Scan(s) => s.nearest(x, k, out),
            #[cfg(feature = "std")]
            Pruner::Kd(q) => q.nearest(x, k, out),
        }
    }

    /// Replaces `out` with every point within `radius` of `x` (and perhaps a few more), in
    /// ascending order.
    pub(crate) fn within(&self, x: &[f64], radius: f64, out: &mut Vec<u32>) {
        out.clear();
        let reach = radius * (1.0 + SLACK) + 1e-12;
        match self {
            Pruner::Scan(s) => {
                let reach2 = reach * reach;
                let d = s.periodic.len();
                out.extend((0..(s.points.len() / d) as u32).filter(|&j| {
                    crate::space::unit_sq_distance(s.periodic, x, &s.points[j as usize * d..(j as usize + 1) * d])
                        <= reach2
                }));
            }
            #[cfg(feature = "std")]
            Pruner::Kd(q) => q.within(x, reach, out),
        }
    }
}

pub(crate) struct Scan<'a> {
    periodic: &'a [bool],
    points: &'a [f64],
}

impl Scan<'_> {
    fn nearest(&self, x: &[f64], k: usize, out: &mut Vec<u32>) {
        let mut best: Vec<(f64, u32)> = Vec::with_capacity(k + 1);
        for (j, p) in self.points.chunks_exact(self.periodic.len()).enumerate() {
            let q = crate::space::unit_sq_distance(self.periodic, x, p);
            if best.len() < k || q < best[best.len() - 1].0 {
                let at = best.partition_point(|e| e.0 <= q);
                best.insert(at, (q, j as u32));
                best.truncate(k);
            }
        }
        out.extend(best.iter().map(|e| e.1));
    }
}

/// U for the box `[lo, hi]` over `subset`: the smallest, over those points, of the squared
/// farthest distance from the point to the box. It bounds every box point's squared distance to
/// its nearest point from above.
pub(crate) fn farthest_bound(periodic: &[bool], points: &[f64], subset: &[u32], lo: &[f64], hi: &[f64]) -> f64 {
    let d = periodic.len();
    subset
        .iter()
        .map(|&j| farthest_sq(periodic, &points[j as usize * d..(j as usize + 1) * d], lo, hi))
        .fold(f64::INFINITY, f64::min)
}

/// Squared largest distance from `x` to a point of the box `[lo, hi]`.
#[inline]
pub(crate) fn farthest_sq(periodic: &[bool], x: &[f64], lo: &[f64], hi: &[f64]) -> f64 {
    let mut s = 0.0;
    for k in 0..periodic.len() {
        let g = axis_range(periodic[k], x[k], lo[k], hi[k]).1;
        s += g * g;
    }
    s
}

/// Replaces `out` with the points of `subset` that may be nearest to some point of the box
/// `[lo, hi]`: with U the smallest, over `subset`, of the farthest a box point can be from a
/// point, those whose nearest approach to the box is within U. `subset` must contain every such
/// point and the point attaining U (true of any superset from [`Pruner`], and of the result of
/// this function for any enclosing box). Ascending order is kept.
pub(crate) fn tighten(periodic: &[bool], points: &[f64], subset: &[u32], lo: &[f64], hi: &[f64], out: &mut Vec<u32>) {
    let d = periodic.len();
    let point = |j: u32| &points[j as usize * d..(j as usize + 1) * d];
    let limit = farthest_bound(periodic, points, subset, lo, hi) * (1.0 + SLACK) + f64::MIN_POSITIVE;
    out.clear();
    out.extend(subset.iter().copied().filter(|&j| box_min_sq(periodic, point(j), lo, hi) <= limit));
}

#[cfg(feature = "std")]
mod kd {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use std::boxed::Box;
    use std::vec::Vec;

    pub(crate) trait BoxQuery {
        fn within(&self, x: &[f64], reach: f64, out: &mut Vec<u32>);
        fn nearest(&self, x: &[f64], k: usize, out: &mut Vec<u32>);
    }

    struct Tree<const K: usize> {
        tree: ImmutableKdTree<f64, K>,
        /// The period of each axis: 1 for periodic axes, far beyond the unit cube otherwise.
        period: [f64; K],
        any_periodic: bool,
    }

    impl<const K: usize> BoxQuery for Tree<K> {
        fn nearest(&self, x: &[f64], k: usize, out: &mut Vec<u32>) {
            let Some(k) = core::num::NonZero::new(k) else { return };
            let c: [f64; K] = core::array::from_fn(|i| x[i]);
            let found = if self.any_periodic {
                self.tree
                    .query(&c)
                    .periodic_boundary_condition(&self.period)
                    .nearest_n::<SquaredEuclidean<f64>>(k)
                    .execute()
            } else {
                self.tree.query(&c).nearest_n::<SquaredEuclidean<f64>>(k).execute()
            };
            out.extend(found.into_iter().map(|hit| hit.item));
        }

        fn within(&self, x: &[f64], reach: f64, out: &mut Vec<u32>) {
            let c: [f64; K] = core::array::from_fn(|i| x[i]);
            let reach2 = reach * reach;
            let found = if self.any_periodic {
                self.tree
                    .query(&c)
                    .periodic_boundary_condition(&self.period)
                    .within::<SquaredEuclidean<f64>>(reach2)
                    .execute()
            } else {
                self.tree.query(&c).within::<SquaredEuclidean<f64>>(reach2).execute()
            };
            out.extend(found.into_iter().map(|hit| hit.item));
            out.sort_unstable();
        }
    }

    fn build_k<const K: usize>(periodic: &[bool], points: &[f64]) -> Option<Box<dyn BoxQuery>> {
        // Periodic coordinates are wrapped into [0, 1) (1 and 0 are the same point on the circle).
        let wrap = |k: usize, v: f64| if periodic[k] && v >= 1.0 { v - 1.0 } else { v };
        let arrays: Vec<[f64; K]> = points.chunks_exact(K).map(|p| core::array::from_fn(|k| wrap(k, p[k]))).collect();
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
            assert!(
                near <= bn + 1e-15 && bn - near <= (hi - lo) / 1000.0 + 1e-12,
                "{periodic} {x} [{lo},{hi}] {near} {bn}"
            );
            assert!(
                far >= bf - 1e-15 && far - bf <= (hi - lo) / 1000.0 + 1e-12,
                "{periodic} {x} [{lo},{hi}] {far} {bf}"
            );
        }
    }
}
