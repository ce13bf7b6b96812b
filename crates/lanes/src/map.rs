//! The two-pass, chunked map of a function over a slice that the project's
//! own `exp`, `sin` and `cos` are vectorized with.

/// Width of the chunks of [`map_all`]: one AVX-512 register of `f64`, two AVX2 ones.
pub(crate) const CHUNK: usize = 8;

/// A function of one value over a slice, in place: `fast(x)` where no value
/// is `outside` (it must be right there, and is written without branches),
/// else `each(x)` for every value. Two passes: is any value outside, then
/// the values in chunks of [`CHUNK`], the last one padded with zeros (0 must
/// not be outside), loops of fixed length that the compiler vectorizes whole,
/// with no scalar remainder. `for` loops, not `for_each` or
/// `fold`, which are functions of their own that a caller compiled for a
/// wider unit may not inline; for the same reason, the functions passed
/// should be `#[inline(always)]` (closures too).
#[inline(always)]
pub(crate) fn map_all(
    values: &mut [f64],
    outside: impl Fn(f64) -> bool,
    fast: impl Fn(f64) -> f64,
    each: impl Fn(f64) -> f64,
) {
    let mut any_outside = false;
    for &x in values.iter() {
        any_outside |= outside(x);
    }
    if any_outside {
        for v in values.iter_mut() {
            *v = each(*v);
        }
        return;
    }
    let mut chunks = values.chunks_exact_mut(CHUNK);
    for chunk in &mut chunks {
        for v in chunk.iter_mut() {
            *v = fast(*v);
        }
    }
    let rest = chunks.into_remainder();
    if !rest.is_empty() {
        let mut padded = [0.0; CHUNK];
        padded[..rest.len()].copy_from_slice(rest);
        for v in padded.iter_mut() {
            *v = fast(*v);
        }
        rest.copy_from_slice(&padded[..rest.len()]);
    }
}
