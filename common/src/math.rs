//! The transcendental functions behind every result, from the pure-Rust
//! [`libm`] crate, so that a run is the same on every machine.
//!
//! `f64::sin_cos`, `exp`, `ln` and `powf` of the standard library call the
//! platform's C library, and its versions differ in the last bit: glibc
//! picks a variant per CPU at load time (its FMA and SSE2 `sincos` disagree
//! on some inputs; a 3,000-evaluation run differed after 30 generations when
//! glibc was told to ignore FMA), and other C libraries differ again. The
//! `libm` crate is plain Rust arithmetic (Rust never fuses a multiply and an
//! add on its own), so these give the same bits on any CPU, OS or C
//! library, and a cluster of mixed machines stays deterministic (tested by
//! `tests/tests/platform.rs`, which reruns a `master run` with glibc's FMA
//! and AVX2 variants switched off). `sqrt`, `floor`, `min`, `max` and `powi`
//! with small exponents are exact or compiled in line, and need no wrapper.
//!
//! The normal sampler ([`crate::normal`]) and the ESN's spectral radius
//! (`libm::hypot`) call `libm` directly.
//!
//! Drawing and reports may use the standard library: they shape no result.

/// `(sin x, cos x)`: bitwise `libm::sincos(x)` (tested), with the
/// arguments a simulation meets (`|x| < 2^20 π/2`) computed in line: the
/// same FreeBSD/musl algorithm as `libm`'s (kernels `k_sin`, `k_cos` and the
/// small- and medium-argument branches of `rem_pio2`), the same operations
/// in the same order, so the epoch loops pay no call and run it in their
/// own instruction set. Larger arguments, infinities and NaN go to `libm`.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let ix = ((x.to_bits() >> 32) as u32) & 0x7fff_ffff;
    // |x| ~< π/4
    if ix <= 0x3fe9_21fb {
        // |x| < 2^-27 √2: sin x = x and cos x = 1 to the last bit
        if ix < 0x3e46_a09e {
            return (x, 1.0);
        }
        return (k_sin(x, 0.0, false), k_cos(x, 0.0));
    }
    if ix >= 0x4139_21fb {
        return libm::sincos(x);
    }
    let (n, y0, y1) = rem_pio2(x, ix);
    let s = k_sin(y0, y1, true);
    let c = k_cos(y0, y1);
    match n & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

// The port of `libm` 0.2's `sincos` (origin: FreeBSD `s_sin.c`, `k_sin.c`,
// `k_cos.c`, `e_rem_pio2.c`; Copyright (C) 1993 by Sun Microsystems, Inc.;
// "Permission to use, copy, modify, and distribute this software is freely
// granted, provided that this notice is preserved").

const S1: f64 = f64::from_bits(0xbfc55555_55555549); // -1.66666666666666324348e-01
const S2: f64 = f64::from_bits(0x3f811111_1110f8a6); // 8.33333333332248946124e-03
const S3: f64 = f64::from_bits(0xbf2a01a0_19c161d5); // -1.98412698298579493134e-04
const S4: f64 = f64::from_bits(0x3ec71de3_57b1fe7d); // 2.75573137070700676789e-06
const S5: f64 = f64::from_bits(0xbe5ae5e6_8a2b9ceb); // -2.50507602534068634195e-08
const S6: f64 = f64::from_bits(0x3de5d93a_5acfd57c); // 1.58969099521155010221e-10

const C1: f64 = f64::from_bits(0x3fa55555_5555554c); // 4.16666666666666019037e-02
const C2: f64 = f64::from_bits(0xbf56c16c_16c15177); // -1.38888888888741095749e-03
const C3: f64 = f64::from_bits(0x3efa01a0_19cb1590); // 2.48015872894767294178e-05
const C4: f64 = f64::from_bits(0xbe927e4f_809c52ad); // -2.75573143513906633035e-07
const C5: f64 = f64::from_bits(0x3e21ee9e_bdb4b1c4); // 2.08757232129817482790e-09
const C6: f64 = f64::from_bits(0xbda8fae9_be8838d4); // -1.13596475577881948265e-11

/// `sin(x + y)` on `[-π/4, π/4]`, `y` the tail of `x` (`with_tail`: `y` is
/// not zero).
#[inline(always)]
fn k_sin(x: f64, y: f64, with_tail: bool) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    if with_tail {
        x - ((z * (0.5 * y - v * r) - y) - v * S1)
    } else {
        x + v * (S1 + z * r)
    }
}

/// `cos(x + y)` on `[-π/4, π/4]`.
#[inline(always)]
fn k_cos(x: f64, y: f64) -> f64 {
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + (z * r - x * y))
}

const TO_INT: f64 = 1.5 / f64::EPSILON;
const INV_PIO2: f64 = f64::from_bits(0x3fe45f30_6dc9c883); // 6.36619772367581382433e-01
const PIO2_1: f64 = f64::from_bits(0x3ff921fb_54400000); // 1.57079632673412561417e+00
const PIO2_1T: f64 = f64::from_bits(0x3dd0b461_1a626331); // 6.07710050650619224932e-11
const PIO2_2: f64 = f64::from_bits(0x3dd0b461_1a600000); // 6.07710050630396597660e-11
const PIO2_2T: f64 = f64::from_bits(0x3ba3198a_2e037073); // 2.02226624879595063154e-21
const PIO2_3: f64 = f64::from_bits(0x3ba3198a_2e000000); // 2.02226624871116645580e-21
const PIO2_3T: f64 = f64::from_bits(0x397b839a_252049c1); // 8.47842766036889956997e-32

/// `x = n π/2 + y0 + y1` for `π/4 ~< |x| < 2^20 π/2` (`ix`: the high word
/// of `|x|`).
#[inline(always)]
fn rem_pio2(x: f64, ix: u32) -> (i32, f64, f64) {
    let negative = x.is_sign_negative();
    // `x - k π/2` in one round, good to 85 bits, when no cancellation.
    let near = |k: f64, n: i32| {
        if negative {
            let z = x + k * PIO2_1;
            let y0 = z + k * PIO2_1T;
            (-n, y0, (z - y0) + k * PIO2_1T)
        } else {
            let z = x - k * PIO2_1;
            let y0 = z - k * PIO2_1T;
            (n, y0, (z - y0) - k * PIO2_1T)
        }
    };
    if ix <= 0x400f_6a7a {
        // |x| ~<= 5π/4
        if (ix & 0xfffff) == 0x921fb {
            return rem_pio2_medium(x, ix); // |x| ~= π/2 or π
        }
        if ix <= 0x4002_d97c {
            return near(1.0, 1); // |x| ~<= 3π/4
        }
        return near(2.0, 2);
    }
    if ix <= 0x401c_463b {
        // |x| ~<= 9π/4
        if ix <= 0x4015_fdbc {
            // |x| ~<= 7π/4
            if ix == 0x4012_d97c {
                return rem_pio2_medium(x, ix); // |x| ~= 3π/2
            }
            return near(3.0, 3);
        }
        if ix == 0x4019_21fb {
            return rem_pio2_medium(x, ix); // |x| ~= 2π
        }
        return near(4.0, 4);
    }
    rem_pio2_medium(x, ix)
}

#[inline(always)]
fn rem_pio2_medium(x: f64, ix: u32) -> (i32, f64, f64) {
    // rint(x / (π/2)), round to nearest
    let f_n = (x * INV_PIO2 + TO_INT) - TO_INT;
    let n = f_n as i32;
    let exponent = |y: f64| ((y.to_bits() >> 52) as i32) & 0x7ff;
    // One more round: `t` less `f_n` times the next piece of π/2, `hi` + `lo`.
    let another = |t: f64, hi: f64, lo: f64| {
        let w = f_n * hi;
        let r = t - w;
        let w = f_n * lo - ((t - r) - w);
        (r, w, r - w)
    };
    let mut r = x - f_n * PIO2_1;
    let mut w = f_n * PIO2_1T; // 1st round, good to 85 bits
    let mut y0 = r - w;
    let ex = (ix >> 20) as i32;
    if ex - exponent(y0) > 16 {
        (r, w, y0) = another(r, PIO2_2, PIO2_2T); // 2nd round, good to 118 bits
        if ex - exponent(y0) > 49 {
            // 3rd round, good to 151 bits, covers all cases
            (r, w, y0) = another(r, PIO2_3, PIO2_3T);
        }
    }
    let y1 = (r - y0) - w;
    (n, y0, y1)
}

/// `sin x`.
#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}

/// `cos x`.
#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}

/// `tan x`.
#[inline]
pub fn tan(x: f64) -> f64 {
    libm::tan(x)
}

/// `e^x`.
#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}

/// The natural logarithm.
#[inline]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}

/// `x^y`.
#[inline]
pub fn powf(x: f64, y: f64) -> f64 {
    libm::pow(x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_is_bitwise_libm() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(29);
        let mut xs: Vec<f64> = (0..2_000_000)
            .map(|_| rng.random_range(-12.0..12.0))
            .collect();
        // Near every multiple of π/4 up to 2^21 π/2 (the branch points,
        // where the reduction cancels), a few thousand ulps either side.
        for k in (-64i64..=64).chain([1 << 19, 1 << 20, (1 << 20) + 1, 1 << 21]) {
            let c = k as f64 * std::f64::consts::FRAC_PI_4;
            for d in -3000i64..=3000 {
                xs.push(f64::from_bits((c.to_bits() as i64 + d * 7) as u64));
                xs.push(-f64::from_bits((c.to_bits() as i64 + d * 7) as u64));
            }
        }
        // Every magnitude, and the special values.
        xs.extend((0..200_000).map(|_| f64::from_bits(rng.random::<u64>())));
        xs.extend([0.0, -0.0, 1e-300, -5e-324, 1e-9, 2e-8, f64::MIN_POSITIVE]);
        xs.extend([f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e300, -1e22]);
        for x in xs {
            let (s, c) = sin_cos(x);
            let (ls, lc) = libm::sincos(x);
            assert_eq!(
                (s.to_bits(), c.to_bits()),
                (ls.to_bits(), lc.to_bits()),
                "sin_cos({x:e}) = ({s}, {c}), libm ({ls}, {lc})"
            );
        }
    }

    #[test]
    fn math_agrees_with_std_to_an_ulp() {
        // Same functions, another implementation: within one ulp of the
        // platform's on a grid (both are faithfully rounded).
        let ulps = |a: f64, b: f64| (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs();
        for k in -20_000..=20_000 {
            let x = k as f64 * 1.7e-4 * std::f64::consts::PI;
            let (s, c) = sin_cos(x);
            assert!(ulps(s, x.sin()) <= 1 && ulps(c, x.cos()) <= 1, "{x}");
            assert!(ulps(sin(x), x.sin()) <= 1 && ulps(cos(x), x.cos()) <= 1);
            assert!(ulps(exp(x), x.exp()) <= 1, "{x}");
            let y = x.abs() + 1e-3;
            assert!(ulps(ln(y), y.ln()) <= 1, "{y}");
            assert!(ulps(powf(y, 1.5), y.powf(1.5)) <= 1, "{y}");
        }
        assert!(ulps(tan(0.3), 0.3f64.tan()) <= 1);
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }
}
