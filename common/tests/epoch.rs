//! The epoch runner, fitness and batch entry point, with scripted
//! controllers and real MLP/ESN genomes.

use common::controller::mlp::MlpSpec;
use common::controller::{Controller, ControllerSpec, N_SENSORS, N_WHEELS};
use common::epoch::{epochs, run_epoch, EpochDesc, PreparedEpoch, Trajectory};
use common::eval::{evaluate_batch, EvalError};
use common::fitness::{epoch_fitness, mean_fitness};
use common::seeds::{rng, uniform, TAG_TRAIN};
use common::spec::{ExperimentSpec, FitnessKind, MazeKind};
use common::{Experiment, Genome};

/// Plays a fixed list of wheel commands, then `rest`; counts its steps.
struct Script {
    plan: Vec<[f32; 2]>,
    rest: [f32; 2],
    t: usize,
    calls: usize,
}

impl Script {
    fn new(plan: Vec<[f32; 2]>, rest: [f32; 2]) -> Self {
        Self {
            plan,
            rest,
            t: 0,
            calls: 0,
        }
    }
}

impl Controller for Script {
    fn reset(&mut self) {
        self.t = 0;
    }
    fn step(&mut self, _s: &[f32; N_SENSORS], w: &mut [f32; N_WHEELS]) {
        *w = self.plan.get(self.t).copied().unwrap_or(self.rest);
        self.t += 1;
        self.calls += 1;
    }
}

/// SPEC defaults without any noise.
fn quiet_spec() -> ExperimentSpec {
    let mut s = ExperimentSpec::default();
    s.robot.motor_noise = 0.0;
    s.robot.start_jitter = 0.0;
    s.robot.start_heading_jitter_deg = 0.0;
    s.sensors.noise = 0.0;
    s
}

fn maze_10_1(spec: &ExperimentSpec) -> PreparedEpoch {
    PreparedEpoch::new(
        spec,
        &EpochDesc {
            d: 10.0,
            d_prime: 1.0,
            seed: 5,
        },
        0,
    )
    .unwrap()
}

fn d2_u(p: (f64, f64), q: (f64, f64)) -> f64 {
    ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)) / 0.01
}

#[test]
fn straight_east_out_of_the_open_end_by_hand() {
    // d = 10, d' = 1: x* = (1.45, -0.2) m, z* = (1.45, 0.05) m, x_end = 2.1 m.
    // Wheels 0.9: 0.045 m per step from (0.05, 0.05); x(t) = 0.05 + 0.045 t
    // passes x_end at t = 46, so the robot freezes at x(45) = 2.075.
    let spec = quiet_spec();
    let e = maze_10_1(&spec);
    let mut c = Script::new(vec![], [0.9, 0.9]);
    let mut tr = Trajectory::default();
    let o = run_epoch(&spec, &e, &mut c, Some(&mut tr));
    assert_eq!(o.collided_at, Some(46));
    assert_eq!(c.calls, 46, "no controller step after the freeze");
    assert_eq!(o.reached_at, None);
    assert!(!o.stayed && !o.direct);
    let step = 0.9f32 as f64 * 0.05;
    let x = |t: u32| 0.05 + step * f64::from(t.min(45));
    let (mut min_t, mut min_z, mut sum) = (f64::INFINITY, f64::INFINITY, 0.0);
    for t in 1..=200 {
        let p = (x(t), 0.05);
        min_t = min_t.min(d2_u(p, (1.45, -0.2)));
        min_z = min_z.min(d2_u(p, (1.45, 0.05)));
        sum += d2_u(p, (1.45, -0.2));
    }
    // Hand values: nearest x is x(31) = 1.445: (0.005² + 0.25²) / 0.01.
    assert!((min_t - 6.2525).abs() < 1e-6);
    assert!((min_z - 0.0025).abs() < 1e-6);
    assert!((o.min_d2_target - min_t).abs() < 1e-9);
    assert!((o.min_d2_entry - min_z).abs() < 1e-9);
    assert!((o.mean_d2_target - sum / 200.0).abs() < 1e-9);
    // The three fitnesses of this outcome.
    assert_eq!(epoch_fitness(FitnessKind::FI, &o), o.min_d2_target);
    assert!((epoch_fitness(FitnessKind::FD, &o) - 1.0025 * 6.2525).abs() < 1e-5);
    assert!((epoch_fitness(FitnessKind::FMse, &o) - sum / 200.0).abs() < 1e-9);
    // The recorded trajectory: T + 1 poses, frozen ones repeated; sensors
    // and wheels for the 46 simulated steps only.
    assert_eq!(tr.poses.len(), 201);
    assert_eq!(tr.sensors.len(), 46);
    assert_eq!(tr.wheels.len(), 46);
    assert!(tr.poses[45..].iter().all(|p| *p == tr.poses[45]));
    assert!((tr.poses[45].x - 2.075).abs() < 1e-6);
}

/// East 40 steps at 0.035 m (to x = 1.45, branch 3's centre), a quarter
/// turn right in one step, south 11 steps at 0.0225 m (to y = -0.1975,
/// 2.5 mm short of x*), then stop.
fn to_target_plan() -> Vec<[f32; 2]> {
    let turn = (std::f64::consts::FRAC_PI_2 * 0.053 / (2.0 * 0.05)) as f32;
    let mut plan = vec![[0.7, 0.7]; 40];
    plan.push([turn, -turn]);
    plan.extend(std::iter::repeat_n([0.45, 0.45], 11));
    plan
}

#[test]
fn scripted_visit_of_the_target_by_hand() {
    let spec = quiet_spec();
    let e = maze_10_1(&spec);
    let mut c = Script::new(to_target_plan(), [0.0, 0.0]);
    let o = run_epoch(&spec, &e, &mut c, None);
    assert_eq!(o.collided_at, None);
    // In the region once y <= -0.125: 8 steps south (y = -0.13), i.e. at
    // step 49.
    assert_eq!(o.reached_at, Some(49));
    assert!(o.stayed && o.direct);
    // Closest at the end: 0.0025 m from x*, i.e. 0.000625 u².
    assert!(
        (o.min_d2_target - 0.000625).abs() < 1e-6,
        "{}",
        o.min_d2_target
    );
    assert!(o.min_d2_entry < 1e-9);
    // Mean by hand from the known positions.
    let mut sum = 0.0;
    for t in 1..=200u32 {
        let p = if t <= 41 {
            (0.05 + 0.035 * f64::from(t.min(40)), 0.05)
        } else {
            (1.45, 0.05 - 0.0225 * f64::from((t - 41).min(11)))
        };
        sum += d2_u(p, (1.45, -0.2));
    }
    assert!(
        (o.mean_d2_target - sum / 200.0).abs() < 1e-5,
        "{} vs {}",
        o.mean_d2_target,
        sum / 200.0
    );
    assert!((epoch_fitness(FitnessKind::FD, &o) - 0.000625).abs() < 1e-6);
    assert!((epoch_fitness(FitnessKind::FI, &o) - 0.000625).abs() < 1e-6);
}

#[test]
fn entering_another_branch_first_is_not_direct() {
    // Down branch 2 (centre x = 1.25) past w/2, back up, on to branch 3.
    let spec = quiet_spec();
    let e = maze_10_1(&spec);
    let turn = (std::f64::consts::FRAC_PI_2 * 0.053 / (2.0 * 0.05)) as f32;
    let mut plan = vec![[0.8, 0.8]; 30]; // 0.04 m steps: x = 1.25
    plan.push([turn, -turn]); // face south
    plan.extend(std::iter::repeat_n([0.5, 0.5], 5)); // y = -0.075 (entered)
    plan.extend(std::iter::repeat_n([-0.5, -0.5], 5)); // back to y = 0.05
    plan.push([-turn, turn]); // face east
    plan.extend(std::iter::repeat_n([0.8, 0.8], 5)); // x = 1.45
    plan.push([turn, -turn]);
    plan.extend(std::iter::repeat_n([0.5, 0.5], 10));
    let mut c = Script::new(plan, [0.0, 0.0]);
    let o = run_epoch(&spec, &e, &mut c, None);
    assert_eq!(o.collided_at, None);
    assert!(o.reached_at.is_some() && o.stayed);
    assert!(!o.direct);
}

#[test]
fn freeze_after_contact() {
    // Turn left a quarter turn, then drive north into the north wall: the
    // robot stops where it was before the contact step and stays there.
    let spec = quiet_spec();
    let e = maze_10_1(&spec);
    let turn = (std::f64::consts::FRAC_PI_2 * 0.053 / (2.0 * 0.05)) as f32;
    let mut c = Script::new(vec![[-turn, turn]], [0.2, 0.2]);
    let mut tr = Trajectory::default();
    let o = run_epoch(&spec, &e, &mut c, Some(&mut tr));
    // 0.01 m per step north from y = 0.05 (steps 2, 3 reach 0.06, 0.07):
    // step 4 (0.07 -> 0.08) would bring the disc within its radius of the
    // wall at y = 0.1, so it collides and the robot stays at y = 0.07.
    assert_eq!(o.collided_at, Some(4));
    assert_eq!(c.calls, 4);
    let frozen = tr.poses[3];
    assert!((frozen.y - 0.07).abs() < 1e-6, "{frozen:?}");
    assert!(tr.poses[3..].iter().all(|p| *p == frozen));
    // The frozen steps count at the frozen position.
    let d2f = d2_u((frozen.x, frozen.y), (1.45, -0.2));
    let mut sum = 0.0;
    for p in &tr.poses[1..] {
        sum += d2_u((p.x, p.y), (1.45, -0.2));
    }
    assert!((o.mean_d2_target - sum / 200.0).abs() < 1e-9);
    assert!(o.mean_d2_target > d2f * 0.98 && o.mean_d2_target < d2f * 1.02);
}

fn mlp_experiment(seed: u64) -> Experiment {
    let mut spec = ExperimentSpec {
        controller: ControllerSpec::Mlp(MlpSpec::default()),
        ..Default::default()
    };
    spec.epoch.epochs = 4;
    Experiment::new(spec, seed).unwrap()
}

fn random_dense(n: usize, seed: u64, scale: f64) -> Genome {
    let mut r = rng(seed, "genome-test", 0, 0);
    Genome::Dense((0..n).map(|_| uniform(&mut r, -scale, scale)).collect())
}

fn same_bits(a: &common::GenomeEval, b: &common::GenomeEval) -> bool {
    a.fitness.to_bits() == b.fitness.to_bits() && a.outcomes == b.outcomes
}

#[test]
fn same_seed_bitwise_equal_outcomes() {
    for exp in [
        mlp_experiment(3),
        Experiment::new(ExperimentSpec::default(), 3).unwrap(),
    ] {
        let n = exp.spec().controller.genome_len().unwrap();
        let eps = epochs(exp.spec(), 11, TAG_TRAIN, 0, 4);
        let genomes: Vec<Genome> = (0..4).map(|i| random_dense(n, i, 1.0)).collect();
        let a = evaluate_batch(&exp, &eps, &genomes).unwrap();
        let b = evaluate_batch(&exp, &eps, &genomes).unwrap();
        assert_eq!(a.len(), 4);
        assert!(a.iter().zip(&b).all(|(x, y)| same_bits(x, y)));
        // The fitness is the mean of the per-epoch fitnesses.
        for g in &a {
            assert_eq!(
                g.fitness,
                mean_fitness(exp.spec().fitness.kind, &g.outcomes)
            );
        }
        // Rebuilt from scratch (same seeds): still equal.
        let exp2 = Experiment::new(exp.spec().clone(), 3).unwrap();
        assert_eq!(exp2, exp);
        let eps2 = epochs(exp.spec(), 11, TAG_TRAIN, 0, 4);
        assert_eq!(eps2, eps);
        let c = evaluate_batch(&exp2, &eps2, &genomes).unwrap();
        assert!(a.iter().zip(&c).all(|(x, y)| same_bits(x, y)));
        // Different genomes do behave differently (the test is not vacuous).
        assert!(a.windows(2).any(|w| w[0].outcomes != w[1].outcomes));
    }
}

#[test]
fn batch_order_and_company_do_not_matter() {
    let exp = mlp_experiment(8);
    let eps = epochs(exp.spec(), 8, TAG_TRAIN, 2, 4);
    let genomes: Vec<Genome> = (0..6).map(|i| random_dense(46, 100 + i, 2.0)).collect();
    let full = evaluate_batch(&exp, &eps, &genomes).unwrap();
    // Reversed.
    let rev: Vec<Genome> = genomes.iter().rev().cloned().collect();
    let r = evaluate_batch(&exp, &eps, &rev).unwrap();
    for (i, e) in r.iter().enumerate() {
        assert!(same_bits(e, &full[5 - i]));
    }
    // Alone, and in other company.
    for i in 0..6 {
        let alone = evaluate_batch(&exp, &eps, &genomes[i..=i]).unwrap();
        assert!(same_bits(&alone[0], &full[i]));
    }
    let other = vec![
        random_dense(46, 999, 2.0),
        genomes[3].clone(),
        genomes[3].clone(),
    ];
    let o = evaluate_batch(&exp, &eps, &other).unwrap();
    assert!(same_bits(&o[1], &full[3]) && same_bits(&o[2], &full[3]));
}

#[test]
fn bad_genomes_and_epochs_are_refused_with_their_index() {
    let exp = mlp_experiment(1);
    let eps = epochs(exp.spec(), 1, TAG_TRAIN, 0, 2);
    let good = random_dense(46, 1, 1.0);
    let short = Genome::Dense(vec![0.0; 45]);
    let err = evaluate_batch(&exp, &eps, &[good.clone(), good.clone(), short]).unwrap_err();
    assert!(matches!(err, EvalError::Genome { index: 2, .. }), "{err}");
    assert!(err.to_string().contains("genome 2"), "{err}");
    let mut nan = vec![0.0; 46];
    nan[7] = f64::NAN;
    let err = evaluate_batch(&exp, &eps, &[Genome::Dense(nan)]).unwrap_err();
    assert!(matches!(err, EvalError::Genome { index: 0, .. }), "{err}");
    let mut bad = eps.clone();
    bad[1].d_prime = f64::INFINITY;
    let err = evaluate_batch(&exp, &bad, std::slice::from_ref(&good)).unwrap_err();
    assert!(
        err.to_string().contains("epoch 1") && err.to_string().contains("d_prime"),
        "{err}"
    );
    assert_eq!(
        evaluate_batch(&exp, &[], &[good]).unwrap_err(),
        EvalError::NoEpochs
    );
}

#[test]
fn epochs_are_drawn_per_generation_and_fixed_when_fixed() {
    let spec = ExperimentSpec::default();
    let a = epochs(&spec, 5, TAG_TRAIN, 0, 16);
    assert_eq!(a.len(), 16);
    assert_eq!(a, epochs(&spec, 5, TAG_TRAIN, 0, 16));
    assert_ne!(a, epochs(&spec, 5, TAG_TRAIN, 1, 16));
    assert_ne!(a, epochs(&spec, 5, "test", 0, 16));
    // A prefix is stable: epoch k depends only on k.
    assert_eq!(a[..4], epochs(&spec, 5, TAG_TRAIN, 0, 4)[..]);
    for e in &a {
        assert!((5.0..16.0).contains(&e.d));
        assert!((1.0 / 3.0..5.0 / 3.0).contains(&e.d_prime));
    }
    let distinct: std::collections::BTreeSet<u64> = a.iter().map(|e| e.seed).collect();
    assert_eq!(distinct.len(), 16);
    let mut fixed = spec.clone();
    fixed.maze.kind = MazeKind::Fixed;
    let f = epochs(&fixed, 5, TAG_TRAIN, 0, 16);
    assert!(f.iter().all(|e| e.d == 10.0 && e.d_prime == 1.0));
    // Same noise seeds as the stochastic draw.
    assert!(f.iter().zip(&a).all(|(x, y)| x.seed == y.seed));
    let p = PreparedEpoch::new(&fixed, &f[0], 0).unwrap();
    assert!(p.maze.east_closed);
}

#[test]
fn experiment_parts_are_validated() {
    let exp = Experiment::new(ExperimentSpec::default(), 4).unwrap();
    // Serde round trip goes through validation.
    let json = serde_json::to_string(&exp).unwrap();
    let back: Experiment = serde_json::from_str(&json).unwrap();
    assert_eq!(back, exp);
    // An MLP spec with the ESN's reservoir does not match.
    let mlp = ExperimentSpec {
        controller: ControllerSpec::Mlp(MlpSpec::default()),
        ..Default::default()
    };
    assert!(Experiment::from_parts(mlp.clone(), exp.context().clone()).is_err());
    // A bad spec is refused with its field.
    let mut bad = ExperimentSpec::default();
    bad.epoch.steps = 0;
    let e = Experiment::from_parts(bad, exp.context().clone()).unwrap_err();
    assert!(e.to_string().contains("epoch.steps"), "{e}");
    // The reservoir is drawn from the run seed.
    let other = Experiment::new(ExperimentSpec::default(), 5).unwrap();
    assert_ne!(other.context(), exp.context());
}

/// `genomes` evaluated serially and on a pool of `threads` threads.
fn serial_and_parallel(
    exp: &Experiment,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
    threads: usize,
) -> (
    Vec<common::GenomeEval>,
    Result<Vec<common::GenomeEval>, EvalError>,
) {
    let serial = common::eval::evaluate_prepared(exp, prepared, genomes).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let par = pool.install(|| common::eval::evaluate_prepared_parallel(exp, prepared, genomes));
    (serial, par)
}

#[test]
fn parallel_evaluation_gives_the_serial_results_and_the_batch_index_of_a_bad_genome() {
    let esn = Experiment::new(ExperimentSpec::default(), 3).unwrap();
    let neat_spec = ExperimentSpec {
        controller: ControllerSpec::Neat(Default::default()),
        ..Default::default()
    };
    let neat = Experiment::new(neat_spec, 3).unwrap();
    let n = esn.spec().controller.genome_len().unwrap();
    let dense = |k: usize| -> Vec<Genome> {
        (0..k)
            .map(|i| random_dense(n, 40 + i as u64, 1.0))
            .collect()
    };
    let networks = |k: usize| -> Vec<Genome> {
        (0..k)
            .map(|i| Genome::Neat(common::controller::neat::random_desc(6, 3, 70 + i as u64)))
            .collect()
    };
    let mlp = mlp_experiment(3);
    let mlp_genomes: Vec<Genome> = (0..7).map(|i| random_dense(46, 90 + i, 2.0)).collect();
    // ESN and MLP tasks are blocks of epochs (and of genomes with more
    // threads than epochs), NEAT's blocks of genomes.
    let cases: Vec<(&Experiment, Vec<Genome>, usize, usize)> = vec![
        (&esn, dense(9), 6, 3),
        (&esn, dense(9), 6, 2),
        (&esn, dense(5), 3, 8),
        (&mlp, mlp_genomes, 4, 3),
        (&neat, networks(9), 4, 3),
    ];
    for (exp, genomes, epochs_n, threads) in cases {
        let eps = epochs(exp.spec(), 5, TAG_TRAIN, 1, epochs_n);
        let prepared = PreparedEpoch::all(exp.spec(), &eps).unwrap();
        let (serial, par) = serial_and_parallel(exp, &prepared, &genomes, threads);
        let par = par.unwrap();
        assert_eq!(par.len(), serial.len());
        for (a, b) in par.iter().zip(&serial) {
            assert_eq!(a.outcomes.len(), epochs_n);
            assert!(
                same_bits(a, b),
                "{:?}: {a:?} against {b:?}",
                exp.spec().controller
            );
        }
        // Genomes act differently (the comparison is not vacuous).
        assert!(serial.windows(2).any(|w| w[0].outcomes != w[1].outcomes));
    }
    // Genome 7 has the wrong length: on three threads and two epochs the
    // tasks are genomes 0..5 and 5..9 on epoch 0 and on epoch 1, so it is
    // the third of its task.
    assert_eq!(common::eval::parallel_split(esn.spec(), 9, 2, 3), (5, 1));
    let mut genomes = dense(9);
    genomes[7] = Genome::Dense(vec![0.0; n + 1]);
    let eps = epochs(esn.spec(), 5, TAG_TRAIN, 1, 2);
    let prepared = PreparedEpoch::all(esn.spec(), &eps).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    match pool.install(|| common::eval::evaluate_prepared_parallel(&esn, &prepared, &genomes)) {
        Err(EvalError::Genome { index, .. }) => assert_eq!(index, 7),
        other => panic!("expected genome 7 refused, got {other:?}"),
    }
    // No epochs: refused as the serial evaluation refuses them.
    let none = pool.install(|| common::eval::evaluate_prepared_parallel(&esn, &[], &genomes[..2]));
    assert!(matches!(none, Err(EvalError::NoEpochs)), "{none:?}");
}

#[test]
fn parallel_split_shapes() {
    use common::eval::parallel_split;
    let esn = ExperimentSpec::default();
    let neat = ExperimentSpec {
        controller: ControllerSpec::Neat(Default::default()),
        ..Default::default()
    };
    // One thread: the whole job.
    assert_eq!(parallel_split(&esn, 19, 16, 1), (19, 16));
    assert_eq!(parallel_split(&neat, 500, 16, 1), (500, 16));
    // CMA-ES's generation on two threads: every genome, half the epochs.
    assert_eq!(parallel_split(&esn, 19, 16, 2), (19, 8));
    assert_eq!(parallel_split(&esn, 19, 16, 3), (19, 6));
    // More threads than epochs: blocks of genomes too.
    assert_eq!(parallel_split(&esn, 19, 16, 32), (10, 1));
    assert_eq!(parallel_split(&esn, 19, 1, 2), (10, 1));
    // NEAT: a few genomes per task, every epoch.
    assert_eq!(parallel_split(&neat, 500, 16, 2), (125, 16));
    // Every shape gives every thread a task where the job has enough (NEAT:
    // enough genomes), and at most two.
    for (spec, by_genome) in [(&esn, false), (&neat, true)] {
        for threads in 1..=40 {
            for (g, e) in [(1, 1), (3, 16), (19, 16), (200, 4), (500, 16)] {
                let (gb, eb) = parallel_split(spec, g, e, threads);
                assert!(gb >= 1 && eb >= 1 && gb <= g && eb <= e);
                let tasks = g.div_ceil(gb) * e.div_ceil(eb);
                let enough = if by_genome { g } else { g * e };
                let what = format!("{g}x{e} on {threads}: {tasks}");
                assert!(tasks >= threads.min(enough), "{what}");
                assert!(tasks <= 2 * threads, "{what}");
            }
        }
    }
}

#[test]
fn an_epoch_rebuilt_in_place_equals_a_new_one_and_a_bad_one_is_refused_unchanged() {
    for kind in [MazeKind::Stochastic, MazeKind::Fixed] {
        let mut spec = ExperimentSpec::default();
        spec.maze.kind = kind;
        let a = epochs(&spec, 4, TAG_TRAIN, 0, 3);
        let b = epochs(&spec, 4, TAG_TRAIN, 1, 3);
        let mut held = PreparedEpoch::all(&spec, &a).unwrap();
        for (i, (p, d)) in held.iter_mut().zip(&b).enumerate() {
            p.rebuild(&spec, d, i).unwrap();
            assert_eq!(*p, PreparedEpoch::new(&spec, d, i).unwrap(), "{kind:?}");
        }
        // A whole set in another's memory, longer or shorter than it.
        let c = epochs(&spec, 4, TAG_TRAIN, 2, 5);
        let grown = PreparedEpoch::all_in(&spec, &c, held.clone()).unwrap();
        assert_eq!(grown, PreparedEpoch::all(&spec, &c).unwrap());
        let shrunk = PreparedEpoch::all_in(&spec, &a[..2], grown).unwrap();
        assert_eq!(shrunk, PreparedEpoch::all(&spec, &a[..2]).unwrap());
        let before = held[0].clone();
        let mut bad = b[2];
        bad.d_prime = -1.0;
        let err = held[0].rebuild(&spec, &bad, 5).unwrap_err();
        assert_eq!(Some(err), PreparedEpoch::new(&spec, &bad, 5).err());
        assert_eq!(held[0], before, "left as it was");
    }
}

#[test]
fn the_early_hook_runs_at_most_once_never_on_the_callers_thread_and_changes_nothing() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let exp = Experiment::new(ExperimentSpec::default(), 3).unwrap();
    let n = exp.spec().controller.genome_len().unwrap();
    let genomes: Vec<Genome> = (0..6).map(|i| random_dense(n, 60 + i, 1.0)).collect();
    // Whether another thread or the caller's runs out first varies (about
    // one call in four or five on two threads): over 80 calls it did.
    let mut fired_elsewhere = 0;
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut fired = 0;
        for generation in 0..40 {
            let eps = epochs(exp.spec(), 5, TAG_TRAIN, generation, 16);
            let prepared = PreparedEpoch::all(exp.spec(), &eps).unwrap();
            let serial = common::eval::evaluate_prepared(&exp, &prepared, &genomes).unwrap();
            let calls = AtomicUsize::new(0);
            let on = Mutex::new(Vec::new());
            let (caller, par) = pool.install(|| {
                let hook = || {
                    calls.fetch_add(1, Ordering::SeqCst);
                    on.lock().unwrap().push(rayon::current_thread_index());
                };
                let par =
                    common::eval::evaluate_prepared_parallel_then(&exp, &prepared, &genomes, &hook);
                (rayon::current_thread_index(), par.unwrap())
            });
            let calls = calls.load(Ordering::SeqCst);
            assert!(calls <= 1, "{calls} calls");
            assert!(on.lock().unwrap().iter().all(|t| *t != caller));
            assert!(par.iter().zip(&serial).all(|(a, b)| same_bits(a, b)));
            fired += calls;
        }
        if threads == 1 {
            assert_eq!(fired, 0, "a single thread is the caller's");
        } else {
            fired_elsewhere += fired;
        }
    }
    assert!(fired_elsewhere > 0, "the hook never ran");
}
