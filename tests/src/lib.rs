//! Shared fixtures of the cluster's integration tests and benchmark: a small,
//! fast ESN experiment, its genomes and epochs, and worker processes.
//!
//! The tests themselves live in `tests/tests/`; they start real `it-worker`
//! processes (the `worker` binary under this package's name) on loopback.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;

use common::controller::{esn::EsnSpec, ControllerSpec};
use common::{EpochDesc, Experiment, ExperimentSpec, Genome};
use master::eval::EvalJob;

/// A small ESN experiment (N = 20, T = `steps`, K = `epochs`) so that tests
/// take seconds.
pub fn small_experiment(steps: u32, epochs: u32, seed: u64) -> Arc<Experiment> {
    let mut spec = ExperimentSpec::default();
    spec.epoch.steps = steps;
    spec.epoch.epochs = epochs;
    spec.controller = ControllerSpec::Esn(EsnSpec {
        n: 20,
        rho: 0.2,
        ..EsnSpec::default()
    });
    Arc::new(Experiment::new(spec, seed).expect("the small experiment is valid"))
}

/// A SplitMix64 step: a dependency-free, seeded generator for test genomes.
pub fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `count` dense genomes of the experiment's length, entries uniform in
/// [-2, 2), from `seed`.
pub fn genomes(exp: &Experiment, count: usize, seed: u64) -> Vec<Genome> {
    let len = exp
        .spec()
        .controller
        .genome_len()
        .expect("a dense controller");
    let mut s = seed;
    (0..count)
        .map(|_| {
            Genome::Dense(
                (0..len)
                    .map(|_| (splitmix(&mut s) >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0)
                    .collect(),
            )
        })
        .collect()
}

/// The job of generation `g`: `count` genomes and the experiment's K epochs,
/// with generation `g + 1`'s epochs as the hint a run gives.
pub fn job(exp: &Arc<Experiment>, g: u64, count: usize) -> EvalJob {
    let k = exp.spec().epoch.epochs as usize;
    let epochs: Arc<[EpochDesc]> = common::epoch::epochs(exp.spec(), 7, "train", g, k).into();
    let next: Arc<[EpochDesc]> = common::epoch::epochs(exp.spec(), 7, "train", g + 1, k).into();
    EvalJob {
        experiment: exp.clone(),
        epochs,
        genomes: genomes(exp, count, 1000 + g),
        generation: g,
        next_epochs: Some(next),
    }
}

/// A worker process on loopback, killed when dropped.
#[derive(Debug)]
pub struct WorkerProc {
    child: Child,
    /// Where it listens.
    pub addr: SocketAddr,
}

impl WorkerProc {
    /// Start `binary` with `args` (add `--listen 127.0.0.1:0` unless a
    /// `--listen` is given) and wait for its "worker listening on" line.
    pub fn start(binary: &Path, args: &[&str]) -> WorkerProc {
        Self::start_command(Command::new(binary), args)
    }

    /// [`Self::start`] with a prepared command (its environment, say).
    pub fn start_command(mut cmd: Command, args: &[&str]) -> WorkerProc {
        if !args.contains(&"--listen") {
            cmd.args(["--listen", "127.0.0.1:0"]);
        }
        let mut child = cmd
            .args(args)
            .env("RUST_LOG", "error")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("cannot start the worker binary");
        let stdout = child.stdout.take().expect("piped stdout");
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("reading the worker's stdout");
        let addr = line
            .trim()
            .strip_prefix("worker listening on ")
            .unwrap_or_else(|| panic!("unexpected first line from the worker: {line:?}"))
            .parse()
            .expect("a socket address");
        WorkerProc { child, addr }
    }

    /// `host:port` for `--workers`.
    pub fn name(&self) -> String {
        self.addr.to_string()
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Send `signal` (e.g. `KILL`, `STOP`, `CONT`, `TERM`) with kill(1).
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .args([format!("-{signal}"), self.pid().to_string()])
            .status()
            .expect("kill(1)");
        assert!(status.success(), "kill -{signal} failed");
    }

    /// Wait for the process to exit; its exit status.
    pub fn wait(&mut self) -> std::process::ExitStatus {
        self.child.wait().expect("waiting for the worker")
    }
}

impl Drop for WorkerProc {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-CONT".to_string(), self.pid().to_string()])
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Bitwise equality of two result lists (`-0.0 != 0.0`); the first
/// difference, if any.
pub fn first_difference(a: &[common::GenomeEval], b: &[common::GenomeEval]) -> Option<String> {
    if a.len() != b.len() {
        return Some(format!("{} vs {} results", a.len(), b.len()));
    }
    a.iter().zip(b).enumerate().find_map(|(i, (x, y))| {
        master::eval::bitwise_difference(x, y).map(|d| format!("genome {i}: {d}"))
    })
}
