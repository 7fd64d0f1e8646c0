//! A run does not depend on the CPU variant of the C library: the real
//! `master` binary run in-process, run again with glibc told to ignore the
//! CPU's FMA, AVX2 and AVX-512 (so that glibc picks its SSE2 `sin`, `cos`,
//! `exp`, `log`, `pow`), and run with the master as usual but its worker so
//! restricted (a cluster of mixed machines) writes byte-identical files.
//!
//! Before `common::math` (std's `sin_cos`, i.e. glibc's), the restricted run
//! of this test's experiment differed from generation 30 on. Where the C
//! library is not glibc the variable is ignored and the runs are simply
//! repeated.

use std::path::{Path, PathBuf};
use std::process::Command;

use integration::WorkerProc;

const MASTER: &str = env!("CARGO_BIN_EXE_it-master");
const WORKER: &str = env!("CARGO_BIN_EXE_it-worker");

/// glibc's tunable that hides CPU features from its function selection
/// (the `_Usable` names for glibc before 2.33, the plain ones after).
const NO_FMA: &str =
    "glibc.cpu.hwcaps=-AVX2_Usable,-FMA_Usable,-AVX512F_Usable,-AVX2,-FMA,-AVX512F";

const FILES: &[&str] = &["generations.csv", "monitor.csv", "champion.json"];

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("it-platform-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `master run` of the default preset at 3,000 evaluations (the full
/// 16 × 200-step epochs, so robots turn and collide), in `out`.
fn run(out: &Path, glibc_tunables: Option<&str>, workers: &[String]) -> Vec<Vec<u8>> {
    let mut c = Command::new(MASTER);
    c.args(["run", "--budget", "3000", "--out", out.to_str().unwrap()])
        .env("RUST_LOG", "error")
        .env_remove("GLIBC_TUNABLES");
    if let Some(t) = glibc_tunables {
        c.env("GLIBC_TUNABLES", t);
    }
    if !workers.is_empty() {
        c.args(["--workers", &workers.join(","), "--worker-wait", "20"]);
    }
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    FILES
        .iter()
        .map(|f| {
            let p = out.join("esn-fi-vickrey/run-0").join(f);
            std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        })
        .collect()
}

fn assert_same(a: &[Vec<u8>], b: &[Vec<u8>], what: &str) {
    for (name, (x, y)) in FILES.iter().zip(a.iter().zip(b)) {
        assert!(x == y, "{name} differs: {what}");
    }
}

#[test]
fn runs_are_identical_whatever_libm_variant_the_cpu_selects() {
    let root = scratch("libm");
    let reference = run(&root.join("plain"), None, &[]);
    let restricted = run(&root.join("no-fma"), Some(NO_FMA), &[]);
    assert_same(
        &reference,
        &restricted,
        "glibc without FMA/AVX2, in-process",
    );

    let mut worker = Command::new(WORKER);
    worker.env("GLIBC_TUNABLES", NO_FMA);
    let w = WorkerProc::start_command(worker, &["--threads", "1"]);
    let mixed = run(&root.join("mixed"), None, &[w.name()]);
    assert_same(
        &reference,
        &mixed,
        "master as usual, worker without FMA/AVX2",
    );
    let _ = std::fs::remove_dir_all(&root);
}
