//! The real `master` binary against real `worker` processes on loopback:
//! `master run --workers a,b` writes result files byte-identical to the
//! in-process run and to a one-worker run, also when one of two workers is
//! SIGKILLed mid-run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use integration::WorkerProc;

const MASTER: &str = env!("CARGO_BIN_EXE_it-master");
const WORKER: &str = env!("CARGO_BIN_EXE_it-worker");

const CONFIG: &str = r#"
name = "short"
description = "a short ESN experiment for the cluster tests"

[experiment.epoch]
steps = 120
epochs = 16

[experiment.fitness]
kind = "f_i"
vickrey = true

[experiment.controller]
kind = "esn"
n = 50

[optimizer]
kind = "cma"
sigma0 = 0.05

[run]
budget = 3000
seed = 11
monitor_every = 500
test_epochs = 30
final_test_epochs = 60
checkpoint_every = 5
"#;

const FILES: &[&str] = &[
    "config.toml",
    "generations.csv",
    "monitor.csv",
    "champion.json",
];

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("it-master-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn files(out: &Path) -> Vec<Vec<u8>> {
    FILES
        .iter()
        .map(|f| {
            std::fs::read(out.join("short/run-0").join(f)).unwrap_or_else(|e| panic!("{f}: {e}"))
        })
        .collect()
}

fn master(cfg: &Path, out: &Path, workers: &[String]) -> Command {
    let mut c = Command::new(MASTER);
    c.args([
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .env("RUST_LOG", "error");
    if !workers.is_empty() {
        c.args(["--workers", &workers.join(","), "--worker-wait", "20"]);
    }
    c
}

fn assert_same(a: &[Vec<u8>], b: &[Vec<u8>], what: &str) {
    for (name, (x, y)) in FILES.iter().zip(a.iter().zip(b)) {
        assert!(x == y, "{name} differs: {what}");
    }
}

#[test]
fn master_binary_gives_identical_files_in_process_and_on_one_or_two_workers() {
    let root = scratch("identity");
    let cfg = root.join("short.toml");
    std::fs::write(&cfg, CONFIG).unwrap();

    let local = root.join("local");
    let st = master(&cfg, &local, &[]).status().unwrap();
    assert!(st.success());
    let reference = files(&local);

    let w1 = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let w2 = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let two = root.join("two");
    let out = master(&cfg, &two, &[w1.name(), w2.name()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&w1.name()) && stdout.contains(&w2.name()),
        "per-worker counters printed:\n{stdout}"
    );
    assert_same(&reference, &files(&two), "two workers against in-process");

    let one = root.join("one");
    let st = master(&cfg, &one, &[w1.name()]).status().unwrap();
    assert!(st.success());
    assert_same(&reference, &files(&one), "one worker against in-process");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn master_binary_survives_a_killed_worker_with_identical_files() {
    let root = scratch("kill");
    let cfg = root.join("short.toml");
    std::fs::write(&cfg, CONFIG.replace("budget = 3000", "budget = 6000")).unwrap();
    let local = root.join("local");
    assert!(master(&cfg, &local, &[]).status().unwrap().success());
    let reference = files(&local);

    let w1 = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let w2 = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let out = root.join("cluster");
    let mut child = master(&cfg, &out, &[w1.name(), w2.name()]).spawn().unwrap();
    let gens = out.join("short/run-0/generations.csv");
    let start = Instant::now();
    while std::fs::read_to_string(&gens)
        .map(|s| s.lines().count())
        .unwrap_or(0)
        < 6
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    w2.signal("KILL");
    let st = child.wait().unwrap();
    assert!(st.success(), "the run completes on the surviving worker");
    assert_same(
        &reference,
        &files(&out),
        "after SIGKILL of one of two workers",
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn runs_side_by_side_in_process_give_the_files_of_runs_one_after_another() {
    let root = scratch("side-by-side");
    let cfg = root.join("short.toml");
    std::fs::write(&cfg, CONFIG.replace("budget = 3000", "budget = 1500")).unwrap();
    let run = |out: &Path, threads: &str| {
        let o = master(&cfg, out, &[])
            .args(["--runs", "3", "--threads", threads])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let one = root.join("one");
    let log = run(&one, "1");
    let pos = |log: &str, what: &str| {
        log.find(what)
            .unwrap_or_else(|| panic!("{what:?} not in the log:\n{log}"))
    };
    assert!(
        pos(&log, "short run 0 (1/3): done") < pos(&log, "short run 1 (2/3): started"),
        "one thread: one run after another\n{log}"
    );
    let two = root.join("two");
    let log = run(&two, "2");
    assert!(
        pos(&log, "short run 1 (2/3): started") < pos(&log, "short run 0 (1/3): done"),
        "two threads: the second run starts before the first is done\n{log}"
    );
    for k in 0..3 {
        for f in FILES {
            let path = |out: &Path| out.join(format!("short/run-{k}")).join(f);
            let (a, b) = (std::fs::read(path(&one)), std::fs::read(path(&two)));
            assert!(
                a.as_ref().unwrap() == b.as_ref().unwrap(),
                "run {k}: {f} differs between sequential and side-by-side runs"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn runs_side_by_side_through_the_farm_give_the_in_process_files() {
    let root = scratch("farm-side-by-side");
    let cfg = root.join("short.toml");
    std::fs::write(&cfg, CONFIG.replace("budget = 3000", "budget = 1500")).unwrap();
    let local = root.join("local");
    let o = master(&cfg, &local, &[])
        .args(["--runs", "3", "--threads", "1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let w1 = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let w2 = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let farm = root.join("farm");
    // Two worker names: two runs at once by default.
    let o = master(&cfg, &farm, &[w1.name(), w2.name()])
        .args(["--runs", "3"])
        .output()
        .unwrap();
    let (stdout, log) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{log}");
    let pos = |what: &str| {
        log.find(what)
            .unwrap_or_else(|| panic!("{what:?} not in the log:\n{log}"))
    };
    assert!(
        pos("short run 1 (2/3): started") < pos("short run 0 (1/3): done"),
        "the second run starts before the first is done\n{log}"
    );
    for slot in ["slot 1 of 2", "slot 2 of 2"] {
        assert!(stdout.contains(slot), "{slot}'s workers printed:\n{stdout}");
    }
    for k in 0..3 {
        for f in FILES {
            let path = |out: &Path| out.join(format!("short/run-{k}")).join(f);
            let (a, b) = (std::fs::read(path(&local)), std::fs::read(path(&farm)));
            assert!(
                a.as_ref().unwrap() == b.as_ref().unwrap(),
                "run {k}: {f} differs between in-process and two runs at once on the farm"
            );
        }
    }

    // --runs-at-once 1: one run after another through one farm.
    let one = root.join("one");
    let o = master(&cfg, &one, &[w1.name(), w2.name()])
        .args(["--runs", "2", "--runs-at-once", "1"])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    let (done, started) = (
        log.find("short run 0 (1/2): done").expect("run 0 done"),
        log.find("short run 1 (2/2): started")
            .expect("run 1 started"),
    );
    assert!(done < started, "one run after another\n{log}");
    let _ = std::fs::remove_dir_all(&root);
}

/// A run whose only worker never answers stops after `--worker-wait` with an
/// error that says so, naming the worker, and says it once (anyhow's `{:#}`
/// printed every cause that our errors also quote in their own message
/// twice).
#[test]
fn a_run_with_no_worker_to_serve_it_fails_naming_the_worker_once() {
    let dir = scratch("noworker");
    let cfg = dir.join("short.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    // A port nobody listens on: bound, then released.
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .to_string();
    let out = Command::new(MASTER)
        .args(["run", "--config", cfg.to_str().unwrap(), "--out"])
        .arg(dir.join("out"))
        .args(["--workers", &addr, "--worker-wait", "1"])
        .env("RUST_LOG", "error")
        .output()
        .expect("run the master");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.matches("no worker could serve for 1s").count(),
        1,
        "{err}"
    );
    assert!(err.contains(&addr), "{err}");
    assert!(err.contains("short run 0 (its checkpoint is in"), "{err}");
}
