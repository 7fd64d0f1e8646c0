//! A property test against a live worker process: at least 10,000 random
//! and mutated `Evaluate` requests. The worker must never crash; every
//! request it rejects must be rejected with INVALID_ARGUMENT and a message;
//! every request it accepts must be answered with one result per genome;
//! and it must still serve a valid request afterwards.
//!
//! All requests carry the right protocol version and fingerprint and carry
//! their experiment (a request naming an unknown experiment by hash alone
//! gets the documented FAILED_PRECONDITION "unknown experiment" fallback,
//! which is not a rejection of bad input).

use std::path::Path;

use integration::{genomes, small_experiment, WorkerProc};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use proto::convert::{encode_request, ExperimentHash};
use proto::wire;
use proto::wire::evaluator_client::EvaluatorClient;
use tonic::Code;

fn worker_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_it-worker"))
}

#[derive(Debug, Clone)]
enum Mutation {
    DenseValue(usize, usize, f64),
    DenseLen(usize, usize),
    KindNone(usize),
    Neat(usize, Vec<(u32, i32)>, Vec<(u32, u32, f64, bool)>),
    NoGenomes,
    NoEpochs,
    EpochField(usize, bool, f64),
    ExtraEpochs(usize),
    NextEpochField(usize, bool, f64),
    ExtraNextEpochs(usize),
    HashByte(usize, u8),
    HashLen(usize),
    SpecByte(usize, u8),
    SpecTruncate(usize),
    ReservoirRow(usize, u32),
    ReservoirCol(usize, u32),
    ReservoirValue(usize, f64),
    ReservoirN(u32),
    ReservoirDropEntry(usize),
    WIn(usize, f64),
    WInLen(usize),
    DropReservoir,
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(1e300),
        Just(-1e-300),
        -10.0..10.0f64,
        any::<f64>(),
    ]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0..3usize, 0..60usize, any_f64()).prop_map(|(g, i, v)| Mutation::DenseValue(g, i, v)),
        (0..3usize, 0..100usize).prop_map(|(g, n)| Mutation::DenseLen(g, n)),
        (0..3usize).prop_map(Mutation::KindNone),
        (
            0..3usize,
            prop::collection::vec((0..20u32, -1..6i32), 0..16),
            prop::collection::vec((0..24u32, 0..24u32, any_f64(), any::<bool>()), 0..24)
        )
            .prop_map(|(g, n, l)| Mutation::Neat(g, n, l)),
        Just(Mutation::NoGenomes),
        Just(Mutation::NoEpochs),
        (0..2usize, any::<bool>(), any_f64()).prop_map(|(e, w, v)| Mutation::EpochField(e, w, v)),
        (1..1100usize).prop_map(Mutation::ExtraEpochs),
        (0..2usize, any::<bool>(), any_f64())
            .prop_map(|(e, w, v)| Mutation::NextEpochField(e, w, v)),
        (1..1100usize).prop_map(Mutation::ExtraNextEpochs),
        (0..32usize, 1..=255u8).prop_map(|(i, x)| Mutation::HashByte(i, x)),
        (0..40usize).prop_map(Mutation::HashLen),
        (0..4000usize, any::<u8>()).prop_map(|(i, b)| Mutation::SpecByte(i, b)),
        (0..4000usize).prop_map(Mutation::SpecTruncate),
        (0..200usize, any::<u32>()).prop_map(|(i, v)| Mutation::ReservoirRow(i, v)),
        (0..200usize, 0..40u32).prop_map(|(i, v)| Mutation::ReservoirCol(i, v)),
        (0..200usize, any_f64()).prop_map(|(i, v)| Mutation::ReservoirValue(i, v)),
        (0..64u32).prop_map(Mutation::ReservoirN),
        (0..200usize).prop_map(Mutation::ReservoirDropEntry),
        (0..200usize, any_f64()).prop_map(|(i, v)| Mutation::WIn(i, v)),
        (0..300usize).prop_map(Mutation::WInLen),
        Just(Mutation::DropReservoir),
    ]
}

fn dense(req: &mut wire::EvaluateRequest, g: usize) -> Option<&mut Vec<f64>> {
    let n = req.genomes.len();
    if n == 0 {
        return None;
    }
    match req.genomes[g % n].kind.as_mut() {
        Some(wire::genome::Kind::Dense(d)) => Some(&mut d.values),
        _ => None,
    }
}

fn apply(req: &mut wire::EvaluateRequest, m: &Mutation) {
    match m {
        Mutation::DenseValue(g, i, v) => {
            if let Some(d) = dense(req, *g) {
                if !d.is_empty() {
                    let k = i % d.len();
                    d[k] = *v;
                }
            }
        }
        Mutation::DenseLen(g, n) => {
            if let Some(d) = dense(req, *g) {
                d.resize(*n, 0.5);
            }
        }
        Mutation::KindNone(g) => {
            let n = req.genomes.len();
            if n > 0 {
                req.genomes[g % n].kind = None;
            }
        }
        Mutation::Neat(g, nodes, links) => {
            let n = req.genomes.len();
            if n > 0 {
                req.genomes[g % n].kind = Some(wire::genome::Kind::Neat(wire::NeatGenome {
                    nodes: nodes
                        .iter()
                        .map(|&(id, kind)| wire::NeatNode { id, kind })
                        .collect(),
                    links: links
                        .iter()
                        .map(|&(from, to, weight, enabled)| wire::NeatLink {
                            from,
                            to,
                            weight,
                            enabled,
                        })
                        .collect(),
                }));
            }
        }
        Mutation::NoGenomes => req.genomes.clear(),
        Mutation::NoEpochs => req.epochs.clear(),
        Mutation::EpochField(e, which, v) => {
            let n = req.epochs.len();
            if n > 0 {
                let ep = &mut req.epochs[e % n];
                if *which {
                    ep.d = *v
                } else {
                    ep.d_prime = *v
                }
            }
        }
        Mutation::ExtraEpochs(k) => {
            if let Some(first) = req.epochs.first().cloned() {
                req.epochs.extend(std::iter::repeat_n(first, *k));
            }
        }
        Mutation::NextEpochField(e, which, v) => {
            let n = req.next_epochs.len();
            if n > 0 {
                let ep = &mut req.next_epochs[e % n];
                if *which {
                    ep.d = *v
                } else {
                    ep.d_prime = *v
                }
            }
        }
        Mutation::ExtraNextEpochs(k) => {
            if let Some(first) = req.next_epochs.first().cloned() {
                req.next_epochs.extend(std::iter::repeat_n(first, *k));
            }
        }
        Mutation::HashByte(i, x) => {
            let n = req.experiment_hash.len();
            if n > 0 {
                req.experiment_hash[i % n] ^= x;
            }
        }
        Mutation::HashLen(n) => req.experiment_hash.resize(*n, 7),
        Mutation::DropReservoir => {
            if let Some(e) = req.experiment.as_mut() {
                e.reservoir = None;
            }
        }
        other => {
            let Some(e) = req.experiment.as_mut() else {
                return;
            };
            match other {
                Mutation::SpecByte(i, b) => {
                    let n = e.spec_json.len();
                    if n > 0 {
                        e.spec_json[i % n] = *b;
                    }
                }
                Mutation::SpecTruncate(n) => {
                    let n = (*n).min(e.spec_json.len());
                    e.spec_json.truncate(n);
                }
                _ => {
                    let Some(r) = e.reservoir.as_mut() else {
                        return;
                    };
                    let len = r.w_row.len().max(1);
                    match other {
                        Mutation::ReservoirRow(i, v) if !r.w_row.is_empty() => {
                            r.w_row[i % len] = *v
                        }
                        Mutation::ReservoirCol(i, v) if !r.w_col.is_empty() => {
                            r.w_col[i % len] = *v
                        }
                        Mutation::ReservoirValue(i, v) if !r.w_value.is_empty() => {
                            r.w_value[i % len] = *v
                        }
                        Mutation::ReservoirN(n) => r.n = *n,
                        Mutation::ReservoirDropEntry(i) if !r.w_row.is_empty() => {
                            r.w_row.remove(i % len);
                        }
                        Mutation::WIn(i, v) if !r.w_in.is_empty() => {
                            let k = i % r.w_in.len();
                            r.w_in[k] = *v;
                        }
                        Mutation::WInLen(n) => r.w_in.resize(*n, 0.1),
                        _ => {}
                    }
                }
            }
        }
    }
}

/// Entirely random requests (with the right version and fingerprint and a
/// carried experiment).
fn random_request() -> impl Strategy<Value = wire::EvaluateRequest> {
    (
        prop::collection::vec(any::<u8>(), 0..40),
        prop::collection::vec(any::<u8>(), 0..200),
        prop::collection::vec((any_f64(), any_f64(), any::<u64>()), 0..4),
        prop::collection::vec(prop::collection::vec(any_f64(), 0..50), 0..4),
    )
        .prop_map(|(hash, spec, epochs, dense)| wire::EvaluateRequest {
            protocol_version: proto::PROTOCOL_VERSION,
            fingerprint: proto::FINGERPRINT.to_string(),
            experiment_hash: hash,
            experiment: Some(wire::Experiment {
                spec_json: spec,
                reservoir: None,
            }),
            epochs: epochs
                .into_iter()
                .map(|(d, d_prime, seed)| wire::Epoch { d, d_prime, seed })
                .collect(),
            genomes: dense
                .into_iter()
                .map(|values| wire::Genome {
                    kind: Some(wire::genome::Kind::Dense(wire::DenseGenome { values })),
                })
                .collect(),
            generation: 0,
            batch_id: 0,
            next_epochs: Vec::new(),
        })
}

#[test]
fn ten_thousand_random_and_mutated_requests_are_answered_or_invalid_argument() {
    let exp = small_experiment(10, 1, 5);
    let hash = ExperimentHash::of(&exp);
    let epochs = common::epoch::epochs(exp.spec(), 9, "train", 0, 2);
    let mut valid = encode_request(&exp, hash, true, &epochs, &genomes(&exp, 3, 1), 0, 0);
    // As the farm sends them: with the next generation's epochs as a hint.
    valid.next_epochs = common::epoch::epochs(exp.spec(), 9, "train", 1, 2)
        .iter()
        .map(Into::into)
        .collect();

    let w = WorkerProc::start(worker_bin(), &["--threads", "1"]);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let mut client = rt
        .block_on(EvaluatorClient::connect(format!("http://{}", w.name())))
        .expect("connect");

    let strategy = prop_oneof![
        3 => prop::collection::vec(mutation(), 1..4).prop_map(move |ms| {
            let mut r = valid.clone();
            for m in &ms {
                apply(&mut r, m);
            }
            r
        }),
        1 => random_request(),
    ];
    let mut runner = TestRunner::new(Config {
        cases: 10_000,
        failure_persistence: None,
        ..Config::default()
    });
    let accepted = std::cell::Cell::new(0u32);
    let rejected = std::cell::Cell::new(0u32);
    let result = runner.run(&strategy, |req| {
        let n = req.genomes.len();
        let mut client = client.clone();
        match rt.block_on(client.evaluate(req)) {
            Ok(reply) => {
                accepted.set(accepted.get() + 1);
                prop_assert_eq!(reply.into_inner().results.len(), n);
            }
            Err(status) => {
                rejected.set(rejected.get() + 1);
                if status.code() != Code::InvalidArgument || status.message().is_empty() {
                    return Err(TestCaseError::fail(format!(
                        "rejected with {:?}: {}",
                        status.code(),
                        status.message()
                    )));
                }
            }
        }
        Ok(())
    });
    result.expect("every request answered or rejected as INVALID_ARGUMENT");
    let (accepted, rejected) = (accepted.get(), rejected.get());
    assert!(accepted + rejected >= 10_000);
    assert!(
        rejected > 5_000,
        "too few rejections ({rejected}): the mutations are not biting"
    );

    // Still alive and still right.
    let epochs = common::epoch::epochs(exp.spec(), 9, "train", 1, 2);
    let req = encode_request(&exp, hash, true, &epochs, &genomes(&exp, 2, 2), 0, 0);
    let reply = rt
        .block_on(client.evaluate(req))
        .expect("a valid request after the storm");
    let got = proto::convert::decode_reply(reply.into_inner(), 2, 2).expect("a well-formed reply");
    let want = common::evaluate_batch(&exp, &epochs, &genomes(&exp, 2, 2)).expect("in-process");
    assert_eq!(integration::first_difference(&got, &want), None);
}
