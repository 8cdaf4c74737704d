//! Owen-scrambled Sobol points over a reset space, and the per-purpose seeds a campaign uses so
//! that no block of points is ever reused.
//!
//! Points come from `sobol_burley` (Burley 2020, "Practical Hash-based Owen Scrambling"): point
//! `i` of the sequence for `seed` is the same on every target. Each seed is an independent
//! scrambling of the same low-discrepancy sequence, so a campaign derives one seed per purpose
//! and round ([`derive_seed`]) and takes points `0..count` of it.
//!
//! `sobol_burley` scrambles sequences of up to 2^16 points. Points `0 .. 2^16` of the sequence
//! for `seed` are exactly its sequence for `seed`; beyond that, each further block of 2^16
//! points is another independent scrambling (a seed derived from `seed` and the block number).
//! Every block is a scrambled Sobol net on its own, so a long candidate set (C = 10^6 for the
//! coverage fill) stays evenly spread, just without the joint stratification across blocks.

use alloc::format;
use alloc::vec::Vec;

use crate::error::{Error, Result};
use crate::space::ResetSpace;

/// The most values (points × dimensions) one call may produce: 2^22 (32 MiB of `f64`).
///
/// One policy for limits: every cap of the core is set so that any request within the caps
/// completes in seconds both natively and in the planner component under its default fuel and
/// memory (`mulligan_host::Limits::default()`), with the same result; a request beyond a cap is
/// the same typed error both ways, at once. (At 2^26 values the component ran out of fuel while
/// the native call ran for minutes.)
pub const MAX_VALUES: u64 = 1 << 22;

/// Checks a `skip`/`count` request against the sequence length and [`MAX_VALUES`].
fn check_request(dims: usize, skip: u32, count: u32) -> Result<()> {
    if skip as u64 + count as u64 > 1 << 32 {
        return Err(Error::input(
            "count",
            format!("skip + count = {} exceeds the 2^32 points of the sequence", skip as u64 + count as u64),
        ));
    }
    if count as u64 * dims as u64 > MAX_VALUES {
        return Err(Error::input(
            "count",
            format!("{count} points × {dims} dimensions exceeds the limit of {MAX_VALUES} values per call"),
        ));
    }
    Ok(())
}

/// Writes points `skip .. skip + count` of the sequence for `seed`, in the unit cube, as `f32`
/// (exactly what `sobol_burley` produces), point-major: value `k` of point `i` at `i * dims + k`.
pub(crate) fn unit_points_f32(dims: usize, seed: u32, skip: u32, count: u32, out: &mut Vec<f32>) {
    out.reserve(count as usize * dims);
    let full_sets = dims / 4;
    for j in 0..count {
        let i = skip + j; // ≤ u32::MAX: checked by `check_request`
        let (block_seed, i) = (block_seed(seed, i >> 16), i & 0xFFFF);
        for set in 0..full_sets as u32 {
            out.extend_from_slice(&sobol_burley::sample_4d(i, set, block_seed));
        }
        let rest = dims - full_sets * 4;
        if rest > 0 {
            // One 4-D call for the last 1–3 dimensions: the same values as `sample`, faster.
            out.extend_from_slice(&sobol_burley::sample_4d(i, full_sets as u32, block_seed)[..rest]);
        }
    }
}

/// The scrambling seed of block `block` (points `block·2^16 .. (block+1)·2^16`) of the sequence
/// for `seed`. `sobol_burley` provides 2^16 points per seed; longer sequences continue with
/// further independent scramblings, block 0 being `seed` itself.
fn block_seed(seed: u32, block: u32) -> u32 {
    if block == 0 { seed } else { mix32(seed ^ mix32(block.wrapping_mul(0x9E37_79B9))) }
}

/// Points `skip .. skip + count` of the sequence for `seed` in the unit cube, point-major (`dims`
/// values per point). These are the exact coordinates the coverage fill measures distances in.
pub fn sobol_unit(dims: usize, seed: u32, skip: u32, count: u32) -> Result<Vec<f64>> {
    if dims == 0 || dims > crate::space::MAX_DIMENSIONS {
        return Err(Error::input("dims", format!("must be 1 to {}, got {dims}", crate::space::MAX_DIMENSIONS)));
    }
    check_request(dims, skip, count)?;
    let mut unit = Vec::new();
    unit_points_f32(dims, seed, skip, count, &mut unit);
    Ok(unit.into_iter().map(f64::from).collect())
}

/// Points `skip .. skip + count` of the Owen-scrambled Sobol sequence for `seed`, mapped to the
/// physical units of `space`.
///
/// ```
/// use mulligan_core::space::{Dimension, ResetSpace};
/// let space = ResetSpace::new(vec![
///     Dimension::linear("nut_x", "m", -0.115, -0.11),
///     Dimension::periodic("nut_yaw", "rad", 0.0, std::f64::consts::TAU),
/// ])?;
/// let block = mulligan_core::sobol::sobol(&space, 7, 0, 50)?;
/// assert_eq!(block.len(), 50);
/// assert!(block.iter().all(|s| space.check_state(s, "s").is_ok()));
/// # Ok::<(), mulligan_core::Error>(())
/// ```
pub fn sobol(space: &ResetSpace, seed: u32, skip: u32, count: u32) -> Result<Vec<Vec<f64>>> {
    let d = space.len();
    check_request(d, skip, count)?;
    let mut unit = Vec::new();
    unit_points_f32(d, seed, skip, count, &mut unit);
    let mut u64s = Vec::with_capacity(d);
    Ok(unit
        .chunks_exact(d)
        .map(|p| {
            u64s.clear();
            u64s.extend(p.iter().map(|&v| v as f64));
            space.from_unit(&u64s)
        })
        .collect())
}

/// What a block of initial states is for; each purpose gets its own scrambling per round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Purpose {
    /// The base demonstrations D_0 (round 0).
    BaseDemos,
    /// The evaluation block of a round.
    Evaluation,
    /// The candidate set standing for S_0 in a round's coverage fill.
    Candidates,
    /// i.i.d. uniform collection states (the uniform baseline arm).
    Uniform,
    /// Anything else, told apart by a number below 2^8.
    Other(u8),
}

impl Purpose {
    fn tag(self) -> u32 {
        match self {
            Purpose::BaseDemos => 1,
            Purpose::Evaluation => 2,
            Purpose::Candidates => 3,
            Purpose::Uniform => 4,
            Purpose::Other(n) => 16 + n as u32,
        }
    }
}

/// The largest round number [`derive_seed`] accepts (2^20 − 1).
pub const MAX_ROUND: u32 = (1 << 20) - 1;

/// The Sobol seed for one purpose and round of the campaign seeded with `campaign_seed`.
///
/// Within one campaign, distinct `(purpose, round)` pairs always give distinct seeds: the pair is
/// packed into 32 bits, offset by a hash of the campaign seed, and passed through a bijective
/// mixer, so blocks are never reused by accident. `round` must be at most [`MAX_ROUND`].
pub fn derive_seed(campaign_seed: u64, purpose: Purpose, round: u32) -> Result<u32> {
    if round > MAX_ROUND {
        return Err(Error::input("round", format!("{round} exceeds the maximum of {MAX_ROUND}")));
    }
    let base = crate::rng::mix64(campaign_seed) as u32;
    Ok(mix32(base.wrapping_add((purpose.tag() << 20) | round)))
}

/// A bijective 32-bit mixer (Wellons' "lowbias32"): xor-shifts and odd multiplications are
/// invertible, so distinct inputs give distinct outputs.
fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::Dimension;
    use alloc::collections::BTreeSet;
    use alloc::vec;

    fn space() -> ResetSpace {
        ResetSpace::new(vec![
            Dimension::linear("a", "m", -1.0, 1.0),
            Dimension::linear("b", "m", 0.0, 0.5),
            Dimension::periodic("c", "rad", 0.0, 6.0),
            Dimension::linear("d", "m", 2.0, 3.0),
            Dimension::linear("e", "m", 0.0, 1.0),
        ])
        .unwrap()
    }

    #[test]
    fn matches_sobol_burley_mapped_to_units() {
        let s = space();
        let pts = sobol(&s, 42, 3, 5).unwrap();
        for (j, p) in pts.iter().enumerate() {
            for (k, d) in s.dimensions().iter().enumerate() {
                let u = sobol_burley::sample(3 + j as u32, k as u32, 42) as f64;
                assert_eq!(p[k], (d.low + u * (d.high - d.low)).clamp(d.low, d.high));
            }
        }
    }

    #[test]
    fn skip_continues_the_sequence_and_seeds_differ() {
        let s = space();
        let all = sobol(&s, 1, 0, 20).unwrap();
        assert_eq!(&all[8..], &sobol(&s, 1, 8, 12).unwrap()[..]);
        assert_ne!(all, sobol(&s, 2, 0, 20).unwrap());
    }

    #[test]
    fn first_power_of_two_points_are_stratified() {
        // Owen scrambling keeps the (0, m, s)-net property in the first two dimensions: each of
        // 16 × 16 cells holds exactly one of the first 256 points.
        let s =
            ResetSpace::new(vec![Dimension::linear("a", "", 0.0, 1.0), Dimension::linear("b", "", 0.0, 1.0)]).unwrap();
        let cells: BTreeSet<(u32, u32)> =
            sobol(&s, 9, 0, 256).unwrap().iter().map(|p| ((p[0] * 16.0) as u32, (p[1] * 16.0) as u32)).collect();
        assert_eq!(cells.len(), 256);
    }

    #[test]
    fn long_sequences_continue_in_independent_blocks() {
        let s =
            ResetSpace::new(vec![Dimension::linear("a", "", 0.0, 1.0), Dimension::linear("b", "", 0.0, 1.0)]).unwrap();
        let first = sobol(&s, 5, 0, 4).unwrap();
        let block1 = sobol(&s, 5, 1 << 16, 4).unwrap();
        assert_ne!(first, block1);
        // Block 1 is itself stratified: 256 of its points fill the 16 × 16 cells once each.
        let cells: BTreeSet<(u32, u32)> =
            sobol(&s, 5, 1 << 16, 256).unwrap().iter().map(|p| ((p[0] * 16.0) as u32, (p[1] * 16.0) as u32)).collect();
        assert_eq!(cells.len(), 256);
        // The last point of the sequence is reachable.
        assert_eq!(sobol(&s, 5, u32::MAX, 1).unwrap().len(), 1);
    }

    #[test]
    fn rejects_requests_beyond_the_sequence_or_the_limit() {
        let s = space();
        assert_eq!(sobol(&s, 0, u32::MAX, 2).unwrap_err().field(), "count");
        assert_eq!(sobol(&s, 0, 0, u32::MAX).unwrap_err().field(), "count");
        assert!(sobol(&s, 0, u32::MAX, 1).is_ok());
        assert!(sobol(&s, 0, 0, 0).unwrap().is_empty());
    }

    #[test]
    fn derived_seeds_are_distinct_per_purpose_and_round() {
        let mut seen = BTreeSet::new();
        for purpose in [
            Purpose::BaseDemos,
            Purpose::Evaluation,
            Purpose::Candidates,
            Purpose::Uniform,
            Purpose::Other(0),
            Purpose::Other(255),
        ] {
            for round in 0..500 {
                assert!(seen.insert(derive_seed(12345, purpose, round).unwrap()));
            }
        }
        assert_ne!(derive_seed(1, Purpose::Evaluation, 0).unwrap(), derive_seed(2, Purpose::Evaluation, 0).unwrap());
        assert_eq!(derive_seed(1, Purpose::Evaluation, MAX_ROUND + 1).unwrap_err().field(), "round");
    }
}
