//! Helpers of priormap's end-to-end tests.

use std::path::PathBuf;

/// The shared real-data folder (`../shared/data` beside the repository root).
pub fn shared_data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data")
}

/// The path of `relative` inside the shared data, or `None` (after printing that the calling
/// test is skipped, and why) when it is absent.
pub fn shared_data(relative: &str) -> Option<PathBuf> {
    let path = shared_data_dir().join(relative);
    if path.exists() {
        Some(path)
    } else {
        println!(
            "skipped: {} is absent (the shared real data is not beside this checkout)",
            path.display()
        );
        None
    }
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}
