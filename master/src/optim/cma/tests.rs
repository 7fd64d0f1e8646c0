use super::*;
use crate::optim::vickrey::{positional, Vickrey};
use common::Genome;

fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

fn dense(c: &Candidate) -> &[f64] {
    match &c.genome {
        Genome::Dense(x) => x,
        Genome::Neat(_) => panic!("CMA-ES must hand out dense genomes"),
    }
}

fn score(cands: &[Candidate], mut f: impl FnMut(&[f64]) -> f64) -> Vec<Scored> {
    let raw: Vec<_> = cands.iter().map(|c| (c.id, f(dense(c)))).collect();
    positional(&raw).unwrap()
}

fn generation(es: &mut CmaEs) -> Vec<Candidate> {
    let c = es.ask().unwrap();
    es.tell(&score(&c, sphere)).unwrap();
    c
}

#[test]
fn ask_hands_out_lambda_dense_candidates_with_consecutive_ids() {
    let mut es = CmaOptions::new(vec![0.0; 5], 0.3)
        .first_candidate_id(100)
        .build()
        .unwrap();
    let c = es.ask().unwrap();
    assert_eq!(c.len(), default_population_size(5));
    for (k, cand) in c.iter().enumerate() {
        assert_eq!(cand.id, CandidateId(100 + k as u64));
        assert_eq!(dense(cand).len(), 5);
    }
    assert_eq!(
        es.ask().unwrap_err(),
        OptimError::AskPending { pending: c.len() }
    );
    es.tell(&score(&c, sphere)).unwrap();
    assert_eq!(es.ask().unwrap()[0].id, CandidateId(100 + c.len() as u64));
}

#[test]
fn bad_tell_is_refused_and_changes_nothing() {
    let mut es = CmaOptions::new(vec![0.5; 4], 0.5).seed(3).build().unwrap();
    assert_eq!(es.tell(&[]).unwrap_err(), OptimError::NoPendingAsk);
    generation(&mut es);
    let c = es.ask().unwrap();
    let good = score(&c, sphere);
    let before = serde_json::to_string(&es).unwrap();

    let err = es.tell(&good[1..]).unwrap_err();
    assert_eq!(
        err,
        OptimError::WrongCount {
            got: good.len() - 1,
            expected: good.len()
        }
    );
    let mut unknown = good.clone();
    unknown[2].id = CandidateId(9999);
    assert_eq!(
        es.tell(&unknown).unwrap_err(),
        OptimError::UnknownCandidate(CandidateId(9999))
    );
    let mut old = good.clone();
    old[0].id = CandidateId(0); // an id of the previous generation
    assert_eq!(
        es.tell(&old).unwrap_err(),
        OptimError::UnknownCandidate(CandidateId(0))
    );
    let mut dup = good.clone();
    dup[3].id = dup[1].id;
    assert_eq!(
        es.tell(&dup).unwrap_err(),
        OptimError::DuplicateCandidate(dup[1].id)
    );
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut nf = good.clone();
        nf[1].fitness = bad;
        match es.tell(&nf).unwrap_err() {
            OptimError::NonFiniteFitness { id, .. } => assert_eq!(id, good[1].id),
            e => panic!("unexpected {e}"),
        }
    }
    assert_eq!(serde_json::to_string(&es).unwrap(), before);
    // The good tell still goes through afterwards, in any order.
    let mut shuffled = good.clone();
    shuffled.reverse();
    es.tell(&shuffled).unwrap();
    assert_eq!(es.generation(), 2);
}

fn genomes(c: &[Candidate]) -> Vec<Vec<f64>> {
    c.iter().map(|c| dense(c).to_vec()).collect()
}

#[test]
fn save_and_load_mid_run_continues_identically() {
    for mode in [CovarianceMode::Full, CovarianceMode::Separable] {
        let mut a = CmaOptions::new(vec![0.3; 12], 0.5)
            .seed(11)
            .covariance(mode)
            .build()
            .unwrap();
        for _ in 0..17 {
            generation(&mut a);
        }
        // Saved between generations.
        let mut b: CmaEs = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        for _ in 0..5 {
            assert_eq!(genomes(&generation(&mut a)), genomes(&generation(&mut b)));
        }
        // Saved between ask and tell.
        let ca = a.ask().unwrap();
        let mut c: CmaEs = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        a.tell(&score(&ca, sphere)).unwrap();
        c.tell(&score(&ca, sphere)).unwrap();
        for _ in 0..30 {
            assert_eq!(genomes(&generation(&mut a)), genomes(&generation(&mut c)));
        }
        assert_eq!(a.mean(), c.mean());
        assert_eq!(a.sigma(), c.sigma());
    }
}

#[test]
fn same_seed_same_run_other_seed_other_run() {
    let run = |seed| {
        let mut es = CmaOptions::new(vec![0.0; 6], 0.5)
            .seed(seed)
            .build()
            .unwrap();
        (0..10)
            .map(|_| genomes(&generation(&mut es)))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(1), run(1));
    assert_ne!(run(1), run(2));
}

#[test]
fn ranking_uses_tie_break_among_equal_fitness() {
    // All candidates tied: the ranking (hence the new mean) must follow the
    // keys, not the positions.
    let mut a = CmaOptions::new(vec![0.0; 3], 1.0).seed(5).build().unwrap();
    let mut b = a.clone();
    let ca = a.ask().unwrap();
    let cb = b.ask().unwrap();
    let lambda = ca.len() as u64;
    let sa: Vec<Scored> = ca
        .iter()
        .enumerate()
        .map(|(k, c)| Scored {
            id: c.id,
            fitness: 1.0,
            tie_break: k as u64,
        })
        .collect();
    let sb: Vec<Scored> = cb
        .iter()
        .enumerate()
        .map(|(k, c)| Scored {
            id: c.id,
            fitness: 1.0,
            tie_break: lambda - 1 - k as u64,
        })
        .collect();
    a.tell(&sa).unwrap();
    b.tell(&sb).unwrap();
    assert_ne!(a.mean(), b.mean());
    // The top-weighted candidate pulls the mean towards itself.
    let d = |m: &[f64], x: &[f64]| -> f64 { m.iter().zip(x).map(|(a, b)| (a - b).powi(2)).sum() };
    let first = dense(&ca[0]);
    let last = dense(&ca[ca.len() - 1]);
    assert!(d(a.mean(), first) < d(b.mean(), first));
    assert!(d(b.mean(), last) < d(a.mean(), last));
}

/// Under Vickrey the candidates that beat `F*` are the ones tied at the
/// threshold. Here every candidate of every generation beats it, so every
/// generation is entirely tied and ranked at random: nothing may stop the
/// run, and σ does what it does under random selection (an unbiased walk of
/// `ln σ`), with no flat-fitness inflation (pycma's old rule multiplied σ by
/// `exp(0.2 + c_σ/d_σ)` per flat generation: `ln σ` +88 over 200).
#[test]
fn flat_fitness_neither_inflates_sigma_nor_stops() {
    let mut log_ratio_sum = 0.0;
    let seeds = 10;
    for seed in 0..seeds {
        let mut es = CmaOptions::new(vec![0.0; 10], 1.0)
            .seed(seed)
            .build()
            .unwrap();
        let mut v = Vickrey::new(seed);
        for g in 0..200 {
            let c = es.ask().unwrap();
            let raw: Vec<_> = c
                .iter()
                .map(|c| (c.id, -10.0 * g as f64 + 1e-9 * sphere(dense(c))))
                .collect();
            let told = v.transform(&raw).unwrap();
            if g > 0 {
                assert!(told.iter().all(|s| s.fitness == told[0].fitness));
            }
            es.tell(&told).unwrap();
            assert_eq!(es.stop(), None, "a stop fired at {}", es.generation());
        }
        log_ratio_sum += es.sigma().ln();
    }
    let mean = log_ratio_sum / seeds as f64;
    assert!(mean.abs() < 1.5, "mean ln(sigma/sigma0) = {mean}");
}

/// Ties affect the ranking and nothing else: a generation told entirely
/// tied with keys `π` leaves the same distribution as one told distinct
/// values in the order `π`.
#[test]
fn ties_act_only_through_the_ranking() {
    let mut a = CmaOptions::new(vec![0.2; 8], 0.7).seed(21).build().unwrap();
    for _ in 0..5 {
        generation(&mut a);
    }
    let mut b = a.clone();
    for g in 0..10u64 {
        let ca = a.ask().unwrap();
        let cb = b.ask().unwrap();
        assert_eq!(genomes(&ca), genomes(&cb));
        let lambda = ca.len() as u64;
        let key = |k: usize| (k as u64 * 7 + g) % lambda; // a permutation (λ = 10)
        let tied: Vec<Scored> = ca
            .iter()
            .enumerate()
            .map(|(k, c)| Scored {
                id: c.id,
                fitness: 3.0,
                tie_break: key(k),
            })
            .collect();
        let distinct: Vec<Scored> = cb
            .iter()
            .enumerate()
            .map(|(k, c)| Scored {
                id: c.id,
                fitness: key(k) as f64,
                tie_break: 0,
            })
            .collect();
        a.tell(&tied).unwrap();
        b.tell(&distinct).unwrap();
        assert_eq!(a.mean(), b.mean());
        assert_eq!(a.sigma(), b.sigma());
    }
}

#[test]
fn separable_mode_converges_on_sphere() {
    let mut es = CmaOptions::new(vec![1.0; 30], 0.5)
        .seed(2)
        .covariance(CovarianceMode::Separable)
        .build()
        .unwrap();
    for _ in 0..2000 {
        generation(&mut es);
        if es.best().unwrap().0 < 1e-10 {
            break;
        }
    }
    assert!(
        es.best().unwrap().0 < 1e-10,
        "best {}",
        es.best().unwrap().0
    );
    assert_eq!(es.eigendecompositions(), 0);
}

#[test]
fn eigendecomposition_is_lazy_at_pycma_rate() {
    // n = 100: pycma's gap 1/(c1+cmu)/n/10 is about 1.2 generations.
    let mut es = CmaOptions::new(vec![0.5; 100], 0.5)
        .seed(1)
        .eigen_gap_factor(1.0)
        .build()
        .unwrap();
    let gap = es.params().pycma_eigen_gap();
    assert!(gap > 1.0 && gap < 3.0, "gap {gap}");
    for _ in 0..100 {
        generation(&mut es);
    }
    let d = es.eigendecompositions();
    let expected = 100.0 / gap.ceil();
    assert!(
        (d as f64 - expected).abs() <= 1.0,
        "{d} decompositions, expected {expected}"
    );
    let mut slow = CmaOptions::new(vec![0.5; 100], 0.5)
        .seed(1)
        .build()
        .unwrap();
    assert_eq!(slow.options().eigen_gap_factor, 20.0);
    for _ in 0..100 {
        generation(&mut slow);
    }
    let slow_d = slow.eigendecompositions();
    assert!(
        slow_d >= 1 && slow_d <= (100.0 / (20.0 * gap)) as u64 + 1,
        "{slow_d}"
    );
}

#[test]
fn stops_by_name() {
    let mut es = CmaOptions::new(vec![1.0; 4], 0.5)
        .seed(1)
        .max_evaluations(50)
        .build()
        .unwrap();
    while es.stop().is_none() {
        generation(&mut es);
    }
    assert_eq!(es.stop(), Some(StopReason::MaxEvals));
    assert!(es.evaluations() >= 50 && es.evaluations() < 50 + 8);

    let mut es = CmaOptions::new(vec![1.0; 4], 0.5)
        .seed(1)
        .target_fitness(1e-6)
        .build()
        .unwrap();
    while es.stop().is_none() {
        generation(&mut es);
    }
    assert_eq!(es.stop(), Some(StopReason::TargetFitness));
    assert!(es.best().unwrap().0 <= 1e-6);

    // Left alone on the sphere, CMA-ES ends on tolfun or tolx.
    let mut es = CmaOptions::new(vec![1.0; 4], 0.5).seed(1).build().unwrap();
    while es.stop().is_none() {
        generation(&mut es);
    }
    assert!(
        matches!(es.stop(), Some(StopReason::TolFun) | Some(StopReason::TolX)),
        "{:?}",
        es.stop()
    );

    // A constant function: tolfun fires once the history is flat (told
    // values only; this is not a flat-fitness rule on σ).
    let mut es = CmaOptions::new(vec![1.0; 4], 0.5)
        .seed(1)
        .tol_stagnation(0)
        .build()
        .unwrap();
    while es.stop().is_none() {
        let c = es.ask().unwrap();
        es.tell(&score(&c, |_| 1.0)).unwrap();
    }
    assert_eq!(es.stop(), Some(StopReason::TolFun));
    assert_eq!(es.generation(), 10 + (30 * 4 / 8) as u64);

    // An ill-conditioned quadratic with tolx off and a tiny tolfun ends on
    // the condition number once it exceeds a low limit.
    let mut es = CmaOptions::new(vec![1.0; 4], 0.5)
        .seed(1)
        .tol_condition_cov(1e4)
        .build()
        .unwrap();
    while es.stop().is_none() {
        let c = es.ask().unwrap();
        es.tell(&score(&c, |x| {
            x[0] * x[0] + 1e6 * x[1] * x[1] + x[2] * x[2] + x[3] * x[3]
        }))
        .unwrap();
    }
    assert_eq!(es.stop(), Some(StopReason::ConditionCov));
    assert!(es.condition_number() > 1e4);
}

/// Pure noise: neither the best nor the median improves, so pycma's
/// `tolstagnation` rule fires once its sparse history is long enough
/// (more than 100 entries, one per fifth generation).
#[test]
fn stagnation_fires_on_noise() {
    use rand::Rng;
    let mut es = CmaOptions::new(vec![0.0; 4], 0.5)
        .seed(6)
        .tol_fun(0.0)
        .tol_x(0.0)
        .tol_fac_up_x(0.0)
        .tol_condition_cov(0.0)
        .tol_stagnation(20)
        .build()
        .unwrap();
    let mut noise = ChaCha8Rng::seed_from_u64(77);
    while es.stop().is_none() && es.generation() < 5_000 {
        let c = es.ask().unwrap();
        es.tell(&score(&c, |_| noise.random::<f64>())).unwrap();
    }
    assert_eq!(es.stop(), Some(StopReason::Stagnation));
    assert!(es.generation() > 500, "fired at {}", es.generation());
}

#[test]
fn tolx_fires_when_all_steps_are_tiny() {
    let mut es = CmaOptions::new(vec![1.0; 3], 0.5)
        .seed(4)
        .tol_fun(0.0)
        .tol_x(1e-6)
        .build()
        .unwrap();
    while es.stop().is_none() {
        generation(&mut es);
    }
    assert_eq!(es.stop(), Some(StopReason::TolX));
    assert!(es.coordinate_stds().iter().all(|s| *s < 1e-6));
}

#[test]
fn ipop_restarts_double_population_and_keep_ids_unique() {
    let base = CmaOptions::new(vec![3.0; 5], 2.0)
        .seed(1)
        .max_evaluations(30_000);
    let mut r = RestartOptions::ipop(base)
        .x0_box(-5.0, 5.0)
        .build()
        .unwrap();
    let mut seen = std::collections::HashSet::new();
    let rastrigin = |x: &[f64]| -> f64 {
        10.0 * x.len() as f64
            + x.iter()
                .map(|v| v * v - 10.0 * (2.0 * std::f64::consts::PI * v).cos())
                .sum::<f64>()
    };
    while r.stop().is_none() {
        let c = r.ask().unwrap();
        for cand in &c {
            assert!(seen.insert(cand.id), "id {:?} handed out twice", cand.id);
        }
        r.tell(&score(&c, rastrigin)).unwrap();
    }
    assert!(r.restarts() >= 1);
    let lambdas: Vec<usize> = r.history().iter().map(|h| h.population_size).collect();
    for w in lambdas.windows(2) {
        assert_eq!(w[1], 2 * w[0], "{lambdas:?}");
    }
    assert_eq!(seen.len() as u64, r.evaluations());
    // And the driver round-trips through serde.
    let back: Restarts = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(back.evaluations(), r.evaluations());
}

#[test]
fn restart_driver_save_load_continues_identically() {
    for strategy in [RestartStrategy::Ipop, RestartStrategy::Bipop] {
        let base = CmaOptions::new(vec![2.0; 4], 1.0)
            .seed(9)
            .max_evaluations(6_000);
        let mut opts = RestartOptions::ipop(base).x0_box(-3.0, 3.0);
        opts.strategy = strategy;
        let mut a = opts.build().unwrap();
        // Rastrigin-like: enough local minima to force restarts.
        let f = |x: &[f64]| -> f64 {
            x.iter()
                .map(|v| v * v + 3.0 * (1.0 - (2.0 * std::f64::consts::PI * v).cos()))
                .sum()
        };
        for _ in 0..150 {
            let c = a.ask().unwrap();
            a.tell(&score(&c, f)).unwrap();
        }
        let mut b: Restarts = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        while a.stop().is_none() {
            let ca = a.ask().unwrap();
            let cb = b.ask().unwrap();
            assert_eq!(genomes(&ca), genomes(&cb));
            a.tell(&score(&ca, f)).unwrap();
            b.tell(&score(&cb, f)).unwrap();
        }
        assert_eq!(b.stop(), a.stop());
        assert!(a.restarts() >= 1, "{strategy:?} never restarted");
    }
}
