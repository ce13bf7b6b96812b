//! Lane types: one trial (`f64`) or [`Lanes<N>`] (N trials side by side, one
//! per lane). The RLNN is written once over [`Lane`]; the plant's model is
//! written for one trial, and a plant of lanes steps every lane with it in a
//! loop the compiler vectorizes (the model's long chains defeat vectorizing
//! operation by operation).
//!
//! Every operation of [`Lanes<N>`] is the `f64` operation applied lane by lane
//! (IEEE `+ - * /` are exactly rounded, and nothing is fused), so a lane
//! computes the very bits the scalar path computes; the compiler turns the
//! per-lane loops into vector instructions. Branches become [`Lane::select`]s;
//! `exp` ([`exp`]) and the path's `sin` and `cos` ([`trig`]) are the
//! project's own, the same bits at every width and on every host.

/// Defines `$widest(values)`: `$all(values)` compiled for AVX2 where the
/// CPU has it, else for the target's baseline. For callers compiled for the
/// baseline (one trial): the same bits on either, since nothing is fused.
macro_rules! on_avx2_where_present {
    ($(#[$doc:meta])* $widest:ident, $avx2:ident, $all:path) => {
        $(#[$doc])*
        pub fn $widest(values: &mut [f64]) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (detected).
                return unsafe { $avx2(values) };
            }
            $all(values)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        fn $avx2(values: &mut [f64]) {
            $all(values)
        }
    };
}

pub mod exp;
mod map;
pub mod trig;

use std::fmt::Debug;
use std::ops::{Add, AddAssign, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// A per-lane truth value: `bool` for `f64`, [`LaneMask<N>`] for [`Lanes<N>`].
pub trait Mask:
    Copy + Debug + BitAnd<Output = Self> + BitOr<Output = Self> + Not<Output = Self>
{
    /// Whether any lane is true.
    fn any(self) -> bool;
    /// Lane `i` (0 for a scalar).
    fn lane(self, i: usize) -> bool;
    /// Sets lane `i`.
    fn set_lane(&mut self, i: usize, value: bool);
    /// The same truth value in every lane.
    fn splat(value: bool) -> Self;
}

/// One value per trial, with the arithmetic of `f64` in every lane.
pub trait Lane:
    Copy
    + Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// The matching per-lane truth value.
    type Mask: Mask;
    /// Number of lanes.
    const WIDTH: usize;
    /// The same value in every lane.
    fn splat(value: f64) -> Self;
    /// Lane `i`.
    fn lane(&self, i: usize) -> f64;
    /// Sets lane `i`.
    fn set_lane(&mut self, i: usize, value: f64);
    /// `f64::abs` per lane.
    fn abs(self) -> Self;
    /// [`exp::exp`] per lane.
    fn exp(self) -> Self;
    /// [`Lane::exp`] of every value, in place: one loop over all their
    /// lanes, which the compiler vectorizes.
    fn exp_all(values: &mut [Self]);
    /// `self < other` per lane.
    fn lt(self, other: Self) -> Self::Mask;
    /// `self > other` per lane.
    fn gt(self, other: Self) -> Self::Mask;
    /// `self != other` per lane.
    fn ne(self, other: Self) -> Self::Mask;
    /// `f64::is_finite` per lane.
    fn is_finite(self) -> Self::Mask;
    /// `yes` where `mask` holds, `no` elsewhere.
    fn select(mask: Self::Mask, yes: Self, no: Self) -> Self;
    /// Marks a value stored in a loop over values (the units of a net):
    /// for [`Lanes`], it keeps the compiler from vectorizing that loop
    /// across its iterations, with gathers of one lane at a time, instead of
    /// each operation across the lanes. Nothing for `f64`.
    fn settle(&self);
}

impl Mask for bool {
    #[inline(always)]
    fn any(self) -> bool {
        self
    }
    #[inline(always)]
    fn lane(self, _: usize) -> bool {
        self
    }
    #[inline(always)]
    fn set_lane(&mut self, _: usize, value: bool) {
        *self = value;
    }
    #[inline(always)]
    fn splat(value: bool) -> Self {
        value
    }
}

impl Lane for f64 {
    type Mask = bool;
    const WIDTH: usize = 1;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        value
    }
    #[inline(always)]
    fn lane(&self, _: usize) -> f64 {
        *self
    }
    #[inline(always)]
    fn set_lane(&mut self, _: usize, value: f64) {
        *self = value;
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        exp::exp(self)
    }
    #[inline(always)]
    fn exp_all(values: &mut [Self]) {
        exp::exp_all_widest(values);
    }
    #[inline(always)]
    fn lt(self, other: Self) -> bool {
        self < other
    }
    #[inline(always)]
    fn gt(self, other: Self) -> bool {
        self > other
    }
    #[inline(always)]
    fn ne(self, other: Self) -> bool {
        self != other
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn select(mask: bool, yes: Self, no: Self) -> Self {
        if mask {
            yes
        } else {
            no
        }
    }
    #[inline(always)]
    fn settle(&self) {}
}

/// `N` trials' values side by side.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes<const N: usize>(pub [f64; N]);

/// `N` per-lane truth values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LaneMask<const N: usize>(pub [bool; N]);

impl<const N: usize> Mask for LaneMask<N> {
    #[inline(always)]
    fn any(self) -> bool {
        self.0.iter().any(|&b| b)
    }
    #[inline(always)]
    fn lane(self, i: usize) -> bool {
        self.0[i]
    }
    #[inline(always)]
    fn set_lane(&mut self, i: usize, value: bool) {
        self.0[i] = value;
    }
    #[inline(always)]
    fn splat(value: bool) -> Self {
        LaneMask([value; N])
    }
}

macro_rules! mask_op {
    ($trait:ident, $method:ident, $op:tt) => {
        #[allow(clippy::assign_op_pattern)]
        impl<const N: usize> $trait for LaneMask<N> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                let mut out = self.0;
                for (o, b) in out.iter_mut().zip(other.0) {
                    *o = *o $op b;
                }
                LaneMask(out)
            }
        }
    };
}
mask_op!(BitAnd, bitand, &);
mask_op!(BitOr, bitor, |);

impl<const N: usize> Not for LaneMask<N> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        let mut out = self.0;
        for o in &mut out {
            *o = !*o;
        }
        LaneMask(out)
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const N: usize> $trait for Lanes<N> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                self.zip(other, |a, b| a $op b)
            }
        }
        impl<const N: usize> $trait<f64> for Lanes<N> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: f64) -> Self {
                self.map(|a| a $op other)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<const N: usize> Neg for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|v| -v)
    }
}

impl<const N: usize> AddAssign for Lanes<N> {
    #[inline(always)]
    fn add_assign(&mut self, other: Self) {
        *self = *self + other;
    }
}

impl<const N: usize> Lanes<N> {
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut out = self.0;
        for o in &mut out {
            *o = f(*o);
        }
        Lanes(out)
    }
    #[inline(always)]
    fn zip(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = self.0;
        for (o, b) in out.iter_mut().zip(other.0) {
            *o = f(*o, b);
        }
        Lanes(out)
    }
    #[inline(always)]
    fn test(self, other: Self, f: impl Fn(f64, f64) -> bool) -> LaneMask<N> {
        let mut out = [false; N];
        for ((o, a), b) in out.iter_mut().zip(self.0).zip(other.0) {
            *o = f(a, b);
        }
        LaneMask(out)
    }
    /// The lanes of `values`, value after value, where the type has no
    /// padding (every width whose `N` f64s fill its 64-byte alignment or more).
    #[inline(always)]
    fn flatten(values: &mut [Self]) -> Option<&mut [f64]> {
        if size_of::<Self>() != N * size_of::<f64>() {
            return None;
        }
        // SAFETY: `Lanes<N>` is `repr(C)` around `[f64; N]` and, checked
        // above, of exactly its size: a slice of `len` of them is `len * N`
        // contiguous, initialised f64s, borrowed mutably for the same lifetime.
        Some(unsafe {
            std::slice::from_raw_parts_mut(values.as_mut_ptr().cast(), values.len() * N)
        })
    }
}

impl<const N: usize> Lane for Lanes<N> {
    type Mask = LaneMask<N>;
    const WIDTH: usize = N;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        Lanes([value; N])
    }
    #[inline(always)]
    fn lane(&self, i: usize) -> f64 {
        self.0[i]
    }
    #[inline(always)]
    fn set_lane(&mut self, i: usize, value: f64) {
        self.0[i] = value;
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        let mut out = self.0;
        exp::exp_all(&mut out);
        Lanes(out)
    }
    #[inline(always)]
    fn exp_all(values: &mut [Self]) {
        match Lanes::flatten(values) {
            Some(flat) => exp::exp_all(flat),
            None => values.iter_mut().for_each(|v| *v = v.exp()),
        }
    }
    #[inline(always)]
    fn lt(self, other: Self) -> LaneMask<N> {
        self.test(other, |a, b| a < b)
    }
    #[inline(always)]
    fn gt(self, other: Self) -> LaneMask<N> {
        self.test(other, |a, b| a > b)
    }
    #[inline(always)]
    fn ne(self, other: Self) -> LaneMask<N> {
        self.test(other, |a, b| a != b)
    }
    #[inline(always)]
    fn is_finite(self) -> LaneMask<N> {
        self.test(self, |a, _| a.is_finite())
    }
    #[inline(always)]
    fn select(mask: LaneMask<N>, yes: Self, no: Self) -> Self {
        let mut out = no.0;
        for ((o, m), y) in out.iter_mut().zip(mask.0).zip(yes.0) {
            if m {
                *o = y;
            }
        }
        Lanes(out)
    }
    #[inline(always)]
    fn settle(&self) {
        std::hint::black_box(self);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `all` is `one` at every value: at every length around a few chunks
    /// (the padded last chunk included) and at a long one, values `scale`
    /// wide, and with one value `outside` the fast pass's range.
    fn assert_maps(name: &str, all: fn(&mut [f64]), one: fn(f64) -> f64, scale: f64, outside: f64) {
        for len in (0..=3 * crate::map::CHUNK + 1).chain([1001]) {
            let mut values: Vec<f64> = (0..len).map(|i| (i % 97) as f64 / 97.0 - 0.5).collect();
            values.iter_mut().for_each(|v| *v *= scale);
            for with_outside in [false, true] {
                if with_outside && len > 0 {
                    values[len / 2] = outside;
                }
                let mut mapped = values.clone();
                all(&mut mapped);
                let got: Vec<u64> = mapped.iter().map(|x| x.to_bits()).collect();
                let want: Vec<u64> = values.iter().map(|&x| one(x).to_bits()).collect();
                assert_eq!(
                    got, want,
                    "{name}, {len} values, one outside: {with_outside}"
                );
            }
        }
    }

    #[test]
    fn slice_functions_are_their_value_functions() {
        for outside in [f64::NAN, f64::INFINITY] {
            assert_maps("exp_all", exp::exp_all, exp::exp, 80.0, outside);
            assert_maps(
                "exp_all_widest",
                exp::exp_all_widest,
                exp::exp,
                80.0,
                outside,
            );
            assert_maps("sin_all", trig::sin_all, trig::sin, 400.0, outside);
            assert_maps(
                "sin_all_widest",
                trig::sin_all_widest,
                trig::sin,
                400.0,
                outside,
            );
        }
        assert_maps("exp_all", exp::exp_all, exp::exp, 80.0, 600.0);
        assert_maps("sin_all", trig::sin_all, trig::sin, 400.0, 3e6);
    }

    /// Values that exercise signs, zeros, infinities and NaN.
    const SAMPLES: [f64; 8] = [
        0.0,
        -0.0,
        1.5,
        -2.25,
        1e300,
        -1e-310,
        f64::INFINITY,
        f64::NAN,
    ];

    /// The bits of `v`, with every NaN the same (payloads are not compared).
    fn bits(v: f64) -> u64 {
        if v.is_nan() {
            f64::NAN.to_bits()
        } else {
            v.to_bits()
        }
    }

    #[test]
    fn every_lane_is_the_scalar_operation() {
        let a = Lanes(SAMPLES);
        let mut rotated = SAMPLES;
        rotated.rotate_left(3);
        let b = Lanes(rotated);
        let m = a.lt(b);
        for i in 0..8 {
            let (x, y) = (SAMPLES[i], rotated[i]);
            let pairs = [
                ((a + b).0[i], x + y),
                ((a - b).0[i], x - y),
                ((a * b).0[i], x * y),
                ((a / b).0[i], x / y),
                ((a * 3.0).0[i], x * 3.0),
                ((-a).0[i], -x),
                (a.abs().0[i], x.abs()),
                (a.exp().0[i], exp::exp(x)),
                (Lanes::select(m, a, b).0[i], if x < y { x } else { y }),
            ];
            for (k, (lane, scalar)) in pairs.into_iter().enumerate() {
                assert_eq!(bits(lane), bits(scalar), "op {k}, lane {i}: {x} {y}");
            }
            assert_eq!(a.gt(b).lane(i), x > y);
            assert_eq!(a.ne(b).lane(i), x != y);
            assert_eq!(a.is_finite().lane(i), x.is_finite());
        }
    }

    /// `exp_all` over lanes (one flat loop for 8 lanes, value by value for
    /// 4, whose type has padding) gives `exp` of every lane, a value past the
    /// vectorized range included.
    #[test]
    fn exp_of_all_lanes_is_exp_of_each() {
        fn check<const N: usize>() {
            let mut values: Vec<Lanes<N>> = (0..5)
                .map(|k| Lanes(std::array::from_fn(|i| (k * N + i) as f64 * 0.37 - 6.0)))
                .collect();
            values[3].0[1] = -600.0;
            let expected: Vec<[u64; N]> = values
                .iter()
                .map(|v| v.0.map(|x| exp::exp(x).to_bits()))
                .collect();
            Lane::exp_all(&mut values);
            let got: Vec<[u64; N]> = values.iter().map(|v| v.0.map(f64::to_bits)).collect();
            assert_eq!(got, expected);
        }
        check::<8>();
        check::<4>();
        assert!(Lanes::<8>::flatten(&mut [Lanes([0.0; 8])]).is_some());
        assert!(Lanes::<4>::flatten(&mut [Lanes([0.0; 4])]).is_none());
    }

    #[test]
    fn masks_combine_per_lane() {
        let t = LaneMask([true, false, true, false]);
        let u = LaneMask([true, true, false, false]);
        assert_eq!(t & u, LaneMask([true, false, false, false]));
        assert_eq!(t | u, LaneMask([true, true, true, false]));
        assert_eq!(!t, LaneMask([false, true, false, true]));
        assert!(t.any() && !(t & !t).any());
    }
}
