//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The folder with the shared corpora and peer results: `CORPLEX_SHARED`,
/// else `../shared` beside the repository. Tests that need it fail (never
/// skip) when it is missing.
pub fn shared() -> PathBuf {
    let p = std::env::var_os("CORPLEX_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared"));
    assert!(
        p.join("peers/results").is_dir(),
        "shared data not found at {} (set CORPLEX_SHARED)",
        p.display()
    );
    p
}

/// Run the corplex binary.
pub fn corplex(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_corplex"))
        .args(args)
        .output()
        .expect("run corplex")
}

/// Run `analyze --json -q` and return the parsed corpora array.
pub fn analyze_json(args: &[&str]) -> Vec<serde_json::Value> {
    let mut all = vec!["analyze", "--json", "-q"];
    all.extend_from_slice(args);
    let out = corplex(&all);
    assert!(
        out.status.success(),
        "corplex {:?} failed: {}",
        all,
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    v["corpora"].as_array().expect("corpora array").clone()
}

/// Write a file into a temp dir and return its path.
pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}
