//! Test statistics of one controller over a set of epochs (SPEC §7).

use serde::{Deserialize, Serialize};

use common::epoch::EpochOutcome;

/// What a monitoring or final test reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestStats {
    /// Epochs tested.
    pub epochs: u32,
    /// Mean raw fitness over the epochs.
    pub fitness: f64,
    /// Fraction of epochs that reached the target region (the paper's success).
    pub success: f64,
    /// Fraction in the target region at `t = T`.
    pub stay: f64,
    /// Fraction that reached the target without entering another branch.
    pub direct: f64,
    /// Mean time to target over the epochs that reached it (steps); NaN if
    /// none (`null` in JSON).
    #[serde(with = "nan_as_null")]
    pub time_mean: f64,
    /// Standard deviation of the time to target (steps); NaN if fewer than 2
    /// (`null` in JSON).
    #[serde(with = "nan_as_null")]
    pub time_sd: f64,
}

/// JSON has no NaN: write it as `null` and read `null` back as NaN, so that
/// champion files and checkpoints of runs that never reached the target
/// round-trip.
pub mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_nan() {
            s.serialize_none()
        } else {
            s.serialize_some(x)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

impl TestStats {
    /// Aggregate `outcomes` (in epoch order) with their per-epoch fitness.
    pub fn from_outcomes(outcomes: &[EpochOutcome], fitness: f64) -> Self {
        let n = outcomes.len().max(1) as f64;
        let count =
            |f: &dyn Fn(&EpochOutcome) -> bool| outcomes.iter().filter(|o| f(o)).count() as f64 / n;
        let times: Vec<f64> = outcomes
            .iter()
            .filter_map(|o| o.reached_at.map(f64::from))
            .collect();
        let (time_mean, time_sd) = mean_sd(&times);
        Self {
            epochs: outcomes.len() as u32,
            fitness,
            success: count(&|o| o.reached_at.is_some()),
            stay: count(&|o| o.stayed),
            direct: count(&|o| o.direct),
            time_mean,
            time_sd,
        }
    }

    /// Champion order: higher success first, then lower test fitness.
    pub fn better_than(&self, other: &TestStats) -> bool {
        self.success > other.success
            || (self.success == other.success && self.fitness < other.fitness)
    }
}

/// Mean and sample standard deviation, summed in order; NaN where undefined.
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// The `q`-quantile (0..=1) of sorted data, linear interpolation.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    sorted[lo] + (sorted[hi] - sorted[lo]) * frac
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(reached_at: Option<u32>, stayed: bool, direct: bool) -> EpochOutcome {
        EpochOutcome {
            min_d2_target: 0.0,
            min_d2_entry: 0.0,
            mean_d2_target: 0.0,
            reached_at,
            stayed,
            direct,
            collided_at: None,
        }
    }

    #[test]
    fn rates_and_times_are_counted_over_the_right_epochs() {
        let o = [
            outcome(Some(40), true, true),
            outcome(Some(60), false, false),
            outcome(None, false, false),
            outcome(None, false, false),
        ];
        let s = TestStats::from_outcomes(&o, 1.5);
        assert_eq!(s.epochs, 4);
        assert_eq!(s.success, 0.5);
        assert_eq!(s.stay, 0.25);
        assert_eq!(s.direct, 0.25);
        assert_eq!(s.time_mean, 50.0);
        assert!((s.time_sd - 200f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.fitness, 1.5);
    }

    #[test]
    fn stats_without_any_success_round_trip_through_json() {
        let s = TestStats::from_outcomes(&[outcome(None, false, false)], 3.0);
        assert!(s.time_mean.is_nan() && s.time_sd.is_nan());
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"time_mean\":null"), "{json}");
        let back: TestStats = serde_json::from_str(&json).unwrap();
        assert!(back.time_mean.is_nan() && back.time_sd.is_nan());
        assert_eq!(back.success, 0.0);
        let t = TestStats::from_outcomes(
            &[outcome(Some(7), true, true), outcome(Some(9), true, true)],
            1.0,
        );
        let back: TestStats = serde_json::from_str(&serde_json::to_string(&t).unwrap()).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn champion_order_prefers_success_then_fitness() {
        let a = TestStats::from_outcomes(&[outcome(Some(5), false, false)], 2.0);
        let b = TestStats::from_outcomes(&[outcome(None, false, false)], 0.1);
        let c = TestStats::from_outcomes(&[outcome(Some(9), false, false)], 1.0);
        assert!(a.better_than(&b));
        assert!(!b.better_than(&a));
        assert!(c.better_than(&a));
        assert!(!a.better_than(&a));
    }

    #[test]
    fn quantiles_interpolate() {
        let xs = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&xs, 0.5), 3.0);
        assert_eq!(quantile(&xs, 0.25), 2.0);
        assert_eq!(quantile(&[1.0, 2.0], 0.5), 1.5);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
