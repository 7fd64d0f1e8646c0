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
//! Drawing and reports may use the standard library: they shape no result.

/// `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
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
