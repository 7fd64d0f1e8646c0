//! Workers given by name, resolved by the system resolver: `localhost:PORT`
//! works like an address; and a name whose addresses change during a run
//! (re-resolved every `--resolve-every`) hands the run over to a worker that
//! appeared under it later. For the second, the real `master run` runs in a
//! private mount namespace (`unshare --mount`) whose `/etc/hosts` is a file
//! of the test: editing it changes what the name resolves to for that
//! master only. SKIPPED, visibly, where `unshare --mount` is not allowed.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use integration::{first_difference, job, small_experiment, WorkerProc};
use master::eval::{Evaluator, Farm, FarmConfig, LocalPool};

const MASTER: &str = env!("CARGO_BIN_EXE_it-master");
const WORKER: &str = env!("CARGO_BIN_EXE_it-worker");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("it-names-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

#[test]
fn localhost_port_resolves_and_serves() {
    let w = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let name = format!("localhost:{}", w.addr.port());
    let exp = small_experiment(60, 4, 31);
    let j = job(&exp, 0, 8);
    let want = LocalPool::new(Some(1))
        .expect("pool")
        .evaluate(&j)
        .expect("in-process");
    let mut farm = Farm::connect(FarmConfig {
        workers: vec![name.clone()],
        worker_wait: Duration::from_secs(10),
        ..FarmConfig::default()
    })
    .expect("farm");
    let got = farm.evaluate(&j).expect("evaluation by name");
    assert_eq!(first_difference(&got, &want), None);
    let stats = farm.stats();
    let served = stats
        .iter()
        .find(|s| s.worker.starts_with(&name) && s.evaluations == 8);
    assert!(
        served.is_some_and(|s| s.worker.contains(&format!("127.0.0.1:{}", w.addr.port()))),
        "the worker is shown by name and address: {stats:?}"
    );
}

const CONFIG: &str = r#"
name = "names"
description = "a short ESN experiment for the name re-resolution test"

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
budget = 1500
seed = 5
monitor_every = 500
test_epochs = 8
final_test_epochs = 8
checkpoint_every = 5
"#;

/// Whether this machine lets us bind-mount a file over /etc/hosts in a
/// private mount namespace.
fn can_unshare(hosts: &Path) -> bool {
    Command::new("unshare")
        .args(["--mount", "sh", "-c", "mount --bind \"$0\" /etc/hosts"])
        .arg(hosts)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |s| s.lines().count())
}

#[test]
fn a_worker_appearing_later_under_the_same_name_takes_over_the_run() {
    let dir = scratch("reresolve");
    let system = std::fs::read_to_string("/etc/hosts").unwrap_or_default();
    let hosts = dir.join("hosts");
    let name = "tolman-workers.test";
    std::fs::write(&hosts, format!("{system}\n127.0.0.2 {name}\n")).expect("hosts file");
    if !can_unshare(&hosts) {
        println!(
            "SKIPPED: `unshare --mount` with a bind mount over /etc/hosts is not allowed here"
        );
        return;
    }
    let cfg = dir.join("names.toml");
    std::fs::write(&cfg, CONFIG).expect("config");

    // The reference: in-process.
    let local = dir.join("local");
    let st = Command::new(MASTER)
        .args(["run", "--config", cfg.to_str().unwrap()])
        .args(["--out", local.to_str().unwrap()])
        .env("RUST_LOG", "error")
        .output()
        .expect("master");
    assert!(st.status.success());

    // Worker A on 127.0.0.2, the only address of the name at first.
    let a = WorkerProc::start(
        Path::new(WORKER),
        &["--threads", "1", "--listen", "127.0.0.2:0"],
    );
    let port = a.addr.port();
    let out = dir.join("cluster");
    let workers = format!("{name}:{port}");
    let master = Command::new("unshare")
        .args([
            "--mount",
            "sh",
            "-c",
            "mount --bind \"$0\" /etc/hosts && exec \"$@\"",
        ])
        .arg(&hosts)
        .arg(MASTER)
        .args(["run", "--config", cfg.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap()])
        .args(["--workers", &workers, "--resolve-every", "1"])
        .args(["--worker-wait", "30"])
        .env("RUST_LOG", "error")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("master in a mount namespace");

    // A serves the first generations; then it dies, the name moves to
    // 127.0.0.3 and worker B starts there, on the same port. The run can
    // only finish on B, found by re-resolving the name.
    let gens = out.join("names/run-0/generations.csv");
    let start = Instant::now();
    while lines(&gens) < 4 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    a.signal("KILL");
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(&hosts)
        .expect("hosts file");
    // In place (the bind mount holds this inode): the name now means B.
    write!(f, "{system}\n127.0.0.3 {name}\n").expect("rewrite hosts");
    drop(f);
    let b = WorkerProc::start(
        Path::new(WORKER),
        &["--threads", "1", "--listen", &format!("127.0.0.3:{port}")],
    );
    let done = master.wait_with_output().expect("master output");
    let stdout = String::from_utf8_lossy(&done.stdout);
    assert!(
        done.status.success(),
        "the run finishes on the new worker:\n{stdout}\n{}",
        String::from_utf8_lossy(&done.stderr)
    );
    // The per-worker lines: A's address is gone, B's served.
    let line_of = |addr: &str| {
        stdout
            .lines()
            .find(|l| l.contains(&format!("{workers} ({addr})")))
            .unwrap_or_else(|| panic!("no line for {addr}:\n{stdout}"))
            .to_string()
    };
    let b_line = line_of(&b.addr.to_string());
    let evaluations: u64 = b_line
        .split(", ")
        .find_map(|p| p.strip_suffix(" evaluations"))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(evaluations > 0, "worker B got no work: {b_line}");
    eprintln!("after the name moved: {b_line}");
    assert!(
        line_of(&a.addr.to_string()).ends_with("(gone)"),
        "A's address no longer resolves:\n{stdout}"
    );
    for file in ["generations.csv", "monitor.csv", "champion.json"] {
        let read = |d: &Path| std::fs::read(d.join("names/run-0").join(file)).expect(file);
        assert!(
            read(&local) == read(&out),
            "{file} differs from the in-process run"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
