//! Helpers shared by the command-line tests.
#![allow(dead_code)] // each test file uses a part

use std::path::{Path, PathBuf};
use std::process::Command;

/// A Python virtual environment under the test target folder with `packages` installed (pip),
/// checked by running `import`; `None` (with the reason printed) where Python, venv or the
/// package index is not available.
pub fn python_with(venv_name: &str, import: &str, packages: &[&str]) -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join(venv_name);
    let python = venv.join("bin/python");
    let ready = |p: &Path| {
        Command::new(p)
            .args(["-c", import])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if ready(&python) {
        return Some(python);
    }
    let made = Command::new("python3")
        .args(["-m", "venv", venv.to_str()?])
        .output();
    if !made.is_ok_and(|o| o.status.success()) {
        println!("skipped: python3 -m venv is not available here");
        return None;
    }
    let pip = Command::new(&python)
        .args(["-m", "pip", "install", "--quiet"])
        .args(packages)
        .output();
    match pip {
        Ok(o) if o.status.success() && ready(&python) => Some(python),
        Ok(o) => {
            println!(
                "skipped: could not install {packages:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            None
        }
        Err(e) => {
            println!("skipped: pip did not run: {e}");
            None
        }
    }
}
