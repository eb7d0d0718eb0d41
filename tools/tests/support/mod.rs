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

/// Runs the `priormap` binary with `args`, failing the test (with its stderr) unless it
/// succeeds.
pub fn priormap(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args(args)
        .output()
        .expect("run priormap");
    assert!(
        out.status.success(),
        "priormap {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A Node.js package installed with npm under the test target folder; `None` (with the reason
/// printed) where node, npm or the registry is not available. Returns the folder to run node in.
pub fn node_with(folder: &str, package: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(folder);
    if dir.join("node_modules").join(package).is_dir() {
        return Some(dir);
    }
    std::fs::create_dir_all(&dir).ok()?;
    let npm = Command::new("npm")
        .args(["install", "--silent", "--no-audit", "--no-fund", "--prefix"])
        .arg(&dir)
        .arg(package)
        .output();
    match npm {
        Ok(o) if o.status.success() && dir.join("node_modules").join(package).is_dir() => Some(dir),
        Ok(o) => {
            println!(
                "skipped: npm could not install {package}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            None
        }
        Err(e) => {
            println!("skipped: npm is not available here: {e}");
            None
        }
    }
}

/// `priormap simulate scene --preset PRESET` into `dir/scene`, then `simulate map` of it into
/// `dir/NAME` (with `map_args` added) for each `(NAME, map_args)`; returns the scene folder.
pub fn simulate(dir: &Path, preset: &str, maps: &[(&str, &[&str])]) -> String {
    let scene = dir.join("scene").to_string_lossy().into_owned();
    priormap(&["simulate", "scene", "--preset", preset, "--out", &scene]);
    for (name, extra) in maps {
        let out = dir.join(name).to_string_lossy().into_owned();
        let mut args = vec!["simulate", "map", "--scene", &scene, "--out", &out];
        args.extend_from_slice(extra);
        priormap(&args);
    }
    scene
}
