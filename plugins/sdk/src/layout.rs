//! Layout helpers for plugin authors: footprints that recur across tasks and a deterministic
//! rule that keeps two objects apart, so every point of a reset space has a feasible placement
//! (the planner samples the whole space; rejection sampling is not an option). All maths goes
//! through `libm`, so the results are the same natively and in WebAssembly.

use mulligan_core::task::{Point, Table, shapes};

/// The outer outline of a nut with a handle, in the nut's frame: the body (`body`: the square's
/// side for a square nut, or the diameter for a round one, `round` choosing which) and a handle
/// `handle_width` wide reaching `reach` from the centre along the nut's `+x`.
pub fn nut_with_handle(body: f64, round: bool, handle_width: f64, reach: f64) -> Vec<Point> {
    let (r, hw) = (body / 2.0, handle_width / 2.0);
    let mut out = vec![Point { x: reach, y: -hw }, Point { x: reach, y: hw }];
    if round {
        // The rim from where the handle's top edge meets it, counter-clockwise round to its bottom edge.
        let start = libm::asin(hw / r);
        let steps = 48;
        for i in 0..=steps {
            let a = start + (std::f64::consts::TAU - 2.0 * start) * i as f64 / steps as f64;
            out.push(Point { x: r * libm::cos(a), y: r * libm::sin(a) });
        }
    } else {
        out.extend([Point { x: r, y: hw }, Point { x: r, y: r }, Point { x: -r, y: r }]);
        out.extend([Point { x: -r, y: -r }, Point { x: r, y: -r }, Point { x: r, y: -hw }]);
    }
    out
}

/// A square hole of side `side`, or a round one of diameter `side`, centred on the origin.
pub fn hole(side: f64, round: bool) -> Vec<Point> {
    if round { shapes::circle_at(0.0, 0.0, side / 2.0, 48) } else { shapes::rect(side, side) }
}

/// The box `|x| <= half.x, |y| <= half.y` (returned as `half`) in which the centre of an object
/// with these `outlines` (in its own frame) keeps every outline on `table`, at any yaw and
/// `clearance` (m) inside the edge: half the table less the outlines' farthest point from the
/// centre (for a nut with a handle, a corner of the handle, not the handle's reach).
pub fn centre_box(table: &Table, outlines: &[Vec<Point>], clearance: f64) -> Point {
    let reach = outlines.iter().flatten().map(|p| libm::hypot(p.x, p.y)).fold(0.0, f64::max) + clearance;
    Point { x: table.width / 2.0 - reach, y: table.depth / 2.0 - reach }
}

/// Moves `mover` so that it is at least `min` (m) from `fixed`, staying inside the box
/// `|x| <= half.x, |y| <= half.y`. If it already is, it is returned unchanged. Otherwise it goes
/// to the circle of radius `min` around `fixed`, in the direction of the original offset if that
/// point is inside the box, else in the nearest direction (searched in steps of 1°, alternating
/// sides, counter-clockwise first) that is. Deterministic; `None` if no direction fits.
pub fn keep_apart(mover: Point, fixed: Point, min: f64, half: Point) -> Option<Point> {
    let (dx, dy) = (mover.x - fixed.x, mover.y - fixed.y);
    if libm::hypot(dx, dy) >= min {
        return Some(mover);
    }
    // A state exactly on top of the fixed object is pushed along +x.
    let base = if dx == 0.0 && dy == 0.0 { 0.0 } else { libm::atan2(dy, dx) };
    let inside = |p: Point| p.x.abs() <= half.x && p.y.abs() <= half.y;
    (0..=180).flat_map(|k| [k, -k]).map(|k| base + f64::from(k) * (std::f64::consts::PI / 180.0)).find_map(|a| {
        let p = Point { x: fixed.x + min * libm::cos(a), y: fixed.y + min * libm::sin(a) };
        inside(p).then_some(p)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keep_apart_moves_only_what_is_too_close() {
        let half = Point { x: 0.3, y: 0.3 };
        let far = Point { x: -0.2, y: 0.0 };
        assert_eq!(keep_apart(far, Point { x: 0.1, y: 0.0 }, 0.133, half), Some(far));
        let near = keep_apart(Point { x: 0.05, y: 0.0 }, Point { x: 0.1, y: 0.0 }, 0.133, half).unwrap();
        assert!((near.x - (0.1 - 0.133)).abs() < 1e-12 && near.y.abs() < 1e-12);
        // Pushed straight up would leave the box: it turns towards the centre instead.
        let edge = keep_apart(Point { x: 0.0, y: 0.25 }, Point { x: 0.0, y: 0.2 }, 0.133, half).unwrap();
        assert!(edge.y.abs() <= 0.3 && (edge.x.hypot(edge.y - 0.2) - 0.133).abs() < 1e-12);
        assert_eq!(keep_apart(Point { x: 0.0, y: 0.0 }, Point { x: 0.0, y: 0.0 }, 1.0, half), None);
    }

    #[test]
    fn the_centre_box_keeps_the_farthest_corner_on_the_table() {
        let table = Table { width: 0.8, depth: 0.6 };
        let nut = nut_with_handle(0.0875, false, 0.03175, 0.07925);
        let half = centre_box(&table, &[nut.clone(), hole(0.0455, false)], 1e-3);
        let corner = 0.07925f64.hypot(0.03175 / 2.0) + 1e-3;
        assert!((half.x - (0.4 - corner)).abs() < 1e-15 && (half.y - (0.3 - corner)).abs() < 1e-15, "{half:?}");
        // At the box's corner, turned any way, every point of the outline stays on the table.
        for k in 0..3600 {
            let (s, c) = libm::sincos(f64::from(k) * std::f64::consts::TAU / 3600.0);
            for p in &nut {
                let (x, y) = (half.x + c * p.x - s * p.y, -half.y + s * p.x + c * p.y);
                assert!(x.abs() <= 0.4 && y.abs() <= 0.3, "yaw step {k}: ({x}, {y})");
            }
        }
    }

    #[test]
    fn outlines_have_the_right_extent() {
        let sq = nut_with_handle(0.0875, false, 0.03175, 0.07925);
        assert_eq!(sq.len(), 8);
        let max_x = sq.iter().map(|p| p.x).fold(f64::MIN, f64::max);
        let min_y = sq.iter().map(|p| p.y).fold(f64::MAX, f64::min);
        assert_eq!((max_x, min_y), (0.07925, -0.04375));
        let round = nut_with_handle(0.07, true, 0.03175, 0.07);
        assert!(round.iter().all(|p| p.x.hypot(p.y) <= 0.07 + 1e-9 || p.x == 0.07));
    }
}
