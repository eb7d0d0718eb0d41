//! Helpers shared by the command-line tests.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// A Python of the virtual environment of the independent tools the tests compare with
/// (`tests/py/requirements.txt`, made by `tests/py/make_venv.sh` under the test target folder
/// on first use, or ahead of the build by `scripts/test.sh`), checked by running `import`;
/// `None` (with the reason printed) where Python, venv or the package index is not available.
pub fn python_with(import: &str) -> Option<PathBuf> {
    static VENV: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let made = VENV.get_or_init(|| {
        let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("py");
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/make_venv.sh");
        match Command::new(script).arg(&venv).output() {
            Ok(o) if o.status.success() => Ok(venv.join("bin/python")),
            Ok(o) => Err(format!(
                "could not make the Python environment: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            )),
            Err(e) => Err(format!("make_venv.sh did not run: {e}")),
        }
    });
    let python = match made {
        Ok(python) => python,
        Err(why) => {
            println!("skipped: {why}");
            return None;
        }
    };
    match Command::new(python).args(["-c", import]).output() {
        Ok(o) if o.status.success() => Some(python.clone()),
        Ok(o) => {
            println!(
                "skipped: `{import}` failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
            None
        }
        Err(e) => {
            println!("skipped: Python did not run: {e}");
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
