//! # deploy
//!
//! The cluster's deployment files live beside this crate, and this crate
//! holds what their tests share:
//!
//! - `worker.Dockerfile`, `master.Dockerfile` and `build-images.sh`: images
//!   built `FROM scratch` around the host's binaries, no registry contacted;
//! - `docker-compose.yml`: a master and N workers on one Docker engine;
//! - `k8s/*.yaml`: workers as a Deployment behind a headless Service, the
//!   master as a Job, the token as a Secret;
//! - `slurm/tolman.sbatch`: workers by `srun`, the master in the batch script.
//!
//! The tests: `tests/compose.rs` runs a real master and two workers under
//! docker-compose and kills one mid-run (skipped, visibly, where no Docker
//! engine answers); `tests/manifests.rs` parses every manifest and
//! cross-checks names, ports, images and flags against the compose file and
//! the binaries' real `--help`; `tests/slurm.rs` checks the batch script.
//!
//! ```no_run
//! let dir = deploy::binaries_dir().expect("cargo builds master and worker");
//! let flags = deploy::help_flags(&dir.join("worker"), &[]).expect("worker --help runs");
//! assert!(flags.contains("--listen"));
//! ```

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// Why a deployment check could not run.
#[derive(Debug, thiserror::Error)]
pub enum DeployError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A YAML file did not parse.
    #[error("{path} is not valid YAML: {source}")]
    Yaml {
        path: PathBuf,
        #[source]
        source: serde_yaml::Error,
    },
    /// A command could not start or exited with a failure.
    #[error("`{command}` failed: {detail}")]
    Command { command: String, detail: String },
}

/// The `deploy/` folder of the repository: `CARGO_MANIFEST_DIR` as cargo
/// sets it for the running test, else as it was when this crate was built.
///
/// The run-time value comes first because cargo keeps a test binary built in
/// another checkout that shares the target folder (the same sources give the
/// same binary name): its built-in folder would be the other checkout's, and
/// [`binaries_dir`] would build that checkout's sources into this target.
pub fn deploy_dir() -> PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .filter(|dir| dir.join("docker-compose.yml").is_file())
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

/// The repository's top folder (the workspace root).
pub fn repo_root() -> PathBuf {
    let deploy = deploy_dir();
    deploy.parent().map(Path::to_path_buf).unwrap_or(deploy)
}

/// Reads a file to a string, naming the file on failure.
pub fn read_text(path: &Path) -> Result<String, DeployError> {
    std::fs::read_to_string(path).map_err(|source| DeployError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Every YAML document of a file (`---` separated), empty documents dropped.
pub fn read_yaml_documents(path: &Path) -> Result<Vec<serde_yaml::Value>, DeployError> {
    use serde::Deserialize;
    let text = read_text(path)?;
    let mut docs = Vec::new();
    for doc in serde_yaml::Deserializer::from_str(&text) {
        let value = serde_yaml::Value::deserialize(doc).map_err(|source| DeployError::Yaml {
            path: path.to_path_buf(),
            source,
        })?;
        if !value.is_null() {
            docs.push(value);
        }
    }
    Ok(docs)
}

/// Runs a command to completion; a start failure or a non-zero exit is an
/// error carrying the command line and its stderr.
pub fn run(cmd: &mut Command) -> Result<Output, DeployError> {
    let command = format!("{cmd:?}");
    let out = cmd.output().map_err(|e| DeployError::Command {
        command: command.clone(),
        detail: e.to_string(),
    })?;
    if out.status.success() {
        Ok(out)
    } else {
        Err(DeployError::Command {
            command,
            detail: format!(
                "{}; stderr: {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        })
    }
}

/// The cargo target folder and profile folder this test executable was
/// built in (`<target>/<profile>/deps/<test>`).
fn target_and_profile() -> Result<(PathBuf, String), DeployError> {
    let exe = std::env::current_exe().map_err(|e| DeployError::Command {
        command: "current_exe".into(),
        detail: e.to_string(),
    })?;
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .ok_or_else(|| DeployError::Command {
            command: "current_exe".into(),
            detail: format!("{} is not inside <target>/<profile>/deps", exe.display()),
        })?;
    let target = profile_dir.parent().unwrap_or(profile_dir).to_path_buf();
    let profile = profile_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "debug".into());
    Ok((target, profile))
}

/// The folder holding the `master`, `worker` and `worker-health` binaries of
/// this build, built first (once per test process) by
/// `cargo build --workspace --bins --tests` in the same target folder and
/// profile as the running test, so that the binaries match the tested code.
pub fn binaries_dir() -> Result<PathBuf, DeployError> {
    static BUILT: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    BUILT
        .get_or_init(|| build_binaries().map_err(|e| e.to_string()))
        .clone()
        .map_err(|detail| DeployError::Command {
            command: "cargo build --workspace --bins --tests".into(),
            detail,
        })
}

fn build_binaries() -> Result<PathBuf, DeployError> {
    let (target, profile) = target_and_profile()?;
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(repo_root())
        .env("CARGO_TARGET_DIR", &target)
        // `--workspace --tests` resolves features exactly as
        // `cargo test --workspace` does, so that after it (CI) nothing is
        // rebuilt; `-p master -p worker` alone would unify fewer features
        // and recompile most of the workspace.
        .args(["build", "--workspace", "--bins", "--tests"]);
    match profile.as_str() {
        "debug" => {}
        "release" => {
            cmd.arg("--release");
        }
        other => {
            cmd.args(["--profile", other]);
        }
    }
    run(&mut cmd)?;
    Ok(target.join(profile))
}

/// The binaries folder of [`binaries_dir`] if it holds `master`, `worker`
/// and `worker-health`; `Ok(None)` after printing a visible
/// `SKIPPED <test>` line when the build made no such binary yet (a package
/// that has no binary target builds nothing, without an error).
pub fn cluster_binaries(test: &str) -> Result<Option<PathBuf>, DeployError> {
    let dir = binaries_dir()?;
    for name in ["master", "worker", "worker-health"] {
        if !dir.join(name).is_file() {
            let line = format!(
                "SKIPPED {test}: `cargo build --workspace --bins` made no `{name}` binary in {}",
                dir.display()
            );
            println!("{line}");
            eprintln!("{line}");
            return Ok(None);
        }
    }
    Ok(Some(dir))
}

/// Every `--long-flag` named in a text (a `--help` page, a script line, an
/// argument list); a `--flag=value` counts as `--flag`.
pub fn long_flags(text: &str) -> BTreeSet<String> {
    let mut flags = BTreeSet::new();
    let bytes = text.as_bytes();
    let mut i = 0;
    while let Some(pos) = text[i..].find("--") {
        let start = i + pos;
        let before_ok = start == 0 || !is_flag_char(bytes[start - 1]) && bytes[start - 1] != b'-';
        let mut end = start + 2;
        while end < bytes.len() && is_flag_char(bytes[end]) {
            end += 1;
        }
        if before_ok && end > start + 2 && bytes[start + 2].is_ascii_lowercase() {
            flags.insert(text[start..end].to_string());
        }
        i = end.max(start + 2);
    }
    flags
}

fn is_flag_char(b: u8) -> bool {
    b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-'
}

/// The long flags a binary's `--help` page lists, after the given
/// subcommand words (`&["run"]` for `master run --help`).
pub fn help_flags(binary: &Path, subcommand: &[&str]) -> Result<BTreeSet<String>, DeployError> {
    let out = run(Command::new(binary).args(subcommand).arg("--help"))?;
    Ok(long_flags(&String::from_utf8_lossy(&out.stdout)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_flags_finds_each_flag_once_and_ignores_lookalikes() {
        let text =
            "  --listen <ADDR>  bind here\n  --token-file=F\n--tls-cert F -- x ---y a--b --Z";
        let got: Vec<_> = long_flags(text).into_iter().collect();
        assert_eq!(got, ["--listen", "--tls-cert", "--token-file"]);
    }

    #[test]
    fn yaml_documents_split_on_separators_and_drop_empty_ones() {
        let dir = std::env::temp_dir().join(format!("deploy-yaml-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("two.yaml");
        std::fs::write(&path, "---\na: 1\n---\n---\nb: [2]\n").expect("write");
        let docs = read_yaml_documents(&path).expect("parses");
        assert_eq!(docs.len(), 2);
        assert_eq!(docs[0]["a"].as_i64(), Some(1));
        assert_eq!(docs[1]["b"][0].as_i64(), Some(2));
        std::fs::write(&path, "a: [1\n").expect("write");
        assert!(matches!(
            read_yaml_documents(&path),
            Err(DeployError::Yaml { .. })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
