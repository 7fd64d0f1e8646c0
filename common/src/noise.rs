//! Epoch noise (SPEC §2, §3): a pure function of (epoch seed, step,
//! channel), precomputed once per epoch into an [`EpochNoise`] table that
//! every genome of a batch shares (common random numbers). The table never
//! depends on what the robot does.
//!
//! # Draw order (version-stable)
//! The generator is [`crate::seeds::rng_from_seed`]`(epoch.seed)`. From it,
//! in this order:
//! 1. start offsets: `dx`, `dy` (each `U[-j, j]` u, `j = robot.start_jitter`,
//!    converted to m) and `dθ` (`U[-h, h]`, `h = robot.start_heading_jitter_deg`,
//!    converted to rad), each by [`crate::seeds::uniform`];
//! 2. for each step `t = 1..=T`: the left then the right motor multiplier
//!    `1 + σ_m z`, then sensor noises `σ_s z` for rays 0 to 7, where each `z`
//!    is a standard normal drawn with [`crate::normal::standard_normal`]
//!    (`rand_distr`'s ziggurat on `libm`).
//!
//! Zero standard deviations still consume their draws, so changing a noise
//! level never shifts the other channels.

use crate::normal::standard_normal;
use serde::{Deserialize, Serialize};

use crate::controller::N_SENSORS;
use crate::seeds::{rng_from_seed, uniform};
use crate::spec::ExperimentSpec;

/// The noise of one epoch, for all `T` steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochNoise {
    /// Start offsets `(dx m, dy m, dθ rad)`.
    pub start: [f64; 3],
    /// Per step (index `t - 1`): the (left, right) wheel speed multipliers.
    pub motor: Vec<[f64; 2]>,
    /// Per step (index `t - 1`): the additive noise of each ray's reading.
    pub sensor: Vec<[f64; N_SENSORS]>,
}

impl EpochNoise {
    /// Draw the table of an epoch with noise seed `seed` (see the module doc
    /// for the order). `spec` must be valid.
    pub fn new(spec: &ExperimentSpec, seed: u64) -> Self {
        let mut noise = Self {
            start: [0.0; 3],
            motor: Vec::new(),
            sensor: Vec::new(),
        };
        noise.redraw(spec, seed);
        noise
    }

    /// Make this table [`Self::new`]`(spec, seed)` in place, in the memory
    /// of the table it replaces (an epoch's table is drawn again at every
    /// generation).
    pub fn redraw(&mut self, spec: &ExperimentSpec, seed: u64) {
        let steps = spec.epoch.steps as usize;
        let mut rng = rng_from_seed(seed);
        let j = spec.robot.start_jitter * spec.maze.unit;
        let h = spec.robot.start_heading_jitter_deg.to_radians();
        let start = [
            uniform(&mut rng, -j, j),
            uniform(&mut rng, -j, j),
            uniform(&mut rng, -h, h),
        ];
        let sm = spec.robot.motor_noise;
        let ss = spec.sensors.noise;
        let (motor, sensor) = (&mut self.motor, &mut self.sensor);
        motor.clear();
        sensor.clear();
        motor.reserve(steps);
        sensor.reserve(steps);
        for _ in 0..steps {
            let l = standard_normal(&mut rng);
            let r = standard_normal(&mut rng);
            motor.push([1.0 + sm * l, 1.0 + sm * r]);
            let mut s = [0.0; N_SENSORS];
            for v in &mut s {
                *v = ss * standard_normal(&mut rng);
            }
            sensor.push(s);
        }
        self.start = start;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_redrawn_in_place_equals_a_new_one() {
        let mut spec = ExperimentSpec::default();
        let mut t = EpochNoise::new(&spec, 7);
        t.redraw(&spec, 8);
        assert_eq!(t, EpochNoise::new(&spec, 8));
        spec.epoch.steps = 50;
        t.redraw(&spec, 9);
        assert_eq!(t, EpochNoise::new(&spec, 9), "a shorter epoch");
    }

    #[test]
    fn same_seed_same_table_and_seeds_differ() {
        let spec = ExperimentSpec::default();
        let a = EpochNoise::new(&spec, 7);
        assert_eq!(a, EpochNoise::new(&spec, 7));
        assert_ne!(a, EpochNoise::new(&spec, 8));
        assert_eq!(a.motor.len(), 200);
        assert_eq!(a.sensor.len(), 200);
    }

    #[test]
    fn moments_match_the_spec() {
        // 200 steps x 50 seeds = 10,000 draws per channel group; the sample
        // standard deviations must be within 5% of 0.05 and 0.02, the means
        // within 4 standard errors, and the start offsets in range.
        let spec = ExperimentSpec::default();
        let (mut m, mut m2, mut s, mut s2) = (0.0, 0.0, 0.0, 0.0);
        let (mut nm, mut ns) = (0.0, 0.0);
        for seed in 0..50 {
            let t = EpochNoise::new(&spec, seed);
            assert!(t.start[0].abs() <= 0.005 && t.start[1].abs() <= 0.005);
            assert!(t.start[2].abs() <= 5f64.to_radians());
            for k in 0..200 {
                for &v in &t.motor[k] {
                    m += v - 1.0;
                    m2 += (v - 1.0) * (v - 1.0);
                    nm += 1.0;
                }
                for &v in &t.sensor[k] {
                    s += v;
                    s2 += v * v;
                    ns += 1.0;
                }
            }
        }
        let sd_m = (m2 / nm - (m / nm).powi(2)).sqrt();
        let sd_s = (s2 / ns - (s / ns).powi(2)).sqrt();
        assert!((sd_m - 0.05).abs() < 0.05 * 0.05, "motor sd {sd_m}");
        assert!((sd_s - 0.02).abs() < 0.02 * 0.05, "sensor sd {sd_s}");
        assert!((m / nm).abs() < 4.0 * 0.05 / nm.sqrt());
        assert!((s / ns).abs() < 4.0 * 0.02 / ns.sqrt());
    }

    #[test]
    fn zero_noise_is_exact() {
        let mut spec = ExperimentSpec::default();
        spec.robot.motor_noise = 0.0;
        spec.sensors.noise = 0.0;
        let t = EpochNoise::new(&spec, 3);
        assert!(t.motor.iter().all(|m| *m == [1.0, 1.0]));
        assert!(t.sensor.iter().all(|s| s.iter().all(|&v| v == 0.0)));
    }
}
