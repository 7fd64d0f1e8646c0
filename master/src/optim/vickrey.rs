//! The Vickrey option (SPEC §5): fitness thresholded at the best raw fitness
//! seen so far, ties ranked at random.
//!
//! Let `F*_g` be the lowest raw fitness observed up to and including
//! generation `g`. Each individual `i` of generation `g + 1` is told
//! `max(F*_g, F_i)`; in the first generation there is no threshold and the
//! raw fitness is told. Individuals tied at the threshold (and any other
//! exact ties) are ranked uniformly at random: the `tie_break` keys are a
//! uniformly random permutation of `0..λ` drawn from the transform's own
//! seeded ChaCha8 generator. The transform knows nothing of the optimiser,
//! so it works with any [`Optimizer`](super::Optimizer); the raw values are
//! the caller's to log.
//!
//! Without the option, [`positional`] gives the plain scores: the raw
//! fitness and the candidate's position as its key.
//!
//! ```
//! use master::optim::vickrey::Vickrey;
//! use master::optim::CandidateId;
//!
//! let mut v = Vickrey::new(1);
//! let g0 = v.transform(&[(CandidateId(0), 3.0), (CandidateId(1), 2.0)]).unwrap();
//! assert_eq!(g0[1].fitness, 2.0); // no threshold yet
//! let g1 = v.transform(&[(CandidateId(2), 1.0), (CandidateId(3), 5.0)]).unwrap();
//! assert_eq!(g1[0].fitness, 2.0); // max(F*_0 = 2, 1)
//! assert_eq!(g1[1].fitness, 5.0);
//! assert_eq!(v.threshold(), Some(1.0));
//! ```

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{CandidateId, OptimError, Scored};

/// The Vickrey transform's state: the threshold and its generator.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Vickrey {
    rng: ChaCha8Rng,
    /// `F*` over all generations transformed so far.
    best_raw: Option<f64>,
    generations: u64,
    #[serde(skip)]
    keys: Vec<u64>,
}

impl Vickrey {
    /// A transform whose tie-break keys come from `seed`.
    pub fn new(seed: u64) -> Self {
        Vickrey {
            rng: ChaCha8Rng::seed_from_u64(seed),
            best_raw: None,
            generations: 0,
            keys: Vec::new(),
        }
    }

    /// `F*_g`: the lowest raw fitness of all generations transformed so far
    /// (`None` before the first).
    pub fn threshold(&self) -> Option<f64> {
        self.best_raw
    }

    /// Generations transformed so far.
    pub fn generations(&self) -> u64 {
        self.generations
    }

    /// Transform one generation's raw `(id, fitness)` pairs, in the given
    /// order, into what the optimiser is told, then fold the raw values into
    /// the threshold. A non-finite raw fitness is refused with
    /// [`OptimError::NonFiniteFitness`] and changes nothing; so is a
    /// duplicate id ([`OptimError::DuplicateCandidate`]).
    pub fn transform(&mut self, raw: &[(CandidateId, f64)]) -> Result<Vec<Scored>, OptimError> {
        check_raw(raw)?;
        let threshold = self.best_raw;
        self.keys.clear();
        self.keys.extend(0..raw.len() as u64);
        self.keys.shuffle(&mut self.rng);
        let out = raw
            .iter()
            .zip(&self.keys)
            .map(|(&(id, f), &key)| Scored {
                id,
                fitness: threshold.map_or(f, |t| f.max(t)),
                tie_break: key,
            })
            .collect();
        for &(_, f) in raw {
            if self.best_raw.is_none_or(|b| f < b) {
                self.best_raw = Some(f);
            }
        }
        self.generations += 1;
        Ok(out)
    }
}

/// Plain scores (no Vickrey): the raw fitness, the position as the key.
/// Refuses non-finite values and duplicate ids, as [`Vickrey::transform`].
pub fn positional(raw: &[(CandidateId, f64)]) -> Result<Vec<Scored>, OptimError> {
    check_raw(raw)?;
    Ok(raw
        .iter()
        .enumerate()
        .map(|(k, &(id, fitness))| Scored {
            id,
            fitness,
            tie_break: k as u64,
        })
        .collect())
}

fn check_raw(raw: &[(CandidateId, f64)]) -> Result<(), OptimError> {
    for (k, &(id, f)) in raw.iter().enumerate() {
        if !f.is_finite() {
            return Err(OptimError::NonFiniteFitness { id, value: f });
        }
        if raw[..k].iter().any(|(other, _)| *other == id) {
            return Err(OptimError::DuplicateCandidate(id));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(fs: &[f64], first: u64) -> Vec<(CandidateId, f64)> {
        fs.iter()
            .enumerate()
            .map(|(k, f)| (CandidateId(first + k as u64), *f))
            .collect()
    }

    #[test]
    fn first_generation_is_raw_then_thresholded_at_best_so_far() {
        let mut v = Vickrey::new(3);
        let g0 = v.transform(&ids(&[4.0, 2.5, 9.0], 0)).unwrap();
        assert_eq!(
            g0.iter().map(|s| s.fitness).collect::<Vec<_>>(),
            [4.0, 2.5, 9.0]
        );
        let g1 = v.transform(&ids(&[1.0, 3.0, 2.0], 3)).unwrap();
        assert_eq!(
            g1.iter().map(|s| s.fitness).collect::<Vec<_>>(),
            [2.5, 3.0, 2.5]
        );
        assert_eq!(v.threshold(), Some(1.0));
        let g2 = v.transform(&ids(&[1.5, 0.5, 7.0], 6)).unwrap();
        assert_eq!(
            g2.iter().map(|s| s.fitness).collect::<Vec<_>>(),
            [1.5, 1.0, 7.0]
        );
        assert_eq!(g2[0].id, CandidateId(6));
    }

    #[test]
    fn keys_are_a_permutation() {
        let mut v = Vickrey::new(0);
        let s = v.transform(&ids(&[1.0; 12], 0)).unwrap();
        let mut keys: Vec<u64> = s.iter().map(|s| s.tie_break).collect();
        keys.sort_unstable();
        assert_eq!(keys, (0..12).collect::<Vec<_>>());
    }

    /// Over 6000 generations of 3 candidates all tied at the threshold, each
    /// position ranks first about a third of the time (chi-square, 2 dof,
    /// threshold 13.8 = p 0.001).
    #[test]
    fn ties_at_threshold_rank_uniformly_at_random() {
        let mut v = Vickrey::new(42);
        v.transform(&ids(&[0.0, 0.0, 0.0], 0)).unwrap();
        let mut first = [0u32; 3];
        let trials = 6000;
        for g in 0..trials {
            let s = v.transform(&ids(&[1.0, 2.0, 3.0], 3 + 3 * g)).unwrap();
            assert!(s
                .iter()
                .all(|s| s.fitness == 1.0 || s.fitness == 2.0 || s.fitness == 3.0));
            let s = v
                .transform(&ids(&[5.0, 5.0, 5.0], 100_000 + 3 * g))
                .unwrap();
            let winner = (0..3).min_by_key(|&k| s[k].tie_break).unwrap();
            first[winner] += 1;
        }
        let e = trials as f64 / 3.0;
        let chi2: f64 = first.iter().map(|&o| (o as f64 - e).powi(2) / e).sum();
        assert!(chi2 < 13.8, "first-place counts {first:?}, chi2 {chi2}");
    }

    #[test]
    fn bad_input_changes_nothing() {
        let mut v = Vickrey::new(5);
        v.transform(&ids(&[2.0, 3.0], 0)).unwrap();
        let before = serde_json::to_string(&v).unwrap();
        let err = v.transform(&[(CandidateId(2), 1.0), (CandidateId(3), f64::NAN)]);
        assert!(matches!(
            err,
            Err(OptimError::NonFiniteFitness {
                id: CandidateId(3),
                ..
            })
        ));
        let err = v.transform(&[(CandidateId(2), 1.0), (CandidateId(2), 1.0)]);
        assert_eq!(err, Err(OptimError::DuplicateCandidate(CandidateId(2))));
        assert_eq!(serde_json::to_string(&v).unwrap(), before);
        assert_eq!(v.threshold(), Some(2.0));
    }

    #[test]
    fn serde_round_trip_continues_identically() {
        let mut a = Vickrey::new(9);
        a.transform(&ids(&[1.0, 1.0, 1.0, 1.0], 0)).unwrap();
        let mut b: Vickrey = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        for g in 1..5 {
            let raw = ids(&[2.0, 0.5 * g as f64, 1.0, 3.0], 4 * g);
            assert_eq!(a.transform(&raw).unwrap(), b.transform(&raw).unwrap());
        }
    }

    #[test]
    fn positional_keys_are_positions() {
        let s = positional(&ids(&[3.0, 3.0], 7)).unwrap();
        assert_eq!(s[0].tie_break, 0);
        assert_eq!(s[1].tie_break, 1);
        assert_eq!(s[1].fitness, 3.0);
    }
}
