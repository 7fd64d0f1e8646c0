//! End-to-end tests of the farm against real worker processes on loopback:
//! determinism across evaluators and worker counts, SIGKILL, SIGSTOP and
//! SIGCONT, a worker joining mid-run, all workers gone, token auth and the
//! version handshake.

use std::path::Path;
use std::thread;
use std::time::Duration;

use integration::{first_difference, job, small_experiment, WorkerProc};
use master::eval::{EvalError, EvalJob, Evaluator, Farm, FarmConfig, LocalPool};

fn worker_bin() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_it-worker"))
}

fn one_thread_worker() -> WorkerProc {
    WorkerProc::start(worker_bin(), &["--threads", "1"])
}

/// Fast retries so that fault tests take seconds.
fn fast_config(workers: Vec<String>) -> FarmConfig {
    FarmConfig {
        workers,
        worker_wait: Duration::from_secs(20),
        min_deadline: Duration::from_secs(1),
        deadline_factor: 3.0,
        connect_timeout: Duration::from_millis(500),
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(300),
        ..FarmConfig::default()
    }
}

fn local(jobs: &[EvalJob]) -> Vec<Vec<common::GenomeEval>> {
    let mut pool = LocalPool::new(Some(2)).expect("local pool");
    jobs.iter()
        .map(|j| pool.evaluate(j).expect("local evaluation"))
        .collect()
}

/// utime + stime of a process in clock ticks (Linux `/proc/PID/stat`).
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = after.split_whitespace().collect();
    let field = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
    field(11) + field(12)
}

fn stats_of(farm: &Farm, w: &WorkerProc) -> master::eval::WorkerStats {
    farm.stats()
        .into_iter()
        .find(|s| s.worker.starts_with(&w.name()))
        .expect("the worker is known to the farm")
}

#[test]
fn two_workers_give_the_in_process_results_and_the_one_worker_results() {
    let exp = small_experiment(60, 4, 11);
    let jobs: Vec<EvalJob> = (0..3).map(|g| job(&exp, g, 12)).collect();
    let expected = local(&jobs);

    let (a, b) = (one_thread_worker(), one_thread_worker());
    let mut two = Farm::connect(fast_config(vec![a.name(), b.name()])).expect("farm");
    let mut one = Farm::connect(fast_config(vec![a.name()])).expect("farm");
    until_all_took_part(&mut two, &[&a, &b], |two| {
        for (j, want) in jobs.iter().zip(&expected) {
            let got2 = two.evaluate(j).expect("two-worker evaluation");
            let got1 = one.evaluate(j).expect("one-worker evaluation");
            assert_eq!(
                first_difference(&got2, want),
                None,
                "two workers vs in-process"
            );
            assert_eq!(
                first_difference(&got1, want),
                None,
                "one worker vs in-process"
            );
        }
    });
}

/// Runs `round` on `farm` again until every one of `workers` has evaluated
/// something (at most 50 rounds, then fails with the farm's stats). A job
/// waits for no second worker, and on a loaded machine a worker's handshake
/// can end after the first jobs.
fn until_all_took_part(farm: &mut Farm, workers: &[&WorkerProc], mut round: impl FnMut(&mut Farm)) {
    for n in 1.. {
        round(farm);
        if workers.iter().all(|w| stats_of(farm, w).evaluations > 0) {
            return;
        }
        assert!(
            n < 50,
            "a worker got no work in 50 rounds: {:?}",
            farm.stats()
        );
    }
}

/// First copies of batches answered by all of `farm`'s workers.
fn first_requests(farm: &Farm) -> u64 {
    farm.stats()
        .iter()
        .map(|s| s.batches.saturating_sub(s.duplicates))
        .sum()
}

#[test]
fn a_small_job_goes_out_in_one_request_per_worker() {
    // CMA-ES-sized jobs (19 genomes, about a millisecond of compute). With
    // `min_batch` zero, guided self-scheduling cuts a job into ever smaller
    // batches (5, 4, 3, 2, ...: at least five requests, as four go out
    // before any answer); split by speed it takes one per worker. The
    // results are the in-process ones either way. The job counts as small
    // by the workers' measured speeds, and this test runs beside the other
    // tests' workers on two cores, which can slow the measurement by tens
    // of times: so the threshold here is 10 s, not the default 40 ms, so
    // that only the rule is tested, not the machine's load (the default is
    // a tuning, documented on `FarmConfig::small_job`).
    let exp = small_experiment(60, 4, 12);
    let jobs: Vec<EvalJob> = (0..12).map(|g| job(&exp, g, 19)).collect();
    let expected = local(&jobs);
    let (a, b) = (one_thread_worker(), one_thread_worker());
    let mut counts = Vec::new();
    for small_job in [Duration::from_secs(10), Duration::ZERO] {
        let mut farm = Farm::connect(FarmConfig {
            min_batch: Duration::ZERO,
            small_job,
            ..fast_config(vec![a.name(), b.name()])
        })
        .expect("farm");
        // Warm-up jobs until both workers have answered (their speeds
        // measured: an unmeasured worker turns the split by speed off),
        // then ten counted.
        until_all_took_part(&mut farm, &[&a, &b], |farm| {
            for (j, want) in jobs[..2].iter().zip(&expected) {
                let got = farm.evaluate(j).expect("warm-up evaluation");
                assert_eq!(first_difference(&got, want), None, "warm-up vs in-process");
            }
        });
        let before = first_requests(&farm);
        for (j, want) in jobs[2..].iter().zip(&expected[2..]) {
            let got = farm.evaluate(j).expect("evaluation");
            assert_eq!(first_difference(&got, want), None, "farm vs in-process");
        }
        counts.push(first_requests(&farm) - before);
    }
    let (by_speed, guided) = (counts[0], counts[1]);
    assert!(
        by_speed <= 2 * 10,
        "split by speed: {by_speed} requests for 10 jobs on 2 workers"
    );
    assert!(
        guided >= 5 * 10,
        "guided (small_job 0): {guided} requests for 10 jobs, expected at least 5 each"
    );
}

#[test]
fn sigkill_of_one_worker_mid_generation_changes_no_result() {
    // A generation of 30,000 genomes: many batches per worker, so that B is
    // killed mid-generation (see the killer below): about 600 ms of one
    // worker's CPU on the fastest machine seen, a Zen 5, where the 3000
    // genomes used before took each worker about 20 ms, less than the killer
    // waited for, so that B finished its share before the kill.
    let exp = small_experiment(200, 16, 12);
    let warm = job(&exp, 0, 4);
    let big = job(&exp, 1, 30_000);
    let expected = local(std::slice::from_ref(&big)).remove(0);

    let a = one_thread_worker();
    let b = one_thread_worker();
    let mut farm = Farm::connect(fast_config(vec![a.name(), b.name()])).expect("farm");
    farm.evaluate(&warm).expect("warm-up");
    let pid = b.pid();
    // Kill B once it is computing the big job (its CPU time has grown by
    // two ticks, 10-20 ms, since the warm-up), not after a fixed delay: the
    // kill lands while B holds batches of it, early in its share.
    let before = cpu_ticks(pid);
    let killer = thread::spawn(move || {
        let start = std::time::Instant::now();
        while cpu_ticks(pid) < before + 2 && start.elapsed() < Duration::from_secs(30) {
            thread::sleep(Duration::from_millis(1));
        }
        let _ = std::process::Command::new("kill")
            .args(["-KILL", &pid.to_string()])
            .status();
    });
    let got = farm
        .evaluate(&big)
        .expect("the run completes on the surviving worker");
    killer.join().expect("killer thread");
    assert_eq!(first_difference(&got, &expected), None);
    assert!(
        stats_of(&farm, &b).failures >= 1,
        "the kill did not land mid-generation: {:?}",
        farm.stats()
    );
}

#[test]
fn sigstop_moves_work_elsewhere_and_sigcont_readmits() {
    let exp = small_experiment(200, 16, 13);
    let warm = job(&exp, 0, 4);
    let big = job(&exp, 1, 3000);
    let expected = local(std::slice::from_ref(&big)).remove(0);

    let a = one_thread_worker();
    let b = one_thread_worker();
    let mut farm = Farm::connect(fast_config(vec![a.name(), b.name()])).expect("farm");
    farm.evaluate(&warm).expect("warm-up");
    let pid = b.pid();
    let stopper = thread::spawn(move || {
        thread::sleep(Duration::from_millis(100));
        let _ = std::process::Command::new("kill")
            .args(["-STOP", &pid.to_string()])
            .status();
    });
    let got = farm
        .evaluate(&big)
        .expect("completes despite a stopped worker");
    stopper.join().expect("stopper thread");
    assert_eq!(first_difference(&got, &expected), None);
    // The stopped worker's requests time out (possibly during later jobs,
    // if tail duplicates finished the generation first).
    let mut g = 2;
    while stats_of(&farm, &b).failures == 0 && g < 20_000 {
        let j = job(&exp, g, 8);
        let got = farm
            .evaluate(&j)
            .expect("evaluation while a worker is stopped");
        assert_eq!(
            first_difference(&got, &local(std::slice::from_ref(&j))[0]),
            None
        );
        g += 1;
    }
    assert!(
        stats_of(&farm, &b).failures >= 1,
        "no deadline passed: {:?}",
        farm.stats()
    );
    assert_ne!(stats_of(&farm, &b).state, "ready");

    b.signal("CONT");
    let before = stats_of(&farm, &b).batches;
    let mut readmitted = false;
    for g in g..g + 200 {
        let j = job(&exp, g, 8);
        let want = local(std::slice::from_ref(&j)).remove(0);
        let got = farm.evaluate(&j).expect("evaluation after SIGCONT");
        assert_eq!(first_difference(&got, &want), None);
        if stats_of(&farm, &b).batches > before && stats_of(&farm, &b).state == "ready" {
            readmitted = true;
            break;
        }
    }
    assert!(
        readmitted,
        "the worker was not re-admitted: {:?}",
        farm.stats()
    );
}

#[test]
fn a_worker_started_mid_run_receives_work() {
    let exp = small_experiment(100, 4, 14);
    let a = one_thread_worker();
    // Reserve a port for the late worker, then free it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let late_name = format!("127.0.0.1:{port}");
    let mut farm = Farm::connect(fast_config(vec![a.name(), late_name.clone()])).expect("farm");
    let first = job(&exp, 0, 6);
    let got = farm.evaluate(&first).expect("one worker serves");
    assert_eq!(
        first_difference(&got, &local(std::slice::from_ref(&first))[0]),
        None
    );

    let listen = late_name.clone();
    let late = WorkerProc::start(worker_bin(), &["--threads", "1", "--listen", &listen]);
    let mut served = false;
    // Generations until the late worker has served (its probe waits out a
    // backoff of up to 300 ms first), at most 20 s of them.
    let start = std::time::Instant::now();
    let mut g = 0;
    while start.elapsed() < Duration::from_secs(20) {
        g += 1;
        let j = job(&exp, g, 8);
        let got = farm.evaluate(&j).expect("evaluation");
        assert_eq!(
            first_difference(&got, &local(std::slice::from_ref(&j))[0]),
            None
        );
        if stats_of(&farm, &late).evaluations > 0 {
            served = true;
            break;
        }
    }
    assert!(served, "the late worker got no work: {:?}", farm.stats());
}

#[test]
fn all_workers_killed_fails_clearly_after_worker_wait() {
    let exp = small_experiment(60, 2, 15);
    let a = one_thread_worker();
    let b = one_thread_worker();
    let mut config = fast_config(vec![a.name(), b.name()]);
    config.worker_wait = Duration::from_millis(1500);
    let mut farm = Farm::connect(config).expect("farm");
    farm.evaluate(&job(&exp, 0, 4)).expect("warm-up");
    a.signal("KILL");
    b.signal("KILL");
    let err = farm.evaluate(&job(&exp, 1, 4)).expect_err("no worker left");
    match &err {
        EvalError::NoWorkers { waited, detail } => {
            assert_eq!(*waited, Duration::from_millis(1500));
            assert!(
                detail.contains(&a.name()) && detail.contains(&b.name()),
                "{detail}"
            );
        }
        other => panic!("expected NoWorkers, got {other}"),
    }
    assert!(err.to_string().contains("--worker-wait"), "{err}");
}
