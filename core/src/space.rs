//! Reset spaces: the bounded, named dimensions of a task's initial states, their mapping to the
//! unit cube, and the normalized distance that coverage is measured in.
//!
//! A state is a list of `f64`, one value per dimension, in physical units (metres, radians, ...).
//! Distances are measured after scaling every dimension to `[0, 1]`, so a centimetre on a 10 cm
//! range weighs as much as a radian on a 1 rad range. A *periodic* dimension's interval
//! `[low, high]` is one full period (e.g. a yaw on `[0, 2π]`, or `[0, π/2]` for an object with
//! four-fold symmetry): its values are compared on the circle, so `low` and `high` are the same
//! point and no two values are more than half a period apart.

use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use crate::error::{Error, Result};

/// The most dimensions a space may have: the number of dimensions `sobol_burley` provides.
pub const MAX_DIMENSIONS: usize = sobol_burley::NUM_DIMENSIONS as usize;

/// One dimension of a reset space.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Dimension {
    /// Unique name, e.g. `nut_x`.
    pub name: String,
    /// Physical unit, e.g. `m` or `rad` (free text; may be empty for dimensionless values).
    pub unit: String,
    /// Lower bound (inclusive), finite.
    pub low: f64,
    /// Upper bound (inclusive), finite, greater than `low`.
    pub high: f64,
    /// Whether `[low, high]` is one full period measured on the circle.
    pub periodic: bool,
}

impl Dimension {
    /// A non-periodic dimension.
    pub fn linear(name: &str, unit: &str, low: f64, high: f64) -> Self {
        Self { name: name.into(), unit: unit.into(), low, high, periodic: false }
    }

    /// A periodic dimension whose interval `[low, high]` is one full period.
    pub fn periodic(name: &str, unit: &str, low: f64, high: f64) -> Self {
        Self { name: name.into(), unit: unit.into(), low, high, periodic: true }
    }

    fn span(&self) -> f64 {
        self.high - self.low
    }
}

/// A validated reset space: the set S_0 of initial states a task can start from. With feature
/// `serde` it reads and writes as `{"dimensions": [...]}`, validated on the way in.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(try_from = "RawSpace", into = "RawSpace"))]
pub struct ResetSpace {
    dimensions: Vec<Dimension>,
    periodic: Vec<bool>,
}

/// The serialized form of a [`ResetSpace`].
#[cfg(feature = "serde")]
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpace {
    dimensions: Vec<Dimension>,
}

#[cfg(feature = "serde")]
impl TryFrom<RawSpace> for ResetSpace {
    type Error = Error;
    fn try_from(raw: RawSpace) -> Result<Self> {
        ResetSpace::new(raw.dimensions)
    }
}

#[cfg(feature = "serde")]
impl From<ResetSpace> for RawSpace {
    fn from(space: ResetSpace) -> Self {
        RawSpace { dimensions: space.dimensions }
    }
}

impl ResetSpace {
    /// Validates `dimensions`: at least one and at most [`MAX_DIMENSIONS`], non-empty unique
    /// names, finite bounds with `low < high` and a finite span.
    pub fn new(dimensions: Vec<Dimension>) -> Result<Self> {
        if dimensions.is_empty() {
            return Err(Error::space("dimensions", "a reset space needs at least one dimension"));
        }
        if dimensions.len() > MAX_DIMENSIONS {
            return Err(Error::space(
                "dimensions",
                format!("{} dimensions given, at most {MAX_DIMENSIONS} are supported", dimensions.len()),
            ));
        }
        for (i, d) in dimensions.iter().enumerate() {
            if d.name.trim().is_empty() {
                return Err(Error::space(format!("dimensions[{i}].name"), "must not be empty"));
            }
            if let Some(j) = dimensions[..i].iter().position(|e| e.name == d.name) {
                return Err(Error::space(
                    format!("dimensions[{i}].name"),
                    format!("duplicate name {:?} (also dimensions[{j}])", d.name),
                ));
            }
            if !d.low.is_finite() {
                return Err(Error::space(format!("dimensions[{i}].low"), format!("must be finite, got {}", d.low)));
            }
            if !d.high.is_finite() {
                return Err(Error::space(format!("dimensions[{i}].high"), format!("must be finite, got {}", d.high)));
            }
            if d.high <= d.low {
                return Err(Error::space(
                    format!("dimensions[{i}].high"),
                    format!("must be greater than low (low = {}, high = {})", d.low, d.high),
                ));
            }
            if !d.span().is_finite() {
                return Err(Error::space(format!("dimensions[{i}]"), "high - low overflows"));
            }
        }
        let periodic = dimensions.iter().map(|d| d.periodic).collect();
        Ok(Self { dimensions, periodic })
    }

    /// The dimensions, in order.
    pub fn dimensions(&self) -> &[Dimension] {
        &self.dimensions
    }

    /// The number of dimensions.
    pub fn len(&self) -> usize {
        self.dimensions.len()
    }

    /// Always false: a valid space has at least one dimension.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Per dimension, whether it is periodic.
    pub fn periodic_mask(&self) -> &[bool] {
        &self.periodic
    }

    /// Checks that `state` has one finite value per dimension, each within `[low, high]`.
    /// `field` names the state in the error (e.g. `collected[4]`).
    pub fn check_state(&self, state: &[f64], field: &str) -> Result<()> {
        if state.len() != self.len() {
            return Err(Error::input(
                field,
                format!("has {} values, the reset space has {} dimensions", state.len(), self.len()),
            ));
        }
        for (k, (&v, d)) in state.iter().zip(&self.dimensions).enumerate() {
            if !v.is_finite() {
                return Err(Error::input(format!("{field}[{k}]"), format!("must be finite, got {v}")));
            }
            if v < d.low || v > d.high {
                return Err(Error::input(
                    format!("{field}[{k}]"),
                    format!("{v} is outside {} = [{}, {}]", d.name, d.low, d.high),
                ));
            }
        }
        Ok(())
    }

    /// Checks `state` and maps it into the unit cube (appending to `out`).
    pub fn to_unit_into(&self, state: &[f64], field: &str, out: &mut Vec<f64>) -> Result<()> {
        self.check_state(state, field)?;
        out.extend(state.iter().zip(&self.dimensions).map(|(&v, d)| ((v - d.low) / d.span()).clamp(0.0, 1.0)));
        Ok(())
    }

    /// Checks `state` and maps it into the unit cube.
    pub fn to_unit(&self, state: &[f64], field: &str) -> Result<Vec<f64>> {
        let mut out = Vec::with_capacity(self.len());
        self.to_unit_into(state, field, &mut out)?;
        Ok(out)
    }

    /// Maps a point of the unit cube (one value in `[0, 1]` per dimension) to physical units.
    /// The result lies within `[low, high]` in every dimension.
    pub fn from_unit(&self, unit: &[f64]) -> Vec<f64> {
        debug_assert_eq!(unit.len(), self.len());
        unit.iter().zip(&self.dimensions).map(|(&u, d)| (d.low + u * d.span()).clamp(d.low, d.high)).collect()
    }

    /// Normalized Euclidean distance between two physical states (both checked).
    pub fn distance(&self, a: &[f64], b: &[f64]) -> Result<f64> {
        let ua = self.to_unit(a, "a")?;
        let ub = self.to_unit(b, "b")?;
        Ok(libm::sqrt(unit_sq_distance(&self.periodic, &ua, &ub)))
    }
}

/// Per-axis separation of two unit-cube coordinates: `|a - b|`, or on the circle when periodic.
#[inline(always)]
pub(crate) fn axis_gap(periodic: bool, a: f64, b: f64) -> f64 {
    let d = (a - b).abs();
    // The same comparison as the fill's inner loop, so both give the same bits.
    if periodic && 1.0 - d < d { 1.0 - d } else { d }
}

/// Squared normalized distance between two points of the unit cube. Every distance the selection
/// compares is computed by this sum (in dimension order), so picks are reproducible exactly.
#[inline]
pub(crate) fn unit_sq_distance(periodic: &[bool], a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for k in 0..periodic.len() {
        let g = axis_gap(periodic[k], a[k], b[k]);
        s += g * g;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    fn nut() -> ResetSpace {
        ResetSpace::new(alloc::vec![
            Dimension::linear("x", "m", -0.1, 0.1),
            Dimension::linear("y", "m", 0.0, 0.4),
            Dimension::periodic("yaw", "rad", 0.0, 2.0 * PI),
        ])
        .unwrap()
    }

    #[test]
    fn rejects_malformed_spaces_naming_the_field() {
        let cases = [
            (alloc::vec![], "dimensions"),
            (alloc::vec![Dimension::linear("", "m", 0.0, 1.0)], "dimensions[0].name"),
            (
                alloc::vec![Dimension::linear("a", "m", 0.0, 1.0), Dimension::linear("a", "m", 0.0, 1.0)],
                "dimensions[1].name",
            ),
            (alloc::vec![Dimension::linear("a", "m", f64::NAN, 1.0)], "dimensions[0].low"),
            (alloc::vec![Dimension::linear("a", "m", 0.0, f64::INFINITY)], "dimensions[0].high"),
            (alloc::vec![Dimension::linear("a", "m", 1.0, 1.0)], "dimensions[0].high"),
            (alloc::vec![Dimension::linear("a", "m", 2.0, 1.0)], "dimensions[0].high"),
            (alloc::vec![Dimension::linear("a", "m", -f64::MAX, f64::MAX)], "dimensions[0]"),
        ];
        for (dims, field) in cases {
            let err = ResetSpace::new(dims).unwrap_err();
            assert!(matches!(err, Error::InvalidSpace { .. }), "{err}");
            assert_eq!(err.field(), field, "{err}");
        }
        let too_many = (0..MAX_DIMENSIONS + 1).map(|i| Dimension::linear(&format!("d{i}"), "", 0.0, 1.0)).collect();
        assert_eq!(ResetSpace::new(too_many).unwrap_err().field(), "dimensions");
    }

    #[test]
    fn states_are_checked_per_value() {
        let s = nut();
        assert!(s.check_state(&[0.0, 0.2, 1.0], "s").is_ok());
        assert_eq!(s.check_state(&[0.0, 0.2], "s").unwrap_err().field(), "s");
        assert_eq!(s.check_state(&[0.0, f64::NAN, 1.0], "s").unwrap_err().field(), "s[1]");
        assert_eq!(s.check_state(&[0.2, 0.2, 1.0], "s").unwrap_err().field(), "s[0]");
        assert_eq!(s.check_state(&[0.0, 0.2, 7.0], "s").unwrap_err().field(), "s[2]");
    }

    #[test]
    fn unit_round_trip_and_bounds() {
        let s = nut();
        let u = s.to_unit(&[-0.1, 0.4, PI], "s").unwrap();
        assert_eq!(u, [0.0, 1.0, 0.5]);
        assert_eq!(s.from_unit(&u), [-0.1, 0.4, PI]);
        let p = s.from_unit(&[0.999_999_999_999_999_9, 0.0, 1.0]);
        assert!(p[0] <= 0.1 && p[2] <= 2.0 * PI);
    }

    #[test]
    fn periodic_distance_wraps_and_linear_does_not() {
        let s = nut();
        // yaw 0.1 and 2π − 0.1 are 0.2 rad apart on the circle: 0.2 / 2π in normalized units.
        let d = s.distance(&[0.0, 0.0, 0.1], &[0.0, 0.0, 2.0 * PI - 0.1]).unwrap();
        assert!((d - 0.2 / (2.0 * PI)).abs() < 1e-12, "{d}");
        assert_eq!(s.distance(&[0.0, 0.0, 0.0], &[0.0, 0.0, 2.0 * PI]).unwrap(), 0.0);
        // The farthest two yaws can be is half a period.
        assert!((s.distance(&[0.0, 0.0, 0.0], &[0.0, 0.0, PI]).unwrap() - 0.5).abs() < 1e-15);
        // Linear dimensions: the full range is distance 1.
        assert_eq!(s.distance(&[-0.1, 0.0, 0.0], &[0.1, 0.0, 0.0]).unwrap(), 1.0);
        let diag = s.distance(&[-0.1, 0.0, 0.0], &[0.1, 0.4, PI]).unwrap();
        assert!((diag - libm::sqrt(2.25)).abs() < 1e-15);
    }
}
