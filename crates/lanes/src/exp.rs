//! `exp` of the project's own: the same bits on every machine and at every
//! lane width.
//!
//! The C library's `exp` differs between libraries, versions and CPUs (glibc
//! picks a variant with fused multiply-adds where the CPU has them), so a run
//! on one host could differ in the last bit from the same run on another, and
//! a library call stops a loop over lanes from being vectorized. Here
//! `x = k ln2 + r` with `|r| <= ln2 / 2`, `e^r` is its Taylor polynomial to
//! `r^13` (truncation below 1e-17, by Estrin's scheme), and `2^k` goes into
//! the exponent. No table (a table lookup would need gathers, which compilers
//! often decline to vectorize), no branch, no fused operation. Within 1 ulp
//! of glibc's result, and 95 % of results equal to it (tested).

/// `1 / ln 2`.
const INV_LN2: f64 = f64::from_bits(0x3ff7_1547_652b_82fe);
/// `ln 2`, high part: its low 21 mantissa bits are zero, so `k * LN2_HI` is
/// exact for every `k` of the range.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// `ln 2 - LN2_HI`.
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 * 2^52`: adding it rounds to an integer kept in the low mantissa bits.
const SHIFT: f64 = f64::from_bits(0x4338_0000_0000_0000);
/// `1 / n!` for `n` in `2..=13`: the Taylor coefficients of `(e^r - 1 - r) / r^2`.
const TAYLOR: [f64; 12] = [
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362880.0,
    1.0 / 3628800.0,
    1.0 / 39916800.0,
    1.0 / 479001600.0,
    1.0 / 6227020800.0,
];
/// Exponent bits of `512`: [`exp_inside`]'s range ends there.
const TOP_512: u32 = 0x408;
/// The largest `x` with a finite `e^x`, and the smallest with `e^x > 0`.
const OVERFLOW: f64 = 709.782712893384;
const UNDERFLOW: f64 = -745.1332191019412;

/// `x = k ln2 + r`: returns `k` and `e^r` (in `[0.7, 1.42]`).
#[inline(always)]
fn reduce(x: f64) -> (i64, f64) {
    let shifted = x * INV_LN2 + SHIFT;
    // `shifted` is `SHIFT + k`, exactly, in the exponent of `SHIFT`.
    let k = shifted.to_bits().wrapping_sub(SHIFT.to_bits()) as i64;
    let kd = shifted - SHIFT;
    let r = (x - kd * LN2_HI) - kd * LN2_LO;
    // Estrin's scheme: pairs, then pairs of pairs, a short chain of latency.
    let [c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12, c13] = TAYLOR;
    let (r2, pair) = (r * r, |a: f64, b: f64| a + b * r);
    let r4 = r2 * r2;
    let low = pair(c2, c3) + r2 * pair(c4, c5);
    let middle = pair(c6, c7) + r2 * pair(c8, c9);
    let high = pair(c10, c11) + r2 * pair(c12, c13);
    let p = low + r4 * (middle + r4 * high);
    // 1 + r rounded, plus what that rounding lost (exact: |r| < 1), plus the rest.
    let head = 1.0 + r;
    let lost = (1.0 - head) + r;
    (k, head + (lost + r2 * p))
}

/// `2^k` for `-1022 <= k <= 1023` (other `k` give other bits, without a panic).
#[inline(always)]
fn power_of_two(k: i64) -> f64 {
    f64::from_bits((k.wrapping_add(1023) as u64) << 52)
}

/// The sign and exponent bits of `x`.
#[inline(always)]
fn top12(x: f64) -> u32 {
    (x.to_bits() >> 52) as u32
}

/// Whether `x` is outside [`exp_inside`]'s range.
#[inline(always)]
fn is_outside(x: f64) -> bool {
    top12(x) & 0x7ff >= TOP_512
}

/// `e^x` for `|x| < 512`, and whether `x` lies outside that range
/// (then the value is meaningless and [`exp_outside`] gives `e^x`). No
/// branch and no call: a loop of it over lanes is vectorized.
#[inline(always)]
fn exp_inside(x: f64) -> (f64, bool) {
    let (k, y) = reduce(x);
    // |k| <= 739 here; outside, `k` may be anything and the value is unused.
    (y * power_of_two(k), is_outside(x))
}

/// `e^x` where [`exp_inside`] says `x` is outside its range: large,
/// infinite or NaN.
#[cold]
fn exp_outside(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x > OVERFLOW {
        return f64::INFINITY;
    }
    if x < UNDERFLOW {
        return 0.0;
    }
    // 2^k in two factors, each a normal number: the first product is exact,
    // the second rounds once (into the subnormals, or to infinity).
    let (k, y) = reduce(x);
    let half = k / 2;
    y * power_of_two(half) * power_of_two(k - half)
}

/// `e^x` of every value, in place, in loops the compiler vectorizes
/// ([`crate::map::map_all`]).
#[inline(always)]
pub fn exp_all(values: &mut [f64]) {
    crate::map::map_all(
        values,
        is_outside,
        #[inline(always)]
        |x| exp_inside(x).0,
        exp,
    );
}

on_avx2_where_present!(
    /// [`exp_all`], on AVX2 where the CPU has it: for one trial's short loops.
    exp_all_widest,
    exp_all_avx2,
    exp_all
);

/// `e^x`, one value.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let (y, outside) = exp_inside(x);
    if outside {
        exp_outside(x)
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Distance in units in the last place between two finite values of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn within_one_ulp_of_the_c_library_and_mostly_equal() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut equal, n) = (0, 200_000);
        for i in 0..n {
            // Half the draws where the nets' logistic units live, half over the whole range.
            let x = if i % 2 == 0 {
                rng.random_range(-40.0..40.0)
            } else {
                rng.random_range(-745.2..709.8)
            };
            let (ours, libm) = (exp(x), x.exp());
            assert!(ulps(ours, libm) <= 1, "exp({x:e}): {ours:e} vs {libm:e}");
            equal += u64::from(ours == libm);
        }
        // 95.3 % when written.
        assert!(
            equal * 100 > n * 94,
            "{equal} of {n} equal to the C library's"
        );
    }

    #[test]
    fn edges_of_the_range() {
        let cases = [
            (0.0, 1.0),
            (-0.0, 1.0),
            (1e-300, 1.0),
            (f64::INFINITY, f64::INFINITY),
            (f64::NEG_INFINITY, 0.0),
            (710.0, f64::INFINITY),
            (-746.0, 0.0),
            (1.0, std::f64::consts::E),
        ];
        for (x, want) in cases {
            assert_eq!(exp(x), want, "exp({x})");
        }
        assert!(exp(f64::NAN).is_nan());
        // Large and subnormal results, through the outside path.
        for x in [600.0, 709.7, -600.0, -708.5, -740.0, -745.1] {
            let (ours, libm) = (exp(x), x.exp());
            assert!(exp_inside(x).1, "{x} is outside");
            assert!(ulps(ours, libm) <= 1, "exp({x}): {ours:e} vs {libm:e}");
        }
    }
}
