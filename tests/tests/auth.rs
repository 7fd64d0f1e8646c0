//! Token authentication and the version handshake, against real workers.

use std::path::Path;
use std::time::Duration;

use integration::{job, small_experiment, WorkerProc};
use master::eval::{EvalError, Evaluator, Farm, FarmConfig};
use proto::wire::evaluator_client::EvaluatorClient;
use proto::wire::HelloRequest;
use tonic::Code;

fn worker_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_it-worker"))
}

fn hello(v: u32) -> HelloRequest {
    HelloRequest {
        protocol_version: v,
        fingerprint: proto::FINGERPRINT.to_string(),
        client: "test".into(),
    }
}

async fn call_hello(
    addr: &str,
    token: Option<&str>,
    v: u32,
) -> Result<proto::wire::HelloReply, tonic::Status> {
    let mut client = EvaluatorClient::connect(format!("http://{addr}"))
        .await
        .expect("connect");
    let mut req = tonic::Request::new(hello(v));
    if let Some(t) = token {
        req.metadata_mut().insert(
            "authorization",
            format!("Bearer {t}").parse().expect("ascii"),
        );
    }
    client.hello(req).await.map(|r| r.into_inner())
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

#[test]
fn no_token_or_a_wrong_one_is_unauthenticated_and_the_right_one_works() {
    let dir = std::env::temp_dir().join(format!("it-auth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let token_file = dir.join("token");
    std::fs::write(&token_file, "s3cret-token\n").expect("token file");
    let w = WorkerProc::start(
        worker_bin(),
        &[
            "--threads",
            "1",
            "--token-file",
            token_file.to_str().expect("utf-8"),
        ],
    );
    let rt = rt();
    let addr = w.name();

    let none = rt
        .block_on(call_hello(&addr, None, proto::PROTOCOL_VERSION))
        .expect_err("no token");
    assert_eq!(none.code(), Code::Unauthenticated, "{none:?}");
    let wrong = rt
        .block_on(call_hello(
            &addr,
            Some("s3cret-tokem"),
            proto::PROTOCOL_VERSION,
        ))
        .expect_err("wrong token");
    assert_eq!(wrong.code(), Code::Unauthenticated, "{wrong:?}");
    let ok = rt
        .block_on(call_hello(
            &addr,
            Some("s3cret-token"),
            proto::PROTOCOL_VERSION,
        ))
        .expect("right token");
    assert_eq!(ok.protocol_version, proto::PROTOCOL_VERSION);

    // The farm with the token evaluates; without it, it never gets in.
    let exp = small_experiment(40, 2, 3);
    // The served farm waits generously (a loaded machine's handshake is not a
    // refusal); the refused one gives up quickly.
    let config = |token: Option<&str>| FarmConfig {
        workers: vec![addr.clone()],
        worker_wait: if token.is_some() {
            Duration::from_secs(30)
        } else {
            Duration::from_millis(800)
        },
        token: token.map(str::to_string),
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(200),
        ..FarmConfig::default()
    };
    let mut farm = Farm::connect(config(Some("s3cret-token"))).expect("farm");
    assert_eq!(
        farm.evaluate(&job(&exp, 0, 3))
            .expect("authorised farm")
            .len(),
        3
    );
    let mut intruder = Farm::connect(config(None)).expect("farm");
    let err = intruder
        .evaluate(&job(&exp, 0, 3))
        .expect_err("unauthorised farm");
    assert!(matches!(err, EvalError::NoWorkers { .. }), "{err}");
    assert!(err.to_string().contains("Unauthenticated"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mismatched_protocol_version_is_refused_naming_both() {
    let w = WorkerProc::start(worker_bin(), &["--threads", "1", "--protocol-version", "2"]);
    let rt = rt();
    let status = rt
        .block_on(call_hello(&w.name(), None, proto::PROTOCOL_VERSION))
        .expect_err("refused");
    assert_eq!(status.code(), Code::FailedPrecondition);
    assert!(
        status.message().contains("v1") && status.message().contains("v2"),
        "{}",
        status.message()
    );

    let exp = small_experiment(40, 2, 3);
    let mut farm = Farm::connect(FarmConfig {
        workers: vec![w.name()],
        worker_wait: Duration::from_millis(800),
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(200),
        ..FarmConfig::default()
    })
    .expect("farm");
    let err = farm
        .evaluate(&job(&exp, 0, 2))
        .expect_err("no compatible worker");
    let text = err.to_string();
    assert!(
        text.contains("master speaks v1") && text.contains("worker speaks v2"),
        "{text}"
    );
}

#[test]
fn a_mismatched_fingerprint_is_refused_naming_both() {
    let w = WorkerProc::start(
        worker_bin(),
        &["--threads", "1", "--fingerprint", "sim-0000000000000000"],
    );
    let status = rt()
        .block_on(call_hello(&w.name(), None, proto::PROTOCOL_VERSION))
        .expect_err("refused");
    assert_eq!(status.code(), Code::FailedPrecondition);
    assert!(
        status.message().contains(proto::FINGERPRINT)
            && status.message().contains("sim-0000000000000000"),
        "{}",
        status.message()
    );
}

#[test]
fn a_non_loopback_listen_address_needs_auth_or_insecure() {
    let out = std::process::Command::new(worker_bin())
        .args(["--listen", "0.0.0.0:0"])
        .output()
        .expect("run the worker");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--token-file") && err.contains("--insecure"),
        "{err}"
    );
}

#[test]
fn a_listen_address_in_use_is_an_error_naming_it() {
    let w = WorkerProc::start(worker_bin(), &["--threads", "1"]);
    let addr = w.name();
    let out = std::process::Command::new(worker_bin())
        .args(["--threads", "1", "--listen", &addr])
        .output()
        .expect("run the worker");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("cannot listen on {addr} (--listen)")),
        "{err}"
    );
}

#[test]
fn sigterm_turns_health_not_serving_and_exits_cleanly() {
    let mut w = WorkerProc::start(worker_bin(), &["--threads", "1"]);
    let rt = rt();
    let addr = w.name();
    let status = rt.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
            .expect("uri")
            .connect()
            .await
            .expect("connect");
        let mut h = tonic_health::pb::health_client::HealthClient::new(channel);
        h.check(tonic_health::pb::HealthCheckRequest {
            service: proto::SERVICE_NAME.into(),
        })
        .await
        .expect("health")
        .into_inner()
        .status
    });
    assert_eq!(
        status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    w.signal("TERM");
    let exit = w.wait();
    assert!(exit.success(), "{exit:?}");
}
