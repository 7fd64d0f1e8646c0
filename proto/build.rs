//! Generates the tonic/prost code for `tolman/v1/evaluator.proto` with a
//! pure-Rust protobuf compiler (protox: no `protoc` needed), writes the file
//! descriptor set for server reflection, and derives the build/simulator
//! fingerprint from the simulator's sources.

use std::path::{Path, PathBuf};

use prost::Message;
use sha2::{Digest, Sha256};

const PROTO: &str = "tolman/v1/evaluator.proto";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    println!("cargo:rerun-if-changed={PROTO}");

    let fds = protox::compile([PROTO], ["."])?;
    std::fs::write(
        out_dir.join("tolman_v1_descriptor.bin"),
        fds.encode_to_vec(),
    )?;
    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds(fds)?;

    // The fingerprint: SHA-256 over the simulator's sources (the `common`
    // crate), the protocol file, the locked versions of the crates that
    // shape its numbers and the target architecture, so that two
    // builds whose simulations could differ never accept each other's work.
    let common = manifest.join("../common");
    let mut files = Vec::new();
    collect_rs(&common.join("src"), &mut files)?;
    files.push(common.join("Cargo.toml"));
    files.push(manifest.join(PROTO));
    files.sort();
    let mut hasher = Sha256::new();
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
        let rel = f.strip_prefix(&manifest).unwrap_or(f);
        hasher.update(rel.to_string_lossy().as_bytes());
        hasher.update([0u8]);
        hasher.update(std::fs::read(f)?);
        hasher.update([0u8]);
    }
    println!("cargo:rerun-if-changed={}", common.join("src").display());
    // The versions of the crates whose numbers the simulation uses (the
    // sin/cos/exp of `libm`, the random streams, the eigenvalue solver), as
    // Cargo.lock pins them: another version may compute other bits.
    let lock = manifest.join("../Cargo.lock");
    println!("cargo:rerun-if-changed={}", lock.display());
    if let Ok(text) = std::fs::read_to_string(&lock) {
        for pin in value_crates(&text) {
            hasher.update(pin.as_bytes());
            hasher.update([0u8]);
        }
    }
    hasher.update(std::env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default());
    let digest = hasher.finalize();
    let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=TOLMAN_SIM_FINGERPRINT=sim-{hex}");
    Ok(())
}

/// `name version` of each locked package among the simulation's
/// value-shaping dependencies, in lock order.
fn value_crates(lock: &str) -> Vec<String> {
    const CRATES: &[&str] = &["libm", "rand", "rand_core", "rand_chacha", "nalgebra"];
    let mut out = Vec::new();
    let mut name: Option<&str> = None;
    for line in lock.lines() {
        if line.starts_with("[[package]]") {
            name = None;
        } else if let Some(v) = line.strip_prefix("name = ") {
            name = Some(v.trim_matches('"'));
        } else if let (Some(n), Some(v)) = (name, line.strip_prefix("version = ")) {
            if CRATES.contains(&n) {
                out.push(format!("{n} {}", v.trim_matches('"')));
            }
        }
    }
    out
}

fn collect_rs(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            collect_rs(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
    Ok(())
}
