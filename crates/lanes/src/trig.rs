//! `sin` and `cos` of the project's own, for the same reasons as [`crate::exp`]:
//! the same bits on every machine, and no library call in the plant's step.
//!
//! `x = n pi/2 + r` with `|r| <= pi/4`: `pi/2` in three parts (fdlibm's
//! `pio2_1`, `pio2_2` and `pio2_2t`), the products of `n` and the first two
//! exact for `|x| < 2^20`, and `r` kept as a head and a tail. On `r` run fdlibm's polynomials for sine and
//! cosine (the kernels of FreeBSD's libm, with their coefficients); the
//! quadrant `n mod 4` picks one and its sign. No table, no fused operation, and
//! no branch for `|x| < 2^20`; beyond, and for infinities and NaN, the C
//! library's. Within 1 ulp of glibc's result (tested).

/// `2 / pi`.
const INV_PIO2: f64 = f64::from_bits(0x3fe4_5f30_6dc9_c883);
/// `pi / 2` in three parts: its first 31 significant bits,
const PIO2_1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
/// the next 32,
const PIO2_2: f64 = f64::from_bits(0x3dd0_b461_1a60_0000);
/// and the rest, rounded.
const PIO2_3: f64 = f64::from_bits(0x3ba3_198a_2e03_7073);
/// `1.5 * 2^52`: adding it rounds to an integer kept in the low mantissa bits.
const SHIFT: f64 = f64::from_bits(0x4338_0000_0000_0000);
/// Below this `|x|` (`2^-27`), `sin x` rounds to `x` and `cos x` to 1.
const TINY: f64 = f64::from_bits(0x3e40_0000_0000_0000);
/// From this `|x|` on (`2^20`), the reduction would lose exactness.
const LARGE: f64 = f64::from_bits(0x4130_0000_0000_0000);
/// fdlibm's `__kernel_sin` coefficients `S1..S6`.
const SIN: [f64; 6] = [
    f64::from_bits(0xbfc5_5555_5555_5549),
    f64::from_bits(0x3f81_1111_1110_f8a6),
    f64::from_bits(0xbf2a_01a0_19c1_61d5),
    f64::from_bits(0x3ec7_1de3_57b1_fe7d),
    f64::from_bits(0xbe5a_e5e6_8a2b_9ceb),
    f64::from_bits(0x3de5_d93a_5acf_d57c),
];
/// FreeBSD's `__kernel_cos` coefficients `C1..C6`.
const COS: [f64; 6] = [
    f64::from_bits(0x3fa5_5555_5555_554c),
    f64::from_bits(0xbf56_c16c_16c1_5177),
    f64::from_bits(0x3efa_01a0_19cb_1590),
    f64::from_bits(0xbe92_7e4f_809c_52ad),
    f64::from_bits(0x3e21_ee9e_bdb4_b1c4),
    f64::from_bits(0xbda8_fae9_be88_38d4),
];

/// `a + b` as a rounded sum and its exact error (Knuth's two-sum).
#[inline(always)]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// `x = n pi/2 + (head + tail)` for `|x| < 2^20`: returns `n` and the pair.
#[inline(always)]
fn reduce(x: f64) -> (i64, f64, f64) {
    let shifted = x * INV_PIO2 + SHIFT;
    let n = shifted.to_bits().wrapping_sub(SHIFT.to_bits()) as i64;
    let nd = shifted - SHIFT;
    // Exact: `nd * PIO2_1` has at most 53 bits, and it is within a factor 2 of `x`.
    let first = x - nd * PIO2_1;
    // `nd * PIO2_2` is exact too; the sum keeps its error.
    let (head, err) = two_sum(first, -(nd * PIO2_2));
    let (head, tail) = two_sum(head, err - nd * PIO2_3);
    (n, head, tail)
}

/// fdlibm's `__kernel_sin(x, y, 1)`: `sin(x + y)` for `|x| <= pi/4`, `|y|` below half an ulp of `x`.
#[inline(always)]
fn kernel_sin(x: f64, y: f64) -> f64 {
    let [s1, s2, s3, s4, s5, s6] = SIN;
    let z = x * x;
    let v = z * x;
    let r = s2 + z * (s3 + z * (s4 + z * (s5 + z * s6)));
    x - ((z * (0.5 * y - v * r) - y) - v * s1)
}

/// FreeBSD's `__kernel_cos(x, y)`: `cos(x + y)` for `|x| <= pi/4`.
#[inline(always)]
fn kernel_cos(x: f64, y: f64) -> f64 {
    let [c1, c2, c3, c4, c5, c6] = COS;
    let z = x * x;
    let r = z * (c1 + z * (c2 + z * (c3 + z * (c4 + z * (c5 + z * c6)))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + (z * r - x * y))
}

/// `sin(x)` (`cosine: false`) or `cos(x)` (`true`) for `|x| < 2^20`, without a branch.
#[inline(always)]
fn inside(x: f64, cosine: bool) -> f64 {
    let (n, head, tail) = reduce(x);
    let quadrant = n.wrapping_add(i64::from(cosine));
    let (s, c) = (kernel_sin(head, tail), kernel_cos(head, tail));
    let value = if quadrant & 1 == 0 { s } else { c };
    let value = if quadrant & 2 == 0 { value } else { -value };
    let tiny = if cosine { 1.0 } else { x };
    if x.abs() < TINY {
        tiny
    } else {
        value
    }
}

/// `sin(x)`.
#[inline(always)]
pub fn sin(x: f64) -> f64 {
    sin_or_cos(x, false)
}

/// `cos(x)`.
#[inline(always)]
pub fn cos(x: f64) -> f64 {
    sin_or_cos(x, true)
}

/// `sin(x)` (`cosine: false`) or `cos(x)` (`true`).
#[inline(always)]
fn sin_or_cos(x: f64, cosine: bool) -> f64 {
    if is_outside(x) {
        outside(x, cosine)
    } else {
        inside(x, cosine)
    }
}

/// Whether `x` is outside [`inside`]'s range (NaN included).
#[inline(always)]
fn is_outside(x: f64) -> bool {
    (x.abs() >= LARGE) | x.is_nan()
}

/// [`sin`] of every value, in place, in loops the compiler vectorizes
/// ([`crate::map::map_all`]).
#[inline(always)]
pub fn sin_all(values: &mut [f64]) {
    crate::map::map_all(
        values,
        is_outside,
        #[inline(always)]
        |x| inside(x, false),
        sin,
    );
}

on_avx2_where_present!(
    /// [`sin_all`], on AVX2 where the CPU has it: for one trial's short loops.
    sin_all_widest,
    sin_all_avx2,
    sin_all
);

/// [`sin_or_cos`] for `|x| >= 2^20`, infinite or NaN: the C library's.
#[cold]
fn outside(x: f64, cosine: bool) -> f64 {
    if cosine {
        x.cos()
    } else {
        x.sin()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Distance in units in the last place between two finite values of one sign
    /// (or a zero and a value of either sign).
    fn ulps(a: f64, b: f64) -> u64 {
        if a.signum() == b.signum() {
            a.to_bits().abs_diff(b.to_bits())
        } else {
            a.abs().to_bits() + b.abs().to_bits()
        }
    }

    #[test]
    fn within_one_ulp_of_the_c_library_and_mostly_equal() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let n = 400_000;
        let mut equal = 0;
        for i in 0..n {
            // The plant's range (a 120-s trial at pi/2 rad/s), near multiples
            // of pi/2 (the hard cases of the reduction), and the whole range.
            let x = match i % 4 {
                0 => rng.random_range(-200.0..200.0),
                1 => {
                    let k = rng.random_range(-1000i32..1000);
                    f64::from(k) * std::f64::consts::FRAC_PI_2 + rng.random_range(-1e-9..1e-9)
                }
                2 => rng.random_range(-1.0..1.0) * 10f64.powi(rng.random_range(-9..1)),
                _ => rng.random_range(-1.0e6..1.0e6),
            };
            for (ours, libm) in [(sin(x), x.sin()), (cos(x), x.cos())] {
                assert!(ulps(ours, libm) <= 1, "at {x:e}: {ours:e} vs {libm:e}");
                equal += u64::from(ours == libm);
            }
        }
        let percent = equal as f64 / (2 * n) as f64 * 100.0;
        // 98.4 % when written.
        assert!(percent > 98.0, "{percent:.2} % equal to the C library's");
    }

    #[test]
    fn edges_of_the_range() {
        assert_eq!(sin(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(sin(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(cos(0.0), 1.0);
        assert_eq!(cos(-0.0), 1.0);
        for x in [1e-300, -1e-300, 5e-324, 1e-9] {
            assert_eq!(sin(x), x, "sin({x:e})");
            assert_eq!(cos(x), 1.0, "cos({x:e})");
        }
        for x in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
            assert!(sin(x).is_nan() && cos(x).is_nan(), "{x}");
        }
        // Either side of the inside range's end.
        for x in [LARGE * (1.0 - f64::EPSILON), LARGE, -LARGE, 1e300] {
            assert!(ulps(sin(x), x.sin()) <= 1, "sin({x:e})");
            assert!(ulps(cos(x), x.cos()) <= 1, "cos({x:e})");
        }
        use std::f64::consts::{FRAC_PI_2, PI};
        assert_eq!(sin(FRAC_PI_2), 1.0);
        assert_eq!(cos(PI), -1.0);
        // `PI` is below pi by this much, which a reduction without the third
        // part of pi/2 would lose.
        assert_eq!(sin(PI), 1.2246467991473532e-16);
        assert_eq!(sin(-PI), -1.2246467991473532e-16);
    }
}
