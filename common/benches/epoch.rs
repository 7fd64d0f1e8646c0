//! Criterion benches: one epoch (`T = 200` steps of sensors, controller and
//! kinematics) per controller, and one controller step alone.
//!
//! `cargo bench -p common --bench epoch`
//!
//! The epoch benches use *stationary* genomes (readout / output weights 0,
//! so the wheels stay at 0 and the robot never collides): every epoch then
//! simulates all 200 steps, and the controller still does all its work
//! (the ESN reservoir and NEAT's hidden nodes run on the real sensor
//! readings). The oracle's epoch is the reference for a moving robot.
//! Batches: ESN genomes sharing the lanes, NEAT networks four and two at a time.
//! `prepare`: building a job's epochs (mazes, wall grids, noise tables).
//! `neat_build`: compiling a NEAT genome into its network and lane form.

use std::hint::black_box;

use common::controller::esn::EsnSpec;
use common::controller::mlp::MlpSpec;
use common::controller::neat::{random_desc, NeatController, NeatSpec};
use common::controller::{build, Controller, ControllerSpec};
use common::epoch::{epochs, run_epoch, PreparedEpoch};
use common::noise::EpochNoise;
use common::oracle::Oracle;
use common::{Experiment, ExperimentSpec, Genome};
use criterion::{criterion_group, criterion_main, Criterion};

const SEED: u64 = 2009;

fn setup(controller: ControllerSpec) -> (Experiment, PreparedEpoch) {
    let spec = ExperimentSpec {
        controller,
        ..ExperimentSpec::default()
    };
    let exp = Experiment::new(spec, SEED).expect("the bench spec is valid");
    let desc = epochs(exp.spec(), SEED, "bench", 0, 1)[0];
    let epoch = PreparedEpoch::new(exp.spec(), &desc, 0).expect("a drawn epoch is valid");
    (exp, epoch)
}

fn stationary(spec: &ControllerSpec) -> Genome {
    match spec.genome_len() {
        Some(n) => Genome::Dense(vec![0.0; n]),
        None => still_neat(7),
    }
}

/// A random NEAT network of 50 hidden nodes whose output links weigh 0:
/// the outputs stay at sig(0) = 0.5, so the wheels stay at 0.
fn still_neat(seed: u64) -> Genome {
    let mut d = random_desc(50, 5, seed);
    for l in &mut d.links {
        if l.to == 9 || l.to == 10 {
            l.weight = 0.0;
        }
    }
    Genome::Neat(d)
}

/// The experiment of `controller` (every other setting the default) and
/// its `K` epochs.
fn experiment(controller: ControllerSpec) -> (Experiment, Vec<PreparedEpoch>) {
    let spec = ExperimentSpec {
        controller,
        ..ExperimentSpec::default()
    };
    let exp = Experiment::new(spec, SEED).expect("the bench spec is valid");
    let spec = exp.spec();
    let k = spec.epoch.epochs as usize;
    let prepared = PreparedEpoch::all(spec, &epochs(spec, SEED, "bench", 0, k))
        .expect("drawn epochs are valid");
    (exp, prepared)
}

fn bench_epochs(c: &mut Criterion) {
    let esn = |n: usize| {
        ControllerSpec::Esn(EsnSpec {
            n,
            ..EsnSpec::default()
        })
    };
    let cases = [
        ("mlp", ControllerSpec::Mlp(MlpSpec::default())),
        ("esn50", esn(50)),
        ("esn100", esn(100)),
        ("esn200", esn(200)),
        ("neat50", ControllerSpec::Neat(NeatSpec::default())),
    ];
    let mut group = c.benchmark_group("epoch_T200");
    for (name, controller) in cases {
        let (exp, epoch) = setup(controller);
        let spec = exp.spec();
        let mut ctl = build(
            &spec.controller,
            exp.context(),
            &stationary(&spec.controller),
        )
        .expect("the bench genome is valid");
        let out = run_epoch(spec, &epoch, ctl.as_mut(), None);
        assert_eq!(
            out.collided_at, None,
            "{name}: the stationary robot must not collide"
        );
        group.bench_function(name, |b| {
            b.iter(|| black_box(run_epoch(spec, &epoch, ctl.as_mut(), None)))
        });
    }
    let (exp, epoch) = setup(ControllerSpec::Mlp(MlpSpec::default()));
    let mut oracle = Oracle::new(exp.spec());
    group.bench_function("oracle_moving", |b| {
        b.iter(|| black_box(run_epoch(exp.spec(), &epoch, &mut oracle, None)))
    });
    group.finish();
}

fn bench_controller_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("controller_step");
    let sensors = [0.1f32, 0.7, 0.0, 0.3, 0.9, 0.2, 0.0, 0.5];
    let esn100 = ControllerSpec::Esn(EsnSpec::default());
    let mlp = ControllerSpec::Mlp(MlpSpec::default());
    let neat = ControllerSpec::Neat(NeatSpec::default());
    for (name, spec, genome) in [
        ("mlp", mlp, Genome::Dense(vec![0.1; 46])),
        ("esn100", esn100, Genome::Dense(vec![0.01; 200])),
        ("neat50", neat, Genome::Neat(random_desc(50, 5, 7))),
    ] {
        let (exp, _) = setup(spec);
        let mut ctl: Box<dyn Controller + Send> =
            build(&exp.spec().controller, exp.context(), &genome).expect("valid genome");
        let mut wheels = [0.0f32; 2];
        group.bench_function(name, |b| {
            b.iter(|| {
                ctl.step(black_box(&sensors), &mut wheels);
                black_box(wheels)
            })
        });
    }
    group.finish();
}

/// One evaluation (`K = 16` epochs of `T = 200` steps) of a stationary genome
/// through the lockstep lanes (the production path of `evaluate_batch`);
/// throughput in robot-steps, so criterion's `elem/s` inverted is ns per
/// step. Each controller with the kernels of every instruction set the CPU
/// has: the best (no suffix, what a run uses), then `_avx2` and
/// `_baseline` below it, measured in the same sitting.
fn bench_lockstep(c: &mut Criterion) {
    use common::lockstep::{build_lanes, evaluate_lockstep, Isa, LaneContext};
    let mut group = c.benchmark_group("lockstep_eval_16x200");
    let cases = [
        ("esn100", ControllerSpec::Esn(EsnSpec::default())),
        ("mlp", ControllerSpec::Mlp(MlpSpec::default())),
        ("neat50", ControllerSpec::Neat(NeatSpec::default())),
    ];
    let isas: Vec<(&str, Isa)> = Isa::available()
        .into_iter()
        .rev()
        .enumerate()
        .map(|(i, isa)| match (i, isa) {
            (0, _) => ("", isa),
            (_, Isa::Avx2) => ("_avx2", isa),
            _ => ("_baseline", isa),
        })
        .collect();
    for ((name, controller), (suffix, isa)) in cases
        .into_iter()
        .flat_map(|c| isas.iter().map(move |i| (c.clone(), *i)))
    {
        let name = format!("{name}{suffix}");
        let (exp, prepared) = experiment(controller);
        let spec = exp.spec();
        let k = spec.epoch.epochs as usize;
        let lane_ctx = LaneContext::new(&spec.controller, exp.context()).expect("valid context");
        let genome = stationary(&spec.controller);
        let mut ctl = build_lanes(&spec.controller, exp.context(), &lane_ctx, &genome, isa)
            .expect("the bench genome is valid");
        let out = evaluate_lockstep(spec, &prepared, ctl.as_mut());
        assert!(
            out.outcomes.iter().all(|o| o.collided_at.is_none()),
            "{name}: the stationary robots must not collide"
        );
        group.throughput(criterion::Throughput::Elements(
            (k as u64) * u64::from(spec.epoch.steps),
        ));
        group.bench_function(&name, |b| {
            b.iter(|| black_box(evaluate_lockstep(spec, &prepared, ctl.as_mut())))
        });
    }
    group.finish();
}

/// One step of each lane controller alone over [`LANES`] epochs (no
/// sensing, no kinematics): the controller's share of a lockstep step.
fn bench_lane_controller_step(c: &mut Criterion) {
    use common::lockstep::{build_lanes, Isa, LaneContext, LANES};
    let mut group = c.benchmark_group("lane_controller_step");
    let cases = [
        (
            "esn100",
            ControllerSpec::Esn(EsnSpec::default()),
            Genome::Dense(vec![0.01; 200]),
        ),
        (
            "mlp",
            ControllerSpec::Mlp(MlpSpec::default()),
            Genome::Dense(vec![0.1; 46]),
        ),
        (
            "neat50",
            ControllerSpec::Neat(NeatSpec::default()),
            Genome::Neat(random_desc(50, 5, 7)),
        ),
    ];
    let sensors: [[f32; LANES]; 8] =
        std::array::from_fn(|k| std::array::from_fn(|l| ((k * 7 + l * 3) % 11) as f32 / 11.0));
    for (name, controller, genome) in cases {
        let (exp, _) = setup(controller);
        let lane_ctx =
            LaneContext::new(&exp.spec().controller, exp.context()).expect("valid context");
        let mut ctl = build_lanes(
            &exp.spec().controller,
            exp.context(),
            &lane_ctx,
            &genome,
            Isa::detect(),
        )
        .expect("valid genome");
        let live = [true; LANES];
        let mut wheels = [[0.0f32; LANES]; 2];
        group.throughput(criterion::Throughput::Elements(LANES as u64));
        group.bench_function(name, |b| {
            b.iter(|| {
                ctl.step(black_box(&sensors), &live, &mut wheels);
                black_box(wheels[0][0])
            })
        });
    }
    group.finish();
}

/// Each genome through its own lockstep lanes, one group at a time: the
/// batch paths' baseline.
fn lockstep_per_genome(exp: &Experiment, prepared: &[PreparedEpoch], genomes: &[Genome]) {
    use common::lockstep::{build_lanes, evaluate_lockstep, Isa};
    let spec = exp.spec();
    for g in genomes {
        let mut ctl = build_lanes(
            &spec.controller,
            exp.context(),
            exp.lane_context(),
            g,
            Isa::detect(),
        )
        .expect("valid genome");
        black_box(evaluate_lockstep(spec, prepared, ctl.as_mut()));
    }
}

/// A batch of moving ESN genomes (random readouts: robots that freeze at
/// different steps), through the pooled lanes of `evaluate_prepared` and
/// through one lockstep group per genome; throughput in robot-steps
/// actually simulated.
fn bench_esn_batch(c: &mut Criterion) {
    use common::eval::{evaluate_controller, evaluate_prepared};
    let (exp, prepared) = experiment(ControllerSpec::default());
    let spec = exp.spec();
    let genomes: Vec<Genome> = (0..12)
        .map(|i| {
            Genome::Dense(
                (0..200)
                    .map(|j| 0.3 * (((i * 37 + j * 11) % 23) as f64 / 11.0 - 1.0))
                    .collect(),
            )
        })
        .collect();
    let steps: u64 = genomes
        .iter()
        .map(|g| {
            let mut ctl = build(&spec.controller, exp.context(), g).expect("valid genome");
            evaluate_controller(spec, &prepared, ctl.as_mut())
                .outcomes
                .iter()
                .map(|o| u64::from(o.collided_at.unwrap_or(spec.epoch.steps)))
                .sum::<u64>()
        })
        .sum();
    let mut group = c.benchmark_group("esn_batch_12_moving");
    group.throughput(criterion::Throughput::Elements(steps));
    group.bench_function("pooled_lanes", |b| {
        b.iter(|| black_box(evaluate_prepared(&exp, &prepared, &genomes).expect("valid batch")))
    });
    group.bench_function("lockstep_per_genome", |b| {
        b.iter(|| lockstep_per_genome(&exp, &prepared, &genomes))
    });
    group.finish();
}

/// A batch of 16 still NEAT genomes (50 hidden nodes, output links 0, as
/// `master bench`'s `neat50`): four and two networks at a time through
/// `evaluate_neat_batch_with` (on this CPU's best instruction set, and on
/// AVX2 where the CPU has AVX-512), against one lockstep group per genome;
/// throughput in robot-steps.
fn bench_neat_batch(c: &mut Criterion) {
    use common::lockstep::{evaluate_neat_batch_with, Isa};
    let (exp, prepared) = experiment(ControllerSpec::Neat(NeatSpec::default()));
    let spec = exp.spec();
    let k = prepared.len();
    let genomes: Vec<Genome> = (0..16).map(still_neat).collect();
    let mut group = c.benchmark_group("neat_batch_16_still");
    group.throughput(criterion::Throughput::Elements(
        (genomes.len() * k) as u64 * u64::from(spec.epoch.steps),
    ));
    let best = Isa::detect();
    let mut isas = vec![("", best)];
    if best == Isa::Avx512 {
        isas.push(("_avx2", Isa::Avx2));
    }
    for (suffix, isa) in isas {
        for (name, at_once) in [("four", 4), ("two", 2)] {
            let id = format!("{name}_networks_at_a_time{suffix}");
            group.bench_function(id, |b| {
                b.iter(|| {
                    let (ctx, lane_ctx) = (exp.context(), exp.lane_context());
                    black_box(
                        evaluate_neat_batch_with(
                            spec, ctx, lane_ctx, &prepared, &genomes, isa, at_once,
                        )
                        .expect("a NEAT experiment")
                        .expect("valid batch"),
                    )
                })
            });
        }
    }
    group.bench_function("lockstep_per_genome", |b| {
        b.iter(|| lockstep_per_genome(&exp, &prepared, &genomes))
    });
    group.finish();
}

/// Preparing a job's `K = 16` epochs (what every batch does once before it
/// simulates anything), and its parts for one epoch: the maze with its wall
/// grid, and the noise table.
fn bench_prepare(c: &mut Criterion) {
    let spec = ExperimentSpec::default();
    let k = spec.epoch.epochs as usize;
    let descs = epochs(&spec, SEED, "bench-prepare", 0, k);
    let mut group = c.benchmark_group("prepare");
    group.bench_function("epochs_16", |b| {
        b.iter(|| black_box(PreparedEpoch::all(&spec, &descs).expect("drawn epochs are valid")))
    });
    group.bench_function("maze_and_grid", |b| {
        b.iter(|| black_box(PreparedEpoch::maze(&spec, &descs[0])))
    });
    group.bench_function("noise_table", |b| {
        b.iter(|| black_box(EpochNoise::new(&spec, descs[0].seed)))
    });
    group.finish();
}

/// Compiling a NEAT genome into its network (validation, the depth-first
/// search and the update order) and into its lane form: done once per
/// genome per evaluation, before any step.
fn bench_neat_build(c: &mut Criterion) {
    use common::lockstep::{Isa, NeatLanes};
    let spec = NeatSpec::default();
    let desc = random_desc(50, 5, 7);
    let mut group = c.benchmark_group("neat_build");
    group.bench_function("neat50", |b| {
        b.iter(|| black_box(NeatController::new(&spec, black_box(&desc)).expect("valid genome")))
    });
    group.bench_function("neat50_lanes", |b| {
        let controller = NeatController::new(&spec, &desc).expect("valid genome");
        b.iter(|| black_box(NeatLanes::new(black_box(&controller), Isa::detect())))
    });
    group.finish();
}

/// criterion draws its plots with plotters, which needs a font registered
/// at run time once `common`'s `draw` feature is on (it turns on plotters'
/// `ab_glyph`, as in `cargo bench --workspace`); without one the first plot
/// panics with `FontUnavailable`.
fn config() -> Criterion {
    #[cfg(feature = "draw")]
    common::draw::ensure_font().expect("the embedded font");
    Criterion::default()
}

criterion_group!(
    name = benches;
    config = config();
    targets =
    bench_neat_build,
    bench_prepare,
    bench_neat_batch,
    bench_esn_batch,
    bench_epochs,
    bench_controller_step,
    bench_lockstep,
    bench_lane_controller_step
);
criterion_main!(benches);
