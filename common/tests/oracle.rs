//! The hand-written oracle solves SPEC's task: it reaches the target in at
//! least 95% (the bar) of fresh stochastic mazes and of noisy
//! fixed-maze epochs, fixed seeds, 400 epochs each. Measured by the `oracle`
//! example: 0.995-0.997 over 1,000 epochs with three seeds, so the tests
//! also hold it to 0.98, to catch a regression long before the bar.

use common::epoch::{epochs, PreparedEpoch};
use common::eval::evaluate_controller;
use common::oracle::Oracle;
use common::spec::{ExperimentSpec, MazeKind};

fn rates(spec: &ExperimentSpec, seed: u64, n: usize) -> (f64, f64, f64) {
    let descs = epochs(spec, seed, "test", 0, n);
    let prepared = PreparedEpoch::all(spec, &descs).unwrap();
    let mut oracle = Oracle::new(spec);
    let eval = evaluate_controller(spec, &prepared, &mut oracle);
    let reached: Vec<u32> = eval.outcomes.iter().filter_map(|o| o.reached_at).collect();
    let stayed = eval.outcomes.iter().filter(|o| o.stayed).count();
    let mean_time = reached.iter().map(|&t| f64::from(t)).sum::<f64>() / reached.len() as f64;
    (
        reached.len() as f64 / n as f64,
        stayed as f64 / n as f64,
        mean_time,
    )
}

#[test]
fn oracle_reaches_the_target_in_95_percent_of_stochastic_mazes() {
    let spec = ExperimentSpec::default();
    let (success, stay, time) = rates(&spec, 7, 400);
    assert!(success >= 0.98, "success {success}");
    assert!(stay >= 0.98, "stay {stay}");
    // It counts: well within T = 200 steps.
    assert!(time > 30.0 && time < 100.0, "mean time {time}");
}

#[test]
fn oracle_solves_the_fixed_maze() {
    let mut spec = ExperimentSpec::default();
    spec.maze.kind = MazeKind::Fixed;
    let (success, _, _) = rates(&spec, 7, 400);
    assert!(success >= 0.98, "success {success}");
}
