//! A real cluster under docker-compose: build the images, start two workers
//! and a master from `deploy/docker-compose.yml` on a private network (a
//! compose project unique to this test run), `docker kill` one worker
//! mid-run, and check that the run completes with result files
//! byte-identical to an in-process run of the same configuration on the
//! host. Where no Docker engine answers (`docker info` fails) the test says
//! SKIPPED and passes. Containers, networks and volumes are removed even when
//! the test fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use deploy::{cluster_binaries, deploy_dir, run};

/// The experiment: the paper's best preset, shortened (about 9 s in-process
/// here, 105 generations, so that a worker is killed well before the end);
/// monitoring every 500 evaluations so that `monitor.csv` has rows.
const CONFIG: &str = r#"name = "compose-test"
description = "esn-fi-vickrey, shortened for the compose test"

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
# Long enough (about 20 s on 2 cores) that a worker can be killed mid-run.
budget = 16000
runs = 1
seed = 3
monitor_every = 2000
test_epochs = 20
final_test_epochs = 50
"#;

/// The files that must not depend on where the evaluations ran.
const COMPARED: [&str; 3] = ["generations.csv", "monitor.csv", "champion.json"];

/// Upper bound on each wait; generous for a 2-core machine under load.
const WAIT: Duration = Duration::from_secs(240);

fn skip_reason() -> Option<String> {
    if std::env::var_os("TOLMAN_SKIP_DOCKER").is_some() {
        return Some("TOLMAN_SKIP_DOCKER is set".into());
    }
    match Command::new("docker").arg("info").output() {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            return Some(format!(
                "`docker info` failed: {}",
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .next()
                    .unwrap_or("")
            ))
        }
        Err(e) => return Some(format!("no docker command: {e}")),
    }
    match Command::new("docker-compose").arg("version").output() {
        Ok(o) if o.status.success() => None,
        _ => Some("a Docker engine answers, but `docker-compose` does not run".into()),
    }
}

fn text(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// A scratch folder removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(tag);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create a scratch folder");
        Scratch(dir)
    }

    /// Writes a file readable by the containers' user (65532).
    fn file(&self, name: &str, contents: &str) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let path = self.0.join(name);
        std::fs::write(&path, contents).expect("write a scratch file");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).expect("chmod");
        path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// One compose project; `down -v` on drop, whatever happened.
struct Project {
    name: String,
    files: Vec<PathBuf>,
    token: PathBuf,
}

impl Project {
    fn compose(&self) -> Command {
        let mut cmd = Command::new("docker-compose");
        cmd.arg("-p").arg(&self.name);
        for f in &self.files {
            cmd.arg("-f").arg(f);
        }
        cmd.env("TOLMAN_TOKEN_FILE", &self.token);
        cmd
    }

    fn container_ids(&self, service: &str) -> Vec<String> {
        let out = run(self.compose().args(["ps", "-q", service])).expect("docker-compose ps");
        text(&out).lines().map(str::to_string).collect()
    }

    fn logs(&self) -> String {
        match self
            .compose()
            .args(["logs", "--no-color", "--tail", "60"])
            .output()
        {
            Ok(o) => String::from_utf8_lossy(&o.stdout).into_owned(),
            Err(e) => format!("(no logs: {e})"),
        }
    }
}

impl Drop for Project {
    fn drop(&mut self) {
        let down = self
            .compose()
            .args(["down", "--volumes", "--remove-orphans", "--timeout", "5"])
            .output();
        if let Ok(o) = down {
            if !o.status.success() {
                eprintln!(
                    "docker-compose down: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
        }
    }
}

fn inspect(id: &str, format: &str) -> String {
    match Command::new("docker")
        .args(["inspect", "-f", format, id])
        .output()
    {
        Ok(o) if o.status.success() => text(&o),
        _ => String::new(),
    }
}

/// Reads a file from a (running or stopped) container, if it is there.
fn read_from_container(id: &str, path: &str) -> Option<Vec<u8>> {
    let o = Command::new("docker")
        .args(["cp", &format!("{id}:{path}"), "-"])
        .output()
        .ok()?;
    if !o.status.success() {
        return None;
    }
    // `docker cp ... -` writes a tar stream holding the one file.
    let dir = std::env::temp_dir().join(format!("tolman-cp-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let tar = dir.join("f.tar");
    std::fs::write(&tar, &o.stdout).ok()?;
    run(Command::new("tar").arg("-xf").arg(&tar).arg("-C").arg(&dir)).ok()?;
    let name = Path::new(path).file_name()?;
    let bytes = std::fs::read(dir.join(name)).ok();
    let _ = std::fs::remove_dir_all(&dir);
    bytes
}

fn line_count(bytes: &[u8]) -> usize {
    bytes.iter().filter(|&&b| b == b'\n').count()
}

fn random_token() -> String {
    use std::io::Read;
    let mut buf = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut buf))
        .expect("16 random bytes from /dev/urandom");
    buf.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn compose_cluster_survives_a_killed_worker_and_matches_the_in_process_run() {
    if let Some(reason) = skip_reason() {
        println!("SKIPPED compose cluster test: {reason}");
        eprintln!("SKIPPED compose cluster test: {reason}");
        return;
    }
    let started = Instant::now();
    let Some(bin) = cluster_binaries("compose cluster test").expect("build master and worker")
    else {
        return;
    };
    let build = run(Command::new("bash")
        .arg(deploy_dir().join("build-images.sh"))
        .arg("--no-cargo")
        .env("TOLMAN_BIN_DIR", &bin))
    .expect("deploy/build-images.sh");
    eprintln!("{}", String::from_utf8_lossy(&build.stdout).trim());
    eprintln!("binaries and images ready after {:.0?}", started.elapsed());

    let unique = format!(
        "{}{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0)
    );
    let scratch = Scratch::new(&format!("tolman-compose-{unique}"));
    let token = scratch.file("worker-token", &random_token());
    let config = scratch.file("compose-test.toml", CONFIG);
    let override_file = scratch.file(
        "override.yml",
        &format!(
            "services:\n  master:\n    volumes:\n      - {}:/config/compose-test.toml:ro\n    \
             command: [run, --config, /config/compose-test.toml, --out, /results, \
             --workers, 'worker:50051', --token-file, /run/secrets/worker_token, \
             --worker-wait, '120']\n",
            config.display()
        ),
    );
    let project = Project {
        name: format!("tolmantest{unique}"),
        files: vec![deploy_dir().join("docker-compose.yml"), override_file],
        token,
    };

    // Two workers and the master (which waits until both are healthy).
    run(project.compose().args(["up", "-d", "--scale", "worker=2"]))
        .unwrap_or_else(|e| panic!("docker-compose up: {e}\n{}", project.logs()));
    eprintln!("compose project up after {:.0?}", started.elapsed());
    let workers = project.container_ids("worker");
    assert_eq!(workers.len(), 2, "two worker replicas");
    let master = project.container_ids("master");
    assert_eq!(master.len(), 1, "one master");
    let master = master[0].clone();
    for w in &workers {
        assert_eq!(
            inspect(w, "{{.Config.User}}"),
            "65532:65532",
            "workers run as non-root"
        );
    }

    // Mid-run: once the master has written some generations, kill a worker.
    let generations = "/results/compose-test/run-0/generations.csv";
    let deadline = Instant::now() + WAIT;
    let lines_at_kill = loop {
        assert!(
            Instant::now() < deadline,
            "no generation within {WAIT:?}\n{}",
            project.logs()
        );
        let running = inspect(&master, "{{.State.Running}}") == "true";
        assert!(
            running,
            "the master ended before a worker was killed\n{}",
            project.logs()
        );
        if let Some(bytes) = read_from_container(&master, generations) {
            // A header and at least two generations.
            if line_count(&bytes) >= 3 {
                break line_count(&bytes);
            }
        }
        std::thread::sleep(Duration::from_millis(300));
    };
    run(Command::new("docker").args(["kill", &workers[0]])).expect("docker kill a worker");
    eprintln!(
        "killed worker {} with {lines_at_kill} lines of generations.csv written",
        &workers[0][..12]
    );

    // The run completes on the surviving worker.
    let deadline = Instant::now() + WAIT;
    while inspect(&master, "{{.State.Running}}") == "true" {
        assert!(
            Instant::now() < deadline,
            "the master did not finish within {WAIT:?}\n{}",
            project.logs()
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    let code = inspect(&master, "{{.State.ExitCode}}");
    assert_eq!(code, "0", "the master failed\n{}", project.logs());
    let cluster_dir = scratch.0.join("cluster");
    run(Command::new("docker")
        .args(["cp", &format!("{master}:/results/compose-test/run-0")])
        .arg(&cluster_dir))
    .expect("docker cp the results");
    let final_lines =
        line_count(&std::fs::read(cluster_dir.join("generations.csv")).expect("generations.csv"));
    assert!(
        final_lines > lines_at_kill,
        "the worker was killed before the run's end ({lines_at_kill} of {final_lines} lines)"
    );

    // The same configuration in-process on the host.
    eprintln!("cluster run finished after {:.0?}", started.elapsed());
    let host_out = scratch.0.join("host");
    run(Command::new(bin.join("master"))
        .args(["run", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&host_out))
    .expect("in-process master run");
    for name in COMPARED {
        let a =
            std::fs::read(cluster_dir.join(name)).unwrap_or_else(|e| panic!("cluster {name}: {e}"));
        let b = std::fs::read(host_out.join("compose-test/run-0").join(name))
            .unwrap_or_else(|e| panic!("host {name}: {e}"));
        assert!(!a.is_empty(), "{name} is empty");
        assert!(
            a == b,
            "{name} differs between the compose cluster and the in-process run"
        );
    }
    eprintln!(
        "compose cluster: {final_lines} lines of generations.csv, {} files identical to in-process, {:.0?} in all",
        COMPARED.len(),
        started.elapsed()
    );
    drop(project);
}
