//! Fitness (SPEC §5), minimised: per epoch from its [`EpochOutcome`], then
//! the mean over the `K` epochs, summed in epoch order. Distances in u².
//! The Vickrey option acts on these raw values in the master.

use crate::epoch::EpochOutcome;
use crate::spec::FitnessKind;

/// The fitness of one epoch:
/// - `F_mse = (1/T) Σ_t |x(t) - x*|²`
/// - `F_d = (min_t |x(t) - z*|² + 1) × min_t |x(t) - x*|²`
/// - `F_i = min_t |x(t) - x*|²`
pub fn epoch_fitness(kind: FitnessKind, o: &EpochOutcome) -> f64 {
    match kind {
        FitnessKind::FMse => o.mean_d2_target,
        FitnessKind::FD => (o.min_d2_entry + 1.0) * o.min_d2_target,
        FitnessKind::FI => o.min_d2_target,
    }
}

/// The mean of [`epoch_fitness`] over `outcomes`, summed in their order
/// (NaN for an empty slice; a validated spec has `K ≥ 1`).
pub fn mean_fitness(kind: FitnessKind, outcomes: &[EpochOutcome]) -> f64 {
    let sum: f64 = outcomes.iter().map(|o| epoch_fitness(kind, o)).sum();
    sum / outcomes.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(min_t: f64, min_z: f64, mean_t: f64) -> EpochOutcome {
        EpochOutcome {
            min_d2_target: min_t,
            min_d2_entry: min_z,
            mean_d2_target: mean_t,
            reached_at: None,
            stayed: false,
            direct: false,
            collided_at: None,
        }
    }

    #[test]
    fn the_three_fitnesses_by_hand() {
        let o = outcome(4.0, 0.5, 30.0);
        assert_eq!(epoch_fitness(FitnessKind::FMse, &o), 30.0);
        assert_eq!(epoch_fitness(FitnessKind::FD, &o), 6.0);
        assert_eq!(epoch_fitness(FitnessKind::FI, &o), 4.0);
    }

    #[test]
    fn mean_over_epochs() {
        let os = [outcome(1.0, 0.0, 2.0), outcome(3.0, 1.0, 6.0)];
        assert_eq!(mean_fitness(FitnessKind::FI, &os), 2.0);
        assert_eq!(mean_fitness(FitnessKind::FD, &os), (1.0 + 6.0) / 2.0);
        assert_eq!(mean_fitness(FitnessKind::FMse, &os), 4.0);
    }
}
