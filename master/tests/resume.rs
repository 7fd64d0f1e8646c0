//! `master run` killed (SIGKILL) mid-run and continued with `master resume`
//! writes result files byte-identical to an uninterrupted run's; and the CLI's
//! error paths name the problem.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const MASTER: &str = env!("CARGO_BIN_EXE_master");

const CONFIG: &str = r#"
name = "tiny"
description = "a small ESN run for the resume test"

[experiment.epoch]
steps = 80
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
budget = 12000
seed = 5
monitor_every = 1000
test_epochs = 20
final_test_epochs = 40
"#;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("master-resume-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run_ok(args: &[&str]) -> String {
    let out = Command::new(MASTER).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "master {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

/// `master ARGS`, which must fail with exit code 1 (a user's error); its
/// output, for the caller to check what it says.
fn run_refused(args: &[&str]) -> std::process::Output {
    let out = Command::new(MASTER).args(args).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "master {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

const RESULT_FILES: &[&str] = &[
    "config.toml",
    "generations.csv",
    "monitor.csv",
    "champion.json",
];

fn run_files(out: &Path) -> Vec<(String, Vec<u8>)> {
    let dir = out.join("tiny").join("run-0");
    RESULT_FILES
        .iter()
        .map(|f| {
            let bytes = std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            (f.to_string(), bytes)
        })
        .collect()
}

#[test]
fn killed_and_resumed_run_writes_identical_files() {
    let root = scratch("identity");
    let cfg = root.join("tiny.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let cfg_s = cfg.to_str().unwrap();

    let a = root.join("a");
    run_ok(&["run", "--config", cfg_s, "--out", a.to_str().unwrap()]);
    let uninterrupted = run_files(&a);
    let generations = String::from_utf8_lossy(&uninterrupted[1].1).lines().count();
    assert!(
        generations > 20,
        "the run has many generations ({generations})"
    );

    // The same run, killed once its first checkpoints exist.
    let b = root.join("b");
    let mut child = Command::new(MASTER)
        .args(["run", "--config", cfg_s, "--out", b.to_str().unwrap()])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let ckpt = b.join("tiny/run-0/checkpoint.json");
    let gens = b.join("tiny/run-0/generations.csv");
    let start = Instant::now();
    loop {
        let rows = std::fs::read_to_string(&gens)
            .map(|s| s.lines().count())
            .unwrap_or(0);
        if ckpt.exists() && rows > 8 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no checkpoint appeared"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let state: serde_json::Value = serde_json::from_slice(&std::fs::read(&ckpt).unwrap()).unwrap();
    assert_eq!(
        state["finished"].as_bool(),
        Some(false),
        "the run was killed before it finished (else this test proves nothing)"
    );
    assert!(!b.join("tiny/run-0/champion.json").exists());

    run_ok(&["resume", b.to_str().unwrap()]);
    let resumed = run_files(&b);
    for ((name, x), (_, y)) in uninterrupted.iter().zip(&resumed) {
        assert!(
            x == y,
            "{name} differs between the uninterrupted and the resumed run"
        );
    }
    // Resuming a finished session changes nothing.
    run_ok(&["resume", b.to_str().unwrap()]);
    assert_eq!(run_files(&b), resumed);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn unknown_preset_and_bad_config_are_clear_errors() {
    let root = scratch("errors");
    let out = run_refused(&["run", "--preset", "esn-fx", "--out", root.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown preset `esn-fx`") && err.contains("esn-fi-vickrey"),
        "{err}"
    );

    let cfg = root.join("bad.toml");
    std::fs::write(
        &cfg,
        "name = \"bad\"\n[experiment.controller]\nkind = \"esn\"\nrho = 2.0\n",
    )
    .unwrap();
    let out = run_refused(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        root.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("rho") && err.contains("bad.toml"), "{err}");

    let out = run_refused(&["resume", root.join("nothing").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("session.json"));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn presets_name_prints_a_template_that_reads_back_and_unknown_names_are_refused() {
    let out = run_ok(&["presets", "neat-fd"]);
    let cfg = master::config::RunConfig::from_toml_str(&out, "printed").unwrap();
    assert_eq!(cfg, master::config::RunConfig::preset("neat-fd").unwrap());
    assert!(out.contains("[experiment.sensors]"), "{out}");
    // The optional run settings are there, as comments.
    assert!(out.contains("\n# checkpoint_seconds = 10.0"), "{out}");
    assert!(out.contains("\n# checkpoint_every = "), "{out}");

    let bad = run_refused(&["presets", "nope"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("unknown preset `nope`") && err.contains("esn-fi-vickrey"),
        "{err}"
    );
    assert!(bad.stdout.is_empty());
}

#[test]
fn presets_lists_every_preset() {
    let out = run_ok(&["presets"]);
    for name in [
        "esn-fd",
        "neat-fd",
        "esn-fi",
        "neat-fi",
        "esn-fi-vickrey",
        "neat-fi-vickrey",
        "mlp-fixed-fmse",
        "mlp-fi",
    ] {
        assert!(
            out.lines().any(|l| l.starts_with(name)),
            "{name} missing from:\n{out}"
        );
    }
}

#[test]
fn report_compares_two_configurations() {
    let root = scratch("compare");
    let out = root.join("out");
    for (name, kind) in [("tiny", "f_i"), ("tiny-fd", "f_d")] {
        let cfg = root.join(format!("{name}.toml"));
        let text = CONFIG
            .replace("budget = 12000", "budget = 1000")
            .replace("name = \"tiny\"", &format!("name = \"{name}\""))
            .replace("kind = \"f_i\"", &format!("kind = \"{kind}\""));
        std::fs::write(&cfg, text).unwrap();
        // Each run in its own folder (an --out holds one plan), then the
        // configurations side by side, as `table1` leaves them.
        let own = root.join(name);
        run_ok(&[
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--runs",
            "3",
            "--out",
            own.to_str().unwrap(),
        ]);
    }
    // `compare` across the two folders, before they are merged.
    let (a, b) = (root.join("tiny"), root.join("tiny-fd"));
    let compared = root.join("compared");
    let said = run_ok(&[
        "compare",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        compared.to_str().unwrap(),
    ]);
    assert!(said.starts_with("# Pairwise comparisons"), "{said}");
    // Errors name the problem: one configuration alone, the same twice.
    for (args, want) in [
        (vec!["compare", a.to_str().unwrap()], "nothing to compare"),
        (
            vec!["compare", a.to_str().unwrap(), a.to_str().unwrap()],
            "configuration tiny is in both",
        ),
        (
            vec!["compare", a.to_str().unwrap(), root.to_str().unwrap()],
            "holds no finished run",
        ),
    ] {
        let out = Command::new(MASTER).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(want),
            "{args:?}: {err}"
        );
    }
    for name in ["tiny", "tiny-fd"] {
        std::fs::create_dir_all(&out).unwrap();
        std::fs::rename(root.join(name).join(name), out.join(name)).unwrap();
    }
    let listed = run_ok(&["report", out.to_str().unwrap()]);
    for f in ["comparisons.md", "comparisons.csv", "runs.png"] {
        assert!(
            out.join(f).exists() && listed.contains(f),
            "{f} written and listed"
        );
    }
    let png = std::fs::read(out.join("runs.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let csv = std::fs::read_to_string(out.join("comparisons.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(master::compare::COMPARISONS_CSV_HEADER));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // One pair, on every measure that both configurations define (the time
    // to target only if a run of each reached the target).
    for m in ["success", "stay", "direct"] {
        let row = rows
            .iter()
            .find(|r| r[0] == m)
            .unwrap_or_else(|| panic!("no {m} row in\n{csv}"));
        assert_eq!(
            (row[1], row[2], row[3], row[4]),
            ("tiny", "tiny-fd", "3", "3")
        );
        let p: f64 = row[9].parse().unwrap();
        let a12: f64 = row[8].parse().unwrap();
        assert!(
            (0.0..=1.0).contains(&p) && (0.0..=1.0).contains(&a12),
            "{row:?}"
        );
    }
    let md = std::fs::read_to_string(out.join("comparisons.md")).unwrap();
    assert!(md.contains("| tiny | tiny-fd | 3 | 3 |"), "{md}");
    // The same tests from the two folders as from the merged one.
    for f in ["comparisons.md", "comparisons.csv"] {
        assert_eq!(
            std::fs::read(compared.join(f)).unwrap(),
            std::fs::read(out.join(f)).unwrap(),
            "{f}"
        );
    }
    assert!(said.contains(&md), "compare prints the Markdown");
    // One configuration alone: nothing to compare, no file.
    let single = root.join("single");
    std::fs::create_dir_all(&single).unwrap();
    std::fs::rename(out.join("tiny"), single.join("tiny")).unwrap();
    let listed = run_ok(&["report", single.to_str().unwrap()]);
    assert!(!single.join("comparisons.md").exists() && !listed.contains("comparisons"));
    assert!(!single.join("runs.png").exists() && !listed.contains("runs.png"));
}

#[test]
fn report_regenerates_from_result_files() {
    let root = scratch("report");
    let cfg = root.join("tiny.toml");
    std::fs::write(&cfg, CONFIG.replace("budget = 12000", "budget = 1500")).unwrap();
    let out = root.join("out");
    run_ok(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for f in [
        "table1.md",
        "table1.csv",
        "figure6.png",
        "figure6.svg",
        "trajectories-tiny.png",
    ] {
        std::fs::remove_file(out.join(f)).unwrap_or_else(|e| panic!("{f} was written by run: {e}"));
    }
    let listed = run_ok(&["report", out.to_str().unwrap()]);
    for f in [
        "table1.md",
        "table1.csv",
        "figure6.png",
        "figure6.svg",
        "trajectories-tiny.png",
    ] {
        assert!(
            out.join(f).exists() && listed.contains(f),
            "{f} regenerated"
        );
    }
    let csv = std::fs::read_to_string(out.join("table1.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(master::report::TABLE1_CSV_HEADER));
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        row.len(),
        master::report::TABLE1_CSV_HEADER.split(',').count()
    );
    assert_eq!((row[0], row[1], row[2]), ("tiny", "ours", "1"));
    let monitor = std::fs::read_to_string(out.join("tiny/run-0/monitor.csv")).unwrap();
    assert_eq!(
        monitor.lines().next(),
        Some(master::run::MONITOR_HEADER.join(",").as_str())
    );
    assert!(monitor.lines().count() >= 2, "at least one monitoring row");
    let png = std::fs::read(out.join("figure6.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");

    // replay draws the champion and, with --test, reports its rates on
    // further fresh mazes; the same command twice gives the same line.
    let champion = out.join("tiny/run-0/champion.json");
    let pic = root.join("replay.png");
    let args = [
        "replay",
        champion.to_str().unwrap(),
        "--mazes",
        "2",
        "--test",
        "30",
        "--out",
        pic.to_str().unwrap(),
    ];
    let said = run_ok(&args);
    let line = said
        .lines()
        .find(|l| l.starts_with("test on 30 fresh stochastic mazes (seed 7): success "))
        .unwrap_or_else(|| panic!("no test line in {said:?}"));
    assert!(line.contains("stay ") && line.contains("direct ") && line.contains("fitness "));
    assert_eq!(
        run_ok(&args).lines().find(|l| l.starts_with("test on")),
        Some(line)
    );
    assert_eq!(&std::fs::read(&pic).unwrap()[1..4], b"PNG");
    let _ = std::fs::remove_dir_all(&root);
}
