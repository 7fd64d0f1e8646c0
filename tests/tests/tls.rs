//! TLS against real worker processes, with certificates made at test time
//! (rcgen, on ring like the rustls in tonic): mutual TLS admits a master
//! holding a client certificate of the right CA and gives the in-process
//! results bit for bit (through the farm and through `master run`); it
//! refuses, with a message naming the cause, a master without a client
//! certificate, one whose certificate comes from another CA, and one that
//! does not trust the worker's CA. Server-only TLS with a token: the token
//! is still required.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use integration::{first_difference, job, small_experiment, WorkerProc};
use master::eval::{EvalError, Evaluator, Farm, FarmConfig, LocalPool};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

const WORKER: &str = env!("CARGO_BIN_EXE_it-worker");
const MASTER: &str = env!("CARGO_BIN_EXE_it-master");

/// A certificate and its key, as PEM files.
#[derive(Debug, Clone)]
struct Pem {
    cert: PathBuf,
    key: PathBuf,
}

impl Pem {
    fn cert(&self) -> &str {
        self.cert.to_str().expect("utf-8 path")
    }
    fn key(&self) -> &str {
        self.key.to_str().expect("utf-8 path")
    }
}

/// A CA that signs server and client certificates into `dir`.
struct Ca {
    issuer: Issuer<'static, KeyPair>,
    pem: Pem,
    dir: PathBuf,
}

impl Ca {
    fn new(dir: &Path, name: &str) -> Ca {
        let mut params = CertificateParams::new(Vec::<String>::new()).expect("CA params");
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params
            .distinguished_name
            .push(DnType::CommonName, format!("{name} test CA"));
        params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        let key = KeyPair::generate().expect("CA key");
        let cert = params.self_signed(&key).expect("self-signed CA");
        let pem = write(dir, name, &cert.pem(), &key.serialize_pem());
        Ca {
            issuer: Issuer::new(params, key),
            pem,
            dir: dir.to_path_buf(),
        }
    }

    fn ca(&self) -> &str {
        self.pem.cert()
    }

    /// A leaf certificate for `names` (DNS names or IP addresses).
    fn leaf(&self, file: &str, names: &[&str], usage: ExtendedKeyUsagePurpose) -> Pem {
        let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
        let mut params = CertificateParams::new(names).expect("leaf params");
        params
            .distinguished_name
            .push(DnType::CommonName, file.to_string());
        params.use_authority_key_identifier_extension = true;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![usage];
        let key = KeyPair::generate().expect("leaf key");
        let cert = params.signed_by(&key, &self.issuer).expect("signed leaf");
        write(&self.dir, file, &cert.pem(), &key.serialize_pem())
    }

    fn server(&self, file: &str) -> Pem {
        self.leaf(
            file,
            &["localhost", "127.0.0.1"],
            ExtendedKeyUsagePurpose::ServerAuth,
        )
    }

    fn client(&self, file: &str) -> Pem {
        self.leaf(file, &["master.test"], ExtendedKeyUsagePurpose::ClientAuth)
    }
}

fn write(dir: &Path, name: &str, cert: &str, key: &str) -> Pem {
    let pem = Pem {
        cert: dir.join(format!("{name}.pem")),
        key: dir.join(format!("{name}.key")),
    };
    std::fs::write(&pem.cert, cert).expect("write cert");
    std::fs::write(&pem.key, key).expect("write key");
    pem
}

/// How long a master that must be refused waits before it gives up.
const REFUSED_WAIT: Duration = Duration::from_millis(1500);

/// How long a master that must be served waits for its worker: generous, so
/// that a loaded machine's slow TLS handshake is not taken for a refusal (a
/// served master never waits this long).
const SERVED_WAIT: Duration = Duration::from_secs(30);

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("it-tls-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// Fails fast: a refused master gives up after about a second.
fn config(workers: Vec<String>) -> FarmConfig {
    FarmConfig {
        workers,
        worker_wait: REFUSED_WAIT,
        connect_timeout: Duration::from_secs(2),
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(200),
        ..FarmConfig::default()
    }
}

/// What a refused farm says; panics if it was not refused.
fn refused(config: FarmConfig) -> String {
    let exp = small_experiment(40, 2, 5);
    let mut farm = Farm::connect(config).expect("farm");
    let err = farm
        .evaluate(&job(&exp, 0, 3))
        .expect_err("the worker must refuse this master");
    assert!(matches!(err, EvalError::NoWorkers { .. }), "{err}");
    err.to_string()
}

/// Mutual TLS: the worker requires a client certificate signed by `ca`.
fn mtls_worker(ca: &Ca, server: &Pem) -> WorkerProc {
    WorkerProc::start(
        Path::new(WORKER),
        &[
            "--threads",
            "1",
            "--tls-cert",
            server.cert(),
            "--tls-key",
            server.key(),
            "--client-ca",
            ca.ca(),
        ],
    )
}

#[test]
fn mutual_tls_admits_the_right_client_and_gives_the_in_process_results() {
    let dir = scratch("mtls-ok");
    let ca = Ca::new(&dir, "ca");
    let server = ca.server("worker");
    let client = ca.client("master");
    let w = mtls_worker(&ca, &server);
    let port = w.addr.port();

    let exp = small_experiment(60, 4, 21);
    let jobs: Vec<_> = (0..2).map(|g| job(&exp, g, 10)).collect();
    let mut pool = LocalPool::new(Some(2)).expect("local pool");
    // By IP address (the certificate's IP SAN) and by name (its DNS SAN,
    // resolved by the system resolver).
    for name in [format!("127.0.0.1:{port}"), format!("localhost:{port}")] {
        let mut farm = Farm::connect(FarmConfig {
            tls_ca: Some(ca.pem.cert.clone()),
            tls_cert: Some(client.cert.clone()),
            tls_key: Some(client.key.clone()),
            worker_wait: SERVED_WAIT,
            ..config(vec![name.clone()])
        })
        .expect("farm");
        for j in &jobs {
            let got = farm
                .evaluate(j)
                .unwrap_or_else(|e| panic!("{name} over mutual TLS: {e}"));
            let want = pool.evaluate(j).expect("in-process");
            assert_eq!(first_difference(&got, &want), None, "{name}");
        }
        let served: u64 = farm.stats().iter().map(|s| s.evaluations).sum();
        assert_eq!(served, 20, "{:?}", farm.stats());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mutual_tls_refuses_a_master_without_a_client_certificate() {
    let dir = scratch("mtls-nocert");
    let ca = Ca::new(&dir, "ca");
    let server = ca.server("worker");
    let w = mtls_worker(&ca, &server);
    let err = refused(FarmConfig {
        tls_ca: Some(ca.pem.cert.clone()),
        ..config(vec![w.name()])
    });
    eprintln!("no client certificate: {err}");
    assert!(
        err.contains("requires a client certificate") && err.contains("--tls-cert"),
        "the refusal should say a client certificate is required: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mutual_tls_refuses_a_client_certificate_from_another_ca() {
    let dir = scratch("mtls-otherca");
    let ca = Ca::new(&dir, "ca");
    let other = Ca::new(&dir, "other");
    let server = ca.server("worker");
    let stranger = other.client("stranger");
    let w = mtls_worker(&ca, &server);
    let err = refused(FarmConfig {
        tls_ca: Some(ca.pem.cert.clone()),
        tls_cert: Some(stranger.cert.clone()),
        tls_key: Some(stranger.key.clone()),
        ..config(vec![w.name()])
    });
    eprintln!("client certificate of another CA: {err}");
    assert!(
        err.contains("rejected this master's client certificate") && err.contains("--client-ca"),
        "the refusal should say the client certificate was rejected: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_master_that_does_not_trust_the_workers_ca_refuses_it() {
    let dir = scratch("mtls-untrusted");
    let ca = Ca::new(&dir, "ca");
    let other = Ca::new(&dir, "other");
    let server = ca.server("worker");
    let client = ca.client("master");
    let w = mtls_worker(&ca, &server);
    let err = refused(FarmConfig {
        tls_ca: Some(other.pem.cert.clone()),
        tls_cert: Some(client.cert.clone()),
        tls_key: Some(client.key.clone()),
        ..config(vec![w.name()])
    });
    eprintln!("untrusted server CA: {err}");
    assert!(
        err.contains("UnknownIssuer") || err.to_lowercase().contains("unknown issuer"),
        "the refusal should say the worker's certificate has an unknown issuer: {err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn server_only_tls_with_a_token_needs_both() {
    let dir = scratch("tls-token");
    let ca = Ca::new(&dir, "ca");
    let server = ca.server("worker");
    let token = dir.join("token");
    std::fs::write(&token, "tls-and-token\n").expect("token file");
    let w = WorkerProc::start(
        Path::new(WORKER),
        &[
            "--threads",
            "1",
            "--tls-cert",
            server.cert(),
            "--tls-key",
            server.key(),
            "--token-file",
            token.to_str().expect("utf-8"),
        ],
    );
    let exp = small_experiment(60, 4, 22);
    let j = job(&exp, 0, 6);
    let want = LocalPool::new(Some(1))
        .expect("pool")
        .evaluate(&j)
        .expect("in-process");
    let tls = |token: Option<&str>| FarmConfig {
        tls_ca: Some(ca.pem.cert.clone()),
        token: token.map(str::to_string),
        ..config(vec![w.name()])
    };
    let mut farm = Farm::connect(FarmConfig {
        worker_wait: SERVED_WAIT,
        ..tls(Some("tls-and-token"))
    })
    .expect("farm");
    let got = farm.evaluate(&j).expect("TLS and the token");
    assert_eq!(first_difference(&got, &want), None);

    let err = refused(tls(None));
    eprintln!("TLS without the token: {err}");
    assert!(err.contains("Unauthenticated"), "{err}");
    let err = refused(tls(Some("tls-and-tokem")));
    assert!(err.contains("invalid token"), "{err}");
    // Plaintext to a TLS worker, even with the token, gets nowhere.
    let err = refused(FarmConfig {
        token: Some("tls-and-token".into()),
        ..config(vec![w.name()])
    });
    eprintln!("plaintext to a TLS worker: {err}");
    assert!(err.contains("--tls-ca"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn master_run_over_mutual_tls_writes_the_in_process_files() {
    let dir = scratch("master");
    let ca = Ca::new(&dir, "ca");
    let server = ca.server("worker");
    let client = ca.client("master");
    let w = mtls_worker(&ca, &server);
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let run = |out: &Path, tls: bool| {
        let mut c = Command::new(MASTER);
        c.args(["run", "--config", cfg.to_str().expect("utf-8")])
            .args(["--out", out.to_str().expect("utf-8")])
            .env("RUST_LOG", "error");
        if tls {
            c.args(["--workers", &format!("localhost:{}", w.addr.port())])
                .args(["--worker-wait", "10", "--tls-ca", ca.ca()])
                .args(["--tls-cert", client.cert(), "--tls-key", client.key()]);
        }
        let o = c.output().expect("run master");
        assert!(
            o.status.success(),
            "master run (tls: {tls}) failed:\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    run(&dir.join("local"), false);
    let stdout = run(&dir.join("tls"), true);
    assert!(
        stdout.contains(&format!("localhost:{}", w.addr.port())),
        "per-worker counters printed:\n{stdout}"
    );
    for f in ["generations.csv", "monitor.csv", "champion.json"] {
        let read = |d: &str| {
            std::fs::read(dir.join(d).join("tiny/run-0").join(f))
                .unwrap_or_else(|e| panic!("{d}/{f}: {e}"))
        };
        assert!(read("local") == read("tls"), "{f} differs over mutual TLS");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

const TINY: &str = r#"
name = "tiny"
description = "a tiny ESN experiment for the TLS test"

[experiment.epoch]
steps = 60
epochs = 4

[experiment.fitness]
kind = "f_i"
vickrey = true

[experiment.controller]
kind = "esn"
n = 20

[optimizer]
kind = "cma"
sigma0 = 0.05

[run]
budget = 300
seed = 3
monitor_every = 100
test_epochs = 8
final_test_epochs = 8
checkpoint_every = 5
"#;
