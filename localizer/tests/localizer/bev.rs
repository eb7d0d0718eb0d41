//! Bird's-eye matching: branch and bound finds what exhaustive search finds, on many random
//! patches; the estimate lands on the true pose and is honest when the patch says nothing.

use priormap_localizer::bev::grid::LabelGrid;
use priormap_localizer::bev::patch::{BevPatch, PatchCell};
use priormap_localizer::bev::search::{SearchWindow, Searcher};
use priormap_localizer::bev::{localize_bev, BevConfig};
use priormap_localizer::estimate::Status;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A street-like random grid: blocks of 0.5–3 m of random classes over road.
fn random_grid(rng: &mut ChaCha8Rng, side_m: f64) -> LabelGrid {
    let cell = 0.1;
    let n = (side_m / cell) as usize;
    let mut class = vec![1u8; n * n];
    for _ in 0..(n * n / 400) {
        let (x0, y0) = (rng.random_range(0..n), rng.random_range(0..n));
        let (w, h) = (rng.random_range(5..30), rng.random_range(5..30));
        let c = [2u8, 3, 4, 6, 9, 11, 13][rng.random_range(0..7)];
        for y in y0..(y0 + h).min(n) {
            for x in x0..(x0 + w).min(n) {
                class[y * n + x] = c;
            }
        }
    }
    LabelGrid {
        origin_xy_m: [-side_m / 2.0, -side_m / 2.0],
        cell_m: cell,
        width: n,
        height: n,
        class,
    }
}

/// What a camera at (x, y, yaw) would see of `grid`: the cells of a 70° wedge out to
/// `range_m`, with `noise` of them relabelled.
fn patch_at(
    grid: &LabelGrid,
    xy: [f64; 2],
    yaw: f64,
    range_m: f64,
    noise: f64,
    rng: &mut ChaCha8Rng,
) -> BevPatch {
    let cell = grid.cell_m;
    let r = (range_m / cell) as i64;
    let mut cells = Vec::new();
    for iy in -r..=r {
        for ix in 0..=r {
            let (x, y) = ((ix as f64 + 0.5) * cell, (iy as f64 + 0.5) * cell);
            if x * x + y * y > range_m * range_m || y.atan2(x).abs() > 35f64.to_radians() {
                continue;
            }
            let (s, c) = yaw.sin_cos();
            let p = [xy[0] + c * x - s * y, xy[1] + s * x + c * y];
            let Some((gx, gy)) = grid.cell_of(p) else {
                continue;
            };
            let mut class = grid.class[gy * grid.width + gx];
            if rng.random_bool(noise) {
                class = [1u8, 2, 3, 9][rng.random_range(0..4)];
            }
            cells.push(PatchCell {
                x_m: x as f32,
                y_m: y as f32,
                class,
            });
        }
    }
    BevPatch {
        cell_m: cell,
        cells,
    }
}

#[test]
fn branch_and_bound_finds_the_exhaustive_optimum_on_random_patches() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let grid = random_grid(&mut rng, 30.0);
    let searcher = Searcher::new(grid, 6);
    let (mut nodes, mut poses) = (0, 0);
    for trial in 0..16 {
        let xy = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let yaw = rng.random_range(-3.1..3.1);
        let patch = patch_at(searcher.grid(), xy, yaw, 3.0, 0.15, &mut rng);
        // Every other trial searches part of the yaws only, around a wrong guess.
        let window = SearchWindow {
            center_xy_m: [0.0, 0.0],
            half_extent_m: 1.5,
            yaw_center_rad: if trial % 2 == 0 { 0.0 } else { yaw + 0.2 },
            yaw_half_range_rad: if trial % 2 == 0 {
                std::f64::consts::PI
            } else {
                0.5
            },
            yaw_step_rad: 3f64.to_radians(),
        };
        let exhaustive = searcher.exhaustive(&patch, &window, 1);
        let fast = searcher.fast(&patch, &window, None);
        let (e, f) = (exhaustive[0], fast.matches[0]);
        println!(
            "trial {trial}: exhaustive {:.4} at {:?} {:.1}°, fast {:.4} at {:?} {:.1}° ({} nodes vs {} poses)",
            e.score,
            e.xy_m,
            e.yaw_rad.to_degrees(),
            f.score,
            f.xy_m,
            f.yaw_rad.to_degrees(),
            fast.nodes,
            exhaustive.len()
        );
        assert!(e == f || (e.score - f.score).abs() < 1e-12, "trial {trial}");
        // Every pose scoring near the best, as the estimate asks for them: the same poses.
        let keep = e.score - 0.05;
        let near = searcher.fast(&patch, &window, Some(keep)).matches;
        let expected: Vec<_> = exhaustive.iter().filter(|m| m.score >= keep).collect();
        assert_eq!(
            near.len(),
            expected.len(),
            "trial {trial}: poses within 0.05"
        );
        assert!(
            near.iter().zip(&expected).all(|(a, b)| a == *b),
            "trial {trial}"
        );
        nodes += fast.nodes;
        poses += exhaustive.len();
    }
    assert!(
        nodes < poses / 4,
        "the bound prunes: {nodes} nodes for {poses} poses"
    );
}

#[test]
fn the_estimate_lands_on_the_true_pose_and_no_patch_is_no_signal() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let grid = random_grid(&mut rng, 60.0);
    let searcher = Searcher::new(grid, 8);
    let window = SearchWindow {
        center_xy_m: [0.0, 0.0],
        half_extent_m: 10.0,
        yaw_center_rad: 0.0,
        yaw_half_range_rad: std::f64::consts::PI,
        yaw_step_rad: 1f64.to_radians(),
    };
    for _ in 0..3 {
        let xy = [rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0)];
        let yaw = rng.random_range(-3.1..3.1);
        let patch = patch_at(searcher.grid(), xy, yaw, 15.0, 0.1, &mut rng);
        let est = localize_bev(&searcher, &patch, &window, &BevConfig::default());
        let e = ((est.xy_m[0] - xy[0]).powi(2) + (est.xy_m[1] - xy[1]).powi(2)).sqrt();
        let a = (est.yaw_rad - yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        println!(
            "{e:.3} m, {:.2}°, {:?}, score {:.3}",
            a.to_degrees(),
            est.status,
            est.score
        );
        assert!(
            e < 0.15 && a.abs().to_degrees() < 1.0,
            "{e:.3} m, {:.2}°",
            a.to_degrees()
        );
        assert_eq!(est.status, Status::Ok);
    }
    let empty = BevPatch {
        cell_m: 0.1,
        cells: Vec::new(),
    };
    assert_eq!(
        localize_bev(&searcher, &empty, &window, &BevConfig::default()).status,
        Status::NoSignal
    );
}
