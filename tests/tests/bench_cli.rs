//! The real `master bench`: its `--json` line holds the figures a user
//! sizes a cluster with (issue #8's keys), `--rounds` reports each figure's
//! lowest with its range, `--workers` measures a real worker over gRPC on
//! loopback, and bad arguments are refused with an error naming them.
//! Nothing here asserts a time: only that the figures are there, positive
//! and consistent with each other.

use std::path::Path;
use std::process::{Command, Output};

use integration::WorkerProc;
use serde_json::Value;

const MASTER: &str = env!("CARGO_BIN_EXE_it-master");
const WORKER: &str = env!("CARGO_BIN_EXE_it-worker");

const CONTROLLERS: [&str; 3] = ["esn100", "mlp", "neat50"];

fn bench(args: &[&str]) -> Output {
    Command::new(MASTER)
        .arg("bench")
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("cannot start the master binary")
}

/// The JSON object of the last line of a successful run.
fn json_line(out: &Output) -> Value {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "master bench failed:\n{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().expect("some output");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {last}"))
}

fn positive(v: &Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite() && x > 0.0, "{what} = {x}");
    x
}

/// `range[key]` is `[lowest, median, highest]`, ordered, and the figure
/// reported is the lowest.
fn check_range(figure: &Value, range: &Value, what: &str) {
    let r: Vec<f64> = range
        .as_array()
        .unwrap_or_else(|| panic!("range of {what} is not an array: {range}"))
        .iter()
        .map(|v| positive(v, what))
        .collect();
    assert_eq!(r.len(), 3, "{what}: {range}");
    assert!(r[0] <= r[1] && r[1] <= r[2], "{what}: {range} not ordered");
    assert_eq!(positive(figure, what), r[0], "{what}: not the lowest round");
}

#[test]
fn bench_json_holds_every_figure_with_its_range_over_rounds() {
    let out = bench(&["--seconds", "0.02", "--rounds", "3", "--json"]);
    let v = json_line(&out);
    assert_eq!(v["rounds"], 3);
    assert!(v["isa"].is_string() && v["machine"].is_string(), "{v}");
    let range = &v["range"];
    for c in CONTROLLERS {
        check_range(&v["ns_per_step"][c], &range["ns_per_step"][c], c);
        check_range(&v["us_per_eval"][c], &range["us_per_eval"][c], c);
        check_range(
            &v["us_per_eval_sigma0"][c],
            &range["us_per_eval_sigma0"][c],
            c,
        );
        // Evaluations/s per core follow the lowest time per evaluation
        // (both rounded to 4 significant digits).
        let per_core = positive(&v["evals_per_s_per_core"][c], c);
        let us = positive(&v["us_per_eval"][c], c);
        assert!((per_core * us / 1e6 - 1.0).abs() < 2e-3, "{c}: {v}");
        // Stationary robots simulate all 16 x 200 steps of an evaluation.
        let ns = positive(&v["ns_per_step"][c], c);
        assert!((ns * 3200.0 / 1e3 / us - 1.0).abs() < 2e-3, "{c}: {v}");
    }
    for k in [
        "cma_overhead_us_per_eval",
        "neat_ms_per_generation",
        "us_prepare_epochs",
    ] {
        check_range(&v[k], &range[k], k);
    }
    // In-process only: no farm figures.
    assert!(v.get("cluster_efficiency").is_none(), "{v}");
    // Each round printed its figures, then the summary.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("round 1 of 3")
            && stdout.contains("round 3 of 3")
            && stdout.contains("over 3 rounds"),
        "{stdout}"
    );
    // The range is that of the three rounds' printed figures (printed to
    // 0.1 ns), so each round was measured and counted.
    for c in CONTROLLERS {
        let mut printed: Vec<f64> = stdout
            .lines()
            .filter_map(|l| match l.split_whitespace().collect::<Vec<_>>()[..] {
                [name, ns, "ns/step", ..] if name == c => ns.parse().ok(),
                _ => None,
            })
            .collect();
        printed.sort_by(f64::total_cmp);
        assert_eq!(printed.len(), 3, "{c}: {stdout}");
        let range = &range["ns_per_step"][c];
        for (i, p) in printed.iter().enumerate() {
            let r = positive(&range[i], c);
            assert!(
                (r - p).abs() <= 0.05 + 5e-4 * p,
                "{c}: {range} against {printed:?}"
            );
        }
    }
}

/// With one round there is no round header, and each range collapses to
/// its figure.
#[test]
fn bench_with_one_round_has_a_collapsed_range() {
    let out = bench(&["--seconds", "0.02", "--json"]);
    let v = json_line(&out);
    assert_eq!(v["rounds"], 1);
    assert!(!String::from_utf8_lossy(&out.stdout).contains("round 1 of"));
    for c in CONTROLLERS {
        let r = &v["range"]["ns_per_step"][c];
        let x = positive(&v["ns_per_step"][c], c);
        assert_eq!(r, &serde_json::json!([x, x, x]), "{c}");
    }
}

#[test]
fn bench_with_a_real_worker_reports_the_cluster_efficiency() {
    let w = WorkerProc::start(Path::new(WORKER), &["--threads", "1"]);
    let v = json_line(&bench(&[
        "--seconds",
        "0.05",
        "--workers",
        &w.name(),
        "--worker-wait",
        "20",
        "--json",
    ]));
    let local = positive(&v["local_evals_per_s"], "local_evals_per_s");
    let farm = positive(&v["cluster_evals_per_s"], "cluster_evals_per_s");
    let eff = positive(&v["cluster_efficiency"], "cluster_efficiency");
    assert!((farm / local / eff - 1.0).abs() < 2e-3, "{v}");
    let workloads = v["cluster_workloads"].as_object().expect("workloads");
    assert_eq!(workloads.len(), 3, "{v}");
    // The master's CPU per farmed evaluation: positive, and at most what
    // all of this machine's cores could spend in the wall time of one
    // evaluation through the farm (a figure in ns rather than µs breaks
    // the bound; one taken over the in-process rounds too may not).
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    for (name, w) in workloads {
        positive(&w["cluster_efficiency"], name);
        positive(&w["local_job_ms"], name);
        let cpu = positive(&w["master_cpu_us_per_eval"], name);
        let wall_us = 1e6 / positive(&w["cluster_evals_per_s"], name);
        assert!(
            cpu <= wall_us * cores,
            "{name}: {cpu} us of CPU per {wall_us} us: {v}"
        );
    }
    assert_eq!(
        v["cluster_master_cpu_us_per_eval"],
        workloads["esn100, 200 genomes/job"]["master_cpu_us_per_eval"],
        "{v}"
    );
}

#[test]
fn bench_refuses_bad_arguments_with_an_error_naming_them() {
    for (args, named) in [
        (&["--seconds", "0"][..], "--seconds"),
        (&["--seconds", "-1"][..], "--seconds"),
        (&["--seconds", "NaN"][..], "--seconds"),
        (&["--seconds", "soon"][..], "--seconds"),
        (&["--rounds", "0"][..], "--rounds"),
        (&["--rounds", "many"][..], "--rounds"),
        (&["--workers", "127.0.0.1:notaport"][..], "notaport"),
    ] {
        let out = bench(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(stderr.contains(named), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}
