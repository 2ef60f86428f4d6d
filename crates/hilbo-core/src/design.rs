//! Seeded space-filling designs in the unit cube `[0, 1)^d`.
//!
//! Used for the initial exploration points, the multi-start points of the
//! hyperparameter fit and the candidate set of the acquisition optimiser.
//!
//! # Sobol
//!
//! [`sobol`] and [`sobol_flat`] give an Owen-scrambled Sobol sequence
//! (Joe-Kuo direction numbers) from the `sobol_burley` crate, which
//! implements Burley's hash-based Owen scrambling and also shuffles the
//! sequence order by a nested uniform scramble of the index, so different
//! seeds give statistically independent randomised quasi-Monte-Carlo point
//! sets. Owen scrambling keeps the net property of the Sobol sequence: for
//! `n = 2^k` every one-dimensional margin has exactly one point in each
//! interval `[j/n, (j+1)/n)`, and the first two coordinates form a
//! `(0, k, 2)`-net.
//!
//! The crate produces `f32` values (24 bits, exactly representable in
//! `f64`, in `[0, 1)`), at most `2^16` points per sequence and
//! `sobol_burley::NUM_DIMENSIONS` (256) dimensions. Both limits are lifted
//! here by *padding* (Burley 2020, section 3): point `i` uses sequence index
//! `i mod 2^16` of the block `i / 2^16`, and coordinate `j` uses dimension
//! `j mod 256` of the group `j / 256`; each (block, group) pair has its own
//! seed derived from `seed`. Each block of `2^16` points and each group of
//! 256 coordinates is a full scrambled Sobol set; across blocks and groups
//! the points are randomly, not jointly, stratified. No input makes these
//! functions fail.
//!
//! # Latin hypercube
//!
//! [`latin_hypercube`]: in each coordinate, the `n` points occupy the `n`
//! strata `[j/n, (j+1)/n)` once each, in an independent random order, at a
//! uniform random position inside the stratum (McKay, Beckman and Conover
//! 1979). Seeded with `ChaCha8Rng`.
//!
//! # References
//!
//! - I. M. Sobol' (1967), "On the distribution of points in a cube and the
//!   approximate evaluation of integrals", USSR Comput. Math. Math. Phys.
//! - S. Joe, F. Y. Kuo (2008), "Constructing Sobol sequences with better
//!   two-dimensional projections", SIAM J. Sci. Comput. 30.
//! - A. B. Owen (1995), "Randomly permuted (t,m,s)-nets and (t,s)-sequences".
//! - B. Burley (2020), "Practical hash-based Owen scrambling", JCGT 9(4).
//! - M. D. McKay, R. J. Beckman, W. J. Conover (1979), "A comparison of three
//!   methods for selecting values of input variables in the analysis of output
//!   from a computer code", Technometrics 21(2).

use rand::Rng;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Points per scrambled Sobol block (the `sobol_burley` limit).
const BLOCK: usize = 1 << 16;
/// Dimensions per group (the `sobol_burley` limit).
const GROUP: usize = sobol_burley::NUM_DIMENSIONS as usize;

/// A 32-bit mix (the finaliser of MurmurHash3) for deriving sub-seeds.
fn mix(mut h: u32) -> u32 {
    h ^= h >> 16;
    h = h.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 13;
    h = h.wrapping_mul(0xc2b2_ae35);
    h ^= h >> 16;
    h
}

/// Seed of the (block, group) sub-sequence; `seed` itself for (0, 0).
fn sub_seed(seed: u32, block: usize, group: usize) -> u32 {
    if block == 0 && group == 0 {
        return seed;
    }
    let tag = mix((block as u32).wrapping_mul(0x9e37_79b9) ^ mix(group as u32 ^ 0x5bd1_e995));
    mix(seed ^ tag)
}

/// Write `n` Sobol points of dimension `dim` row-major into `out`
/// (`out.len() == n * dim`).
fn sobol_into(n: usize, dim: usize, seed: u64, out: &mut [f64]) {
    let seed = fold_seed(seed);
    for i in 0..n {
        let block = i / BLOCK;
        let index = (i % BLOCK) as u32;
        let row = &mut out[i * dim..(i + 1) * dim];
        // Four dimensions at a time (SIMD in `sample_4d`, identical values
        // to `sample`); the last set may be partly used.
        for (set, chunk) in row.chunks_mut(4).enumerate() {
            let j = 4 * set;
            let s = sub_seed(seed, block, j / GROUP);
            let v = sobol_burley::sample_4d(index, ((j % GROUP) / 4) as u32, s);
            for (o, x) in chunk.iter_mut().zip(v) {
                *o = f64::from(x);
            }
        }
    }
}

/// The 32-bit scrambling seed of the Sobol sequence from a 64-bit seed: the
/// low half xor the high half. A seed below `2^32` is its own fold, and
/// `fold_seed(a ^ b) = fold_seed(a) ^ fold_seed(b)`, so mixing a tag into a
/// seed before or after folding gives the same design.
pub fn fold_seed(seed: u64) -> u32 {
    (seed as u32) ^ ((seed >> 32) as u32)
}

/// `n` points of a seeded Owen-scrambled Sobol sequence in `[0, 1)^dim`, one
/// `Vec` per point.
///
/// Deterministic for a given `(n, dim, seed)`; the first `m` points of
/// `sobol(n, ..)` are `sobol(m, ..)`. See the module documentation for the
/// padding beyond `2^16` points or 256 dimensions.
///
/// ```
/// let pts = hilbo_core::design::sobol(8, 3, 42);
/// assert_eq!(pts.len(), 8);
/// assert!(pts.iter().flatten().all(|&v| (0.0..1.0).contains(&v)));
/// ```
pub fn sobol(n: usize, dim: usize, seed: u64) -> Vec<Vec<f64>> {
    let flat = sobol_flat(n, dim, seed);
    if dim == 0 {
        return vec![Vec::new(); n];
    }
    flat.chunks_exact(dim).map(<[f64]>::to_vec).collect()
}

/// As [`sobol`], but row-major in one `Vec` of length `n * dim`: point `i` is
/// `out[i * dim..(i + 1) * dim]`.
pub fn sobol_flat(n: usize, dim: usize, seed: u64) -> Vec<f64> {
    let mut out = vec![0.0; n * dim];
    sobol_into(n, dim, seed, &mut out);
    out
}

/// `n` points of a seeded random Latin hypercube in `[0, 1)^dim`, one `Vec`
/// per point.
///
/// ```
/// let pts = hilbo_core::design::latin_hypercube(10, 2, 7);
/// for j in 0..2 {
///     let mut strata: Vec<usize> = pts.iter().map(|p| (p[j] * 10.0) as usize).collect();
///     strata.sort();
///     assert_eq!(strata, (0..10).collect::<Vec<_>>());
/// }
/// ```
pub fn latin_hypercube(n: usize, dim: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pts = vec![vec![0.0; dim]; n];
    let mut perm: Vec<usize> = (0..n).collect();
    let scale = 1.0 / n as f64;
    for j in 0..dim {
        perm.shuffle(&mut rng);
        for (i, p) in pts.iter_mut().enumerate() {
            let u: f64 = rng.random();
            // (perm + u) / n < 1 for u < 1; guard the rounding at the top.
            let v = (perm[i] as f64 + u) * scale;
            p[j] = if v < 1.0 { v } else { 1.0 - f64::EPSILON / 2.0 };
        }
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    fn in_unit_cube(pts: &[Vec<f64>]) -> bool {
        pts.iter().flatten().all(|&v| (0.0..1.0).contains(&v))
    }

    #[test]
    fn sobol_points_in_unit_cube_and_shape() {
        let pts = sobol(1000, 7, 3);
        assert_eq!(pts.len(), 1000);
        assert!(pts.iter().all(|p| p.len() == 7));
        assert!(in_unit_cube(&pts));
        let flat = sobol_flat(1000, 7, 3);
        assert_eq!(flat, pts.concat());
    }

    #[test]
    fn fold_seed_keeps_small_seeds_and_distinguishes_high_halves() {
        assert_eq!(fold_seed(12_345), 12_345);
        assert_ne!(fold_seed(1 << 32), fold_seed(0));
        let (a, b) = (0x0123_4567_89ab_cdef_u64, 0xfedc_ba98_7654_3210_u64);
        assert_eq!(fold_seed(a ^ b), fold_seed(a) ^ fold_seed(b));
        // Seeds that differ only in the high half give different designs.
        assert_ne!(sobol(4, 3, 7), sobol(4, 3, 7 | (1 << 40)));
    }

    #[test]
    fn sobol_deterministic_and_seed_dependent() {
        assert_eq!(sobol(64, 5, 11), sobol(64, 5, 11));
        let a = sobol(64, 5, 11);
        let b = sobol(64, 5, 12);
        let same = a
            .iter()
            .flatten()
            .zip(b.iter().flatten())
            .filter(|(x, y)| x == y)
            .count();
        assert!(same < 4, "{same} equal coordinates between seeds");
        // Prefix property.
        assert_eq!(sobol(10, 5, 11), a[..10].to_vec());
    }

    #[test]
    fn sobol_margins_stratified_for_powers_of_two() {
        for &(n, seed) in &[(16usize, 0u64), (256, 1), (1024, 99)] {
            let dim = 10;
            let pts = sobol(n, dim, seed);
            for j in 0..dim {
                let mut seen = vec![false; n];
                for p in &pts {
                    let k = (p[j] * n as f64) as usize;
                    assert!(!seen[k], "n={n} dim {j}: stratum {k} twice");
                    seen[k] = true;
                }
            }
        }
    }

    #[test]
    fn sobol_first_two_dims_form_a_net() {
        // n = 2^4: every 4 x 4 cell (and every 2 x 8, 8 x 2) holds one point.
        let n = 16;
        let pts = sobol(n, 2, 5);
        for &(a, b) in &[(4usize, 4usize), (2, 8), (8, 2)] {
            let mut count = vec![0; a * b];
            for p in &pts {
                count[(p[0] * a as f64) as usize * b + (p[1] * b as f64) as usize] += 1;
            }
            assert!(count.iter().all(|&c| c == 1), "{a}x{b}: {count:?}");
        }
    }

    #[test]
    fn sobol_matches_the_scalar_sampler() {
        let pts = sobol(37, 7, 1234);
        for (i, p) in pts.iter().enumerate() {
            for (j, &v) in p.iter().enumerate() {
                let want = f64::from(sobol_burley::sample(i as u32, j as u32, 1234));
                assert_eq!(v, want, "point {i} dim {j}");
            }
        }
    }

    #[test]
    fn sobol_padding_beyond_crate_limits() {
        // More than 256 dimensions and more than 2^16 points.
        let pts = sobol(4, 300, 1);
        assert!(in_unit_cube(&pts));
        assert_eq!(pts[0].len(), 300);
        // Dimension 256 is not a copy of dimension 0.
        assert!(pts.iter().any(|p| p[256] != p[0]));
        let flat = sobol_flat(BLOCK + 8, 2, 9);
        assert!(flat.iter().all(|&v| (0.0..1.0).contains(&v)));
        // The second block is a fresh scrambled set, not a repeat.
        assert_ne!(&flat[..16], &flat[2 * BLOCK..2 * BLOCK + 16]);
    }

    #[test]
    fn sobol_mean_close_to_half() {
        // Low discrepancy: the sample mean of each coordinate for n = 4096 is
        // within 1/n of 1/2 (stratification bounds it by 1/(2n) per stratum).
        let n = 4096;
        let pts = sobol(n, 6, 21);
        for j in 0..6 {
            let m: f64 = pts.iter().map(|p| p[j]).sum::<f64>() / n as f64;
            assert!((m - 0.5).abs() < 1.0 / n as f64, "dim {j}: mean {m}");
        }
    }

    #[test]
    fn latin_hypercube_stratified_and_seeded() {
        let n = 37;
        let pts = latin_hypercube(n, 4, 8);
        assert!(in_unit_cube(&pts));
        for j in 0..4 {
            let mut strata: Vec<usize> = pts.iter().map(|p| (p[j] * n as f64) as usize).collect();
            strata.sort_unstable();
            assert_eq!(strata, (0..n).collect::<Vec<_>>());
        }
        assert_eq!(pts, latin_hypercube(n, 4, 8));
        assert_ne!(pts, latin_hypercube(n, 4, 9));
        assert!(latin_hypercube(0, 3, 1).is_empty());
    }
}
