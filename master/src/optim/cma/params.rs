//! Default strategy parameters of `(μ/μ_w, λ)`-CMA-ES, as pycma 4.x sets them.
//!
//! The formulas are those of Hansen's tutorial (arXiv:1604.00772, table 1)
//! with pycma's refinements, so that the two implementations can be held to
//! the same numbers:
//! - `c_1` carries pycma's factor `min(1, λ/6)` and `c_μ` its offset `0.25`
//!   (`α_cov (0.25 + μ_eff - 2 + 1/μ_eff) / ((n+2)² + α_cov μ_eff / 2)`);
//! - `c_σ = min(1/2, (μ_eff + 2) / (n + μ_eff + 3))` and
//!   `d_σ = 1 + 2 max(0, d (√((μ_eff-1)/(n+1))) - 1) + c_σ` with pycma's
//!   `d = max(1, 3 (1 - 2^(-n/9)))`;
//! - negative weights are scaled as pycma's `finalize_negative_weights`
//!   (zero decay, the `μ_eff⁻` limit and the positive-definiteness limit);
//! - the separable mode uses pycma's `c1_sep`, `cmu_sep`, `cc_sep`.

use common::math;
use serde::{Deserialize, Serialize};

/// Derived, immutable parameters of one CMA-ES instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrategyParams {
    /// Dimension `n`.
    pub n: usize,
    /// Population size `λ`.
    pub lambda: usize,
    /// Number of positive weights `μ = ⌊λ/2⌋`.
    pub mu: usize,
    /// All `λ` recombination weights, positive ones summing to 1, negative
    /// ones finalised for the active update.
    pub weights: Vec<f64>,
    /// Variance-effective selection mass of the positive weights.
    pub mueff: f64,
    /// Cumulation constant of the step-size path.
    pub cs: f64,
    /// Step-size damping.
    pub damps: f64,
    /// Cumulation constant of the rank-one path.
    pub cc: f64,
    /// Rank-one learning rate.
    pub c1: f64,
    /// Rank-μ learning rate.
    pub cmu: f64,
    /// `E‖N(0, I_n)‖`, exact.
    pub chi_n: f64,
}

impl StrategyParams {
    /// Parameters for dimension `n >= 1` and population size `lambda >= 2`.
    /// `separable` selects the diagonal learning rates. `active = false`
    /// zeroes the negative weights (plain `(μ/μ_w, λ)` rank-μ update).
    pub fn new(n: usize, lambda: usize, separable: bool, active: bool) -> Self {
        let nf = n as f64;
        let mu = lambda / 2;
        let ln_half = math::ln((lambda as f64 + 1.0) / 2.0);
        let mut weights: Vec<f64> = (1..=lambda).map(|i| ln_half - math::ln(i as f64)).collect();
        let pos_sum: f64 = weights.iter().filter(|w| **w > 0.0).sum();
        let pos_sq: f64 = weights.iter().filter(|w| **w > 0.0).map(|w| w * w).sum();
        let mueff = pos_sum * pos_sum / pos_sq;
        let neg_sum: f64 = weights.iter().filter(|w| **w < 0.0).map(|w| -w).sum();
        let neg_sq: f64 = weights.iter().filter(|w| **w < 0.0).map(|w| w * w).sum();
        let mueff_minus = if neg_sq > 0.0 {
            neg_sum * neg_sum / neg_sq
        } else {
            0.0
        };
        for w in weights.iter_mut().filter(|w| **w > 0.0) {
            *w /= pos_sum;
        }

        let (cc, c1, cmu) = if separable {
            let cc = (1.0 + 1.0 / nf + mueff / nf) / (nf.sqrt() + 1.0 / nf + 2.0 * mueff / nf);
            let c1 = 1.0 / (nf + 2.0 * nf.sqrt() + mueff / nf);
            let cmu = (1.0 - c1)
                .min((0.25 + mueff + 1.0 / mueff - 2.0) / (nf + 4.0 * nf.sqrt() + mueff / 2.0));
            (cc, c1, cmu)
        } else {
            let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
            let c1 = (lambda as f64 / 6.0).min(1.0) * 2.0 / ((nf + 1.3).powi(2) + mueff);
            let alpha_cov = 2.0;
            let cmu = (1.0 - c1).min(
                alpha_cov * (0.25 + mueff - 2.0 + 1.0 / mueff)
                    / ((nf + 2.0).powi(2) + alpha_cov * mueff / 2.0),
            );
            (cc, c1, cmu)
        };

        // Negative weights: pycma's finalize_negative_weights. The
        // positive-definiteness limit is applied in both modes (it also keeps
        // every diagonal variance positive in the separable mode).
        if neg_sum > 0.0 {
            if active && cmu > 0.0 {
                let mut target = 1.0 + c1 / cmu;
                target = target.min((1.0 - c1 - cmu) / cmu / nf);
                target = target.min(1.0 + 2.0 * mueff_minus / (mueff + 2.0));
                let scale = target / neg_sum;
                for w in weights.iter_mut().filter(|w| **w < 0.0) {
                    *w *= scale;
                }
            } else {
                for w in weights.iter_mut().filter(|w| **w < 0.0) {
                    *w = 0.0;
                }
            }
        }

        let cs = ((mueff + 2.0) / (nf + mueff + 3.0)).min(0.5);
        let d_in = (3.0 * (1.0 - math::powf(0.5, nf / 9.0))).max(1.0);
        let damps = 1.0 + 2.0 * (d_in * ((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;

        StrategyParams {
            n,
            lambda,
            mu,
            weights,
            mueff,
            cs,
            damps,
            cc,
            c1,
            cmu,
            chi_n: chi_n(n),
        }
    }

    /// Sum of all weights (negative ones included).
    pub fn weight_sum(&self) -> f64 {
        self.weights.iter().sum()
    }

    /// pycma's lazy gap between eigendecompositions, in generations:
    /// `1 / (c_1 + c_μ) / n / 10`.
    pub fn pycma_eigen_gap(&self) -> f64 {
        1.0 / (self.c1 + self.cmu + 1e-23) / self.n as f64 / 10.0
    }
}

/// `E‖N(0, I_n)‖ = √2 Γ((n+1)/2) / Γ(n/2)`, by the recurrence
/// `r_{k+1} = (k/2) / r_k` on `r_k = Γ((k+1)/2) / Γ(k/2)`, `r_1 = 1/√π`.
pub fn chi_n(n: usize) -> f64 {
    if n > 10_000 {
        let nf = n as f64;
        return nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
    }
    let mut r = 1.0 / std::f64::consts::PI.sqrt();
    for k in 1..n {
        r = (k as f64 / 2.0) / r;
    }
    std::f64::consts::SQRT_2 * r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * b.abs().max(1e-12)
    }

    /// Figures printed by pycma 4.6.0 (`es.sp`, `es.adapt_sigma`,
    /// `es.sm.parameters()`) for n = 10 and n = 200.
    #[test]
    fn matches_pycma_defaults_n10_and_n200() {
        let p = StrategyParams::new(10, 10, false, true);
        assert_eq!(p.mu, 5);
        assert!(close(p.mueff, 3.1672992814107017));
        assert!(close(p.cs, 0.3196142529106334));
        assert!(close(p.damps, 1.3196142529106334));
        assert!(close(p.cc, 0.29499038303562225));
        assert!(close(p.c1, 0.015283824524751714));
        assert!(close(p.cmu, 0.02355177665041747));
        assert!(close(p.chi_n, 3.084327759799864));
        assert!(close(p.pycma_eigen_gap(), 0.2574956920299673));
        let pycma_w = [
            0.45627264690340597,
            0.2707530970017852,
            0.16223111715866978,
            0.08523354710016448,
            0.025509591835974777,
            -0.08001260758087224,
            -0.22176416099914653,
            -0.34455494178482093,
            -0.45286408637842196,
            -0.5497499176973853,
        ];
        for (a, b) in p.weights.iter().zip(pycma_w) {
            assert!(close(*a, b), "{a} vs {b}");
        }

        let p = StrategyParams::new(200, 19, false, true);
        assert!(close(p.mueff, 5.64756732755132));
        assert!(close(p.cs, 0.03665303854487586));
        assert!(close(p.damps, 1.0366530385448758));
        assert!(close(p.cc, 0.01974079883202314));
        assert!(close(p.c1, 4.934940511888859e-05));
        assert!(close(p.cmu, 0.0001996897772602031));
        assert!(close(p.weights[18], -0.22791246138105406));
        // pycma approximates E‖N(0,I)‖ above n = 100 (within 5e-5); ours is exact.
        assert!((p.chi_n - 14.124469071705464).abs() < 1e-9);
    }

    #[test]
    fn separable_rates_match_pycma_n200() {
        let p = StrategyParams::new(200, 19, true, true);
        assert!(close(p.c1, 0.0043799615010653966));
        assert!(close(p.cmu, 0.0157083857365179));
        assert!(close(p.cc, 0.0727447277338208));
    }

    #[test]
    fn passive_mode_has_no_negative_weights() {
        let p = StrategyParams::new(10, 10, false, false);
        assert!(p.weights.iter().all(|w| *w >= 0.0));
        assert!((p.weight_sum() - 1.0).abs() < 1e-12);
    }
}
