//! `priormap eval` against evo (PyPI `evo`, in the tests' Python environment) on evo's own
//! test trajectories: ATE and RPE agree within 1e-6 relative, with and without
//! SE(3) alignment, for TUM (associated by time) and KITTI (by frame) files.

use crate::support;

use std::path::{Path, PathBuf};
use std::process::Command;

/// The evo statistics of `gt` and `est`, through evo's Python API (the same defaults as
/// `evo_ape` / `evo_rpe`: 0.01 s association, translation part, RPE over consecutive frames).
const EVO: &str = r#"
import json, sys
from evo.tools import file_interface
from evo.core import sync, metrics
fmt, gt, est, align = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "1"
if fmt == "tum":
    ref, e = file_interface.read_tum_trajectory_file(gt), file_interface.read_tum_trajectory_file(est)
    ref, e = sync.associate_trajectories(ref, e, max_diff=0.01)
else:
    ref, e = file_interface.read_kitti_poses_file(gt), file_interface.read_kitti_poses_file(est)
if align:
    e.align(ref, correct_scale=False)
ape = metrics.APE(metrics.PoseRelation.translation_part)
ape.process_data((ref, e))
rpe = metrics.RPE(metrics.PoseRelation.translation_part, 1, metrics.Unit.frames, all_pairs=False)
rpe.process_data((ref, e))
print(json.dumps({"ape": ape.get_all_statistics(), "rpe": rpe.get_all_statistics()}))
"#;

fn data() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/evo/test/data");
    if dir.exists() {
        Some(dir)
    } else {
        println!("skipped: {} is absent", dir.display());
        None
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * b.abs().max(1e-9)
}

#[test]
fn ate_and_rpe_equal_what_evo_reports() {
    let Some(dir) = data() else {
        return;
    };
    let Some(python) = support::python_with("import evo.core.metrics") else {
        return;
    };
    let cases = [
        (
            "tum",
            "freiburg1_xyz-groundtruth.txt",
            "freiburg1_xyz-rgbdslam.txt",
        ),
        ("kitti", "KITTI_00_gt.txt", "KITTI_00_ORB.txt"),
    ];
    for (format, gt, est) in cases {
        for align in [false, true] {
            let (gt, est) = (dir.join(gt), dir.join(est));
            let evo = Command::new(&python)
                .args(["-c", EVO, format])
                .args([&gt, &est])
                .arg(if align { "1" } else { "0" })
                .output()
                .unwrap();
            assert!(
                evo.status.success(),
                "{}",
                String::from_utf8_lossy(&evo.stderr)
            );
            let evo: serde_json::Value = serde_json::from_slice(&evo.stdout).unwrap();
            let ours = priormap_eval(&gt, &est, format, align);
            for (ours_key, evo_key) in [("ate", "ape"), ("rpe", "rpe")] {
                for stat in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
                    let mine_key = if stat == "sse" {
                        stat.to_string()
                    } else {
                        format!("{stat}_m")
                    };
                    let (a, b) = (
                        ours[ours_key][&mine_key].as_f64().unwrap(),
                        evo[evo_key][stat].as_f64().unwrap(),
                    );
                    assert!(
                        close(a, b) || stat == "min" && (a - b).abs() < 1e-7,
                        "{format} align {align} {ours_key}.{stat}: {a} vs evo {b}"
                    );
                }
            }
            println!(
                "{format} align {align}: ATE {:.6} m, RPE {:.6} m (evo {:.6}, {:.6})",
                ours["ate"]["rmse_m"],
                ours["rpe"]["rmse_m"],
                evo["ape"]["rmse"],
                evo["rpe"]["rmse"]
            );
        }
    }
}

fn priormap_eval(gt: &Path, est: &Path, format: &str, align: bool) -> serde_json::Value {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_priormap"));
    cmd.args(["eval", "--format", format, "--json", "--gt"])
        .arg(gt)
        .arg("--est")
        .arg(est);
    if align {
        cmd.arg("--align");
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_safety_table_and_recall_add_up_and_bad_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt.tum");
    let est = dir.path().join("est.tum");
    let line = |t: f64, x: f64| format!("{t:.3} {x} 0 0 0 0 0 1\n");
    let gt_text: String = (0..10).map(|k| line(k as f64, k as f64)).collect();
    // Errors of 0, 0.1, …, 0.9 m along y become 0.0–0.9 m position errors.
    let est_text: String = (0..10)
        .map(|k| {
            format!(
                "{:.3} {} {} 0 0 0 0 1\n",
                k as f64,
                k as f64,
                k as f64 * 0.15
            )
        })
        .collect();
    std::fs::write(&gt, gt_text).unwrap();
    std::fs::write(&est, est_text).unwrap();
    let v = priormap_eval(&gt, &est, "tum", false);
    let s = &v["safety"];
    let total = s["safe_under_0_65_m"].as_f64().unwrap()
        + s["minor_risk_0_65_to_1_m"].as_f64().unwrap()
        + s["major_risk_over_1_m"].as_f64().unwrap();
    assert!((total - 1.0).abs() < 1e-12);
    // 0, 0.15, …, 1.35 m: five under 0.65 m, two to 1 m, three beyond.
    assert!(
        (s["safe_under_0_65_m"].as_f64().unwrap() - 0.5).abs() < 1e-12,
        "{s}"
    );
    assert!(
        (s["major_risk_over_1_m"].as_f64().unwrap() - 0.3).abs() < 1e-12,
        "{s}"
    );
    assert_eq!(v["recall_m"][0]["within_m"], 0.25);
    std::fs::write(&est, "0.0 1 2 3\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args(["eval", "--gt"])
        .arg(&gt)
        .arg("--est")
        .arg(&est)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && e.contains("est.tum") && e.contains("line 1"),
        "{e}"
    );
}
