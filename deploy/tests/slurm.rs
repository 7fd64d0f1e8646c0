//! The Slurm batch script `deploy/slurm/tolman.sbatch`: it parses
//! (`bash -n`), passes shellcheck (where installed; SKIPPED otherwise), uses
//! only flags the binaries have, and runs end to end under stand-in `srun`
//! and `scontrol` (one node, this host): a real worker started through
//! "srun", a real master given the host list, results identical to an
//! in-process run.

use std::path::{Path, PathBuf};
use std::process::Command;

use deploy::{cluster_binaries, deploy_dir, help_flags, long_flags, read_text, run};

fn script_path() -> PathBuf {
    deploy_dir().join("slurm/tolman.sbatch")
}

/// The arguments after each call of `"$bin/<program>"` (continuation lines
/// joined, comments skipped), with `prefix` words dropped.
fn invocations(script: &str, program: &str, prefix: &str) -> Vec<String> {
    let joined = script.replace("\\\n", " ");
    let call = format!("\"$bin/{program}\"{prefix}");
    joined
        .lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| {
            l.split_once(call.as_str())
                .map(|(_, rest)| rest.to_string())
        })
        .collect()
}

#[test]
fn the_script_parses_with_bash_n() {
    run(Command::new("bash").arg("-n").arg(script_path())).expect("bash -n accepts the script");
}

#[test]
fn the_scripts_pass_shellcheck() {
    if Command::new("shellcheck")
        .arg("--version")
        .output()
        .is_err()
    {
        println!("SKIPPED shellcheck: not installed (Debian package `shellcheck`)");
        eprintln!("SKIPPED shellcheck: not installed (Debian package `shellcheck`)");
        return;
    }
    let mut scripts = vec![script_path(), deploy_dir().join("build-images.sh")];
    let setup = deploy_dir().join("slurm/ci-setup.sh");
    if setup.exists() {
        scripts.push(setup);
    }
    for s in scripts {
        run(Command::new("shellcheck").arg(&s))
            .unwrap_or_else(|e| panic!("shellcheck {}: {e}", s.display()));
    }
}

#[test]
fn every_flag_the_script_passes_exists_in_the_binaries() {
    let script = read_text(&script_path()).expect("the script");
    let Some(bin) = cluster_binaries("flags of the Slurm script").expect("master and worker build")
    else {
        return;
    };
    for (program, prefix, help_args) in [
        ("worker", "", &[][..]),
        ("worker-health", "", &[][..]),
        ("master", " run", &["run"][..]),
    ] {
        let calls = invocations(&script, program, prefix);
        assert!(
            !calls.is_empty(),
            "the script never calls {program}{prefix}"
        );
        let known = help_flags(&bin.join(program), help_args).expect("--help");
        for call in calls {
            for flag in long_flags(&call) {
                assert!(
                    known.contains(&flag),
                    "{program}{prefix} has no {flag} ({call})"
                );
            }
        }
    }
}

/// A stand-in for `srun` (drops its own options, runs the program once:
/// a one-node allocation) and for `scontrol show hostnames LIST`.
fn fake_slurm(dir: &Path) {
    use std::os::unix::fs::PermissionsExt;
    let srun = "#!/usr/bin/env bash\n\
        while [ $# -gt 0 ] && [ \"${1#--}\" != \"$1\" ]; do shift; done\n\
        exec \"$@\"\n";
    let scontrol = "#!/usr/bin/env bash\n\
        [ \"$1 $2\" = 'show hostnames' ] || { echo \"fake scontrol: $*\" >&2; exit 1; }\n\
        tr ',' '\\n' <<<\"$3\"\n";
    for (name, body) in [("srun", srun), ("scontrol", scontrol)] {
        let p = dir.join(name);
        std::fs::write(&p, body).expect("write a stand-in");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
}

const CONFIG: &str = r#"name = "slurm-test"
[experiment.fitness]
kind = "f_i"
vickrey = true
[experiment.controller]
kind = "esn"
n = 100
[optimizer]
kind = "cma"
sigma0 = 0.05
[run]
budget = 600
seed = 3
monitor_every = 200
test_epochs = 20
final_test_epochs = 50
"#;

#[test]
fn the_script_runs_a_worker_and_the_master_under_stand_in_slurm() {
    let Some(bin) =
        cluster_binaries("the Slurm script under stand-in Slurm").expect("master and worker build")
    else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("tolman-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("path")).expect("scratch folder");
    fake_slurm(&dir.join("path"));
    let token = dir.join("token");
    std::fs::write(&token, "slurm-test-token\n").expect("token");
    let config = dir.join("slurm-test.toml");
    std::fs::write(&config, CONFIG).expect("config");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let path = format!(
        "{}:{}",
        dir.join("path").display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = run(Command::new("bash")
        .arg(script_path())
        .arg("--config")
        .arg(&config)
        .env("PATH", path)
        .env("SLURM_JOB_ID", "4242")
        .env("SLURM_JOB_NODELIST", "localhost")
        .env("TOLMAN_BIN", &bin)
        .env("TOLMAN_TOKEN_FILE", &token)
        .env("TOLMAN_PORT", port.to_string())
        .env("TOLMAN_OUT", dir.join("cluster"))
        .env("TOLMAN_WAIT", "60"))
    .expect("the batch script under stand-in Slurm");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!("workers localhost:{port}")),
        "the host list reached the master: {stdout}"
    );
    run(Command::new(bin.join("master"))
        .args(["run", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.join("host")))
    .expect("the in-process run");
    for name in ["generations.csv", "monitor.csv", "champion.json"] {
        let a = std::fs::read(dir.join("cluster/slurm-test/run-0").join(name))
            .unwrap_or_else(|e| panic!("cluster {name}: {e}"));
        let b = std::fs::read(dir.join("host/slurm-test/run-0").join(name))
            .unwrap_or_else(|e| panic!("host {name}: {e}"));
        assert!(
            !a.is_empty() && a == b,
            "{name}: worker via the script != in-process"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Whether a Slurm cluster answers here with an idle node (as the one
/// `deploy/slurm/ci-setup.sh` starts).
fn slurm_idle_node() -> Option<String> {
    let out = Command::new("sinfo")
        .args(["-h", "-N", "-o", "%N %T"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_suffix(" idle").map(str::to_string))
}

#[test]
fn the_script_runs_for_real_under_sbatch() {
    let Some(node) = slurm_idle_node() else {
        println!("SKIPPED real sbatch run: no Slurm node answers idle (`sinfo`); deploy/slurm/ci-setup.sh starts one");
        eprintln!("SKIPPED real sbatch run: no Slurm node answers idle (`sinfo`)");
        return;
    };
    let Some(bin) = cluster_binaries("the real sbatch run").expect("master and worker build")
    else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("tolman-sbatch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    let token = dir.join("token");
    std::fs::write(&token, "sbatch-test-token\n").expect("token");
    let config = dir.join("slurm-test.toml");
    std::fs::write(&config, CONFIG).expect("config");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let log = dir.join("job.out");
    let name = format!("tolman-test-{}", std::process::id());
    let submitted = Command::new("timeout")
        .arg("300")
        .arg("sbatch")
        .arg("--wait")
        .arg("--nodes=1")
        .arg(format!("--job-name={name}"))
        .arg(format!("--output={}", log.display()))
        .arg(format!("--chdir={}", dir.display()))
        .arg(script_path())
        .arg("--config")
        .arg(&config)
        .env("TOLMAN_BIN", &bin)
        .env("TOLMAN_TOKEN_FILE", &token)
        .env("TOLMAN_PORT", port.to_string())
        .env("TOLMAN_OUT", dir.join("cluster"))
        .env("TOLMAN_WAIT", "60")
        .output()
        .expect("sbatch runs");
    let job_log = std::fs::read_to_string(&log).unwrap_or_default();
    if !submitted.status.success() {
        let _ = Command::new("scancel")
            .arg(format!("--name={name}"))
            .status();
        panic!(
            "sbatch --wait failed ({}): {}\njob output:\n{job_log}",
            submitted.status,
            String::from_utf8_lossy(&submitted.stderr)
        );
    }
    assert!(
        job_log.contains(&format!("workers {node}:{port}")),
        "the master got the allocation's host list: {job_log}"
    );
    run(Command::new(bin.join("master"))
        .args(["run", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.join("host")))
    .expect("the in-process run");
    for file in ["generations.csv", "monitor.csv", "champion.json"] {
        let a = std::fs::read(dir.join("cluster/slurm-test/run-0").join(file))
            .unwrap_or_else(|e| panic!("sbatch {file}: {e}\njob output:\n{job_log}"));
        let b = std::fs::read(dir.join("host/slurm-test/run-0").join(file))
            .unwrap_or_else(|e| panic!("host {file}: {e}"));
        assert!(!a.is_empty() && a == b, "{file}: sbatch run != in-process");
    }
    eprintln!("sbatch on {node}: results identical to the in-process run");
    let _ = std::fs::remove_dir_all(&dir);
}
