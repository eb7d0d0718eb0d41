//! The renderer against its specification: plain drawings one point at a time, the hole
//! filling's rule pixel by pixel, the truncation's bits against the cast.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::scoring_view::labelled_cloud;
use nalgebra::{Translation3, UnitQuaternion};
use priormap_formats::{ClassId, PointCloud};

/// The classes [`fill_holes`] makes of `keys` (rows `pitch` apart behind `margin`).
fn filled(keys: &mut [u32], pitch: usize, margin: usize, w: usize, h: usize) -> Vec<u8> {
    let mut class = Vec::new();
    fill_holes(
        keys,
        pitch,
        margin,
        w,
        h,
        &mut class,
        &mut Default::default(),
    );
    class
}

/// A rendering of `points` (x, y, z, class) seen from the origin looking along +z.
fn image_of(points: &[([f32; 3], u8)]) -> Vec<u8> {
    let cloud = labelled_cloud(
        points.iter().map(|p| p.0).collect(),
        points.iter().map(|p| p.1 as u32).collect(),
    );
    let view = ScoringView::new(&cloud, &crate::scoring_view::ViewConfig::default());
    let camera = Camera::pinhole(32, 24, 100.0, 100.0, 15.5, 11.5);
    let mut out = RenderBuffers::default();
    render(
        &view,
        &camera,
        &Isometry3::identity(),
        &RenderConfig::default(),
        &mut out,
    );
    out.class
}

#[test]
fn a_4k_image_draws_each_point_where_it_projects() {
    // A pole 1 px wide (2 mm points at 5 m, 2000 px focal length) down the lower right
    // of a 3840 × 2160 image, where pixel indices pass 2²² (4.2 million).
    let pole = ClassId::POLE.0;
    let cloud = labelled_cloud(
        (0..745)
            .map(|k| [2.702, 1.2 + k as f32 * 0.002, 5.0])
            .collect(),
        vec![pole as u32; 745],
    );
    let fine = crate::scoring_view::ViewConfig {
        base_spacing_m: 0.002,
        ..Default::default()
    };
    let view = ScoringView::new(&cloud, &fine);
    let camera = Camera::pinhole(3840, 2160, 2000.0, 2000.0, 1919.5, 1079.5);
    let mut out = RenderBuffers::default();
    let cfg = RenderConfig::default();
    render(&view, &camera, &Isometry3::identity(), &cfg, &mut out);
    let drawn: Vec<(usize, usize)> = (0..out.class.len())
        .filter(|&i| out.class[i] == pole)
        .map(|i| (i % 3840, i / 3840))
        .collect();
    // u = 2000 · 2.702 / 5 + 1919.5 = 3000.3; rows 1559.5 to 2155.
    assert!(drawn.len() > 500, "{} pixels drawn", drawn.len());
    assert!(drawn.iter().any(|&(_, v)| v > 2100));
    assert!(drawn.iter().all(|&(u, _)| u == 3000), "{drawn:?}");
}

/// A street-like cloud of `n` points (seeded): ground of three flat classes, walls and
/// poles, 0.5–45 m ahead of the origin along +z (the optical axis), y down.
fn scattered_cloud(n: usize, seed: u64) -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut next = move || rng.random::<f32>();
    let (mut xyz, mut ids) = (Vec::new(), Vec::new());
    for i in 0..n {
        let (x, z) = (next() * 40.0 - 20.0, next() * 45.0 + 0.5);
        let (p, class) = match i % 4 {
            // Ground 1.6 m below the camera, a curb step on the right.
            0 | 1 => {
                let class = [ClassId::ROAD, ClassId::SIDEWALK, ClassId::CROSSWALK][i % 3];
                ([x, if x > 4.0 { 1.45 } else { 1.6 }, z], class)
            }
            2 => (
                [8.0 + next() * 0.2, next() * 9.0 - 7.4, z],
                ClassId::BUILDING,
            ),
            _ => (
                [-3.0 + next() * 0.1, next() * 5.0 - 3.4, 6.0 + next() * 0.1],
                ClassId::POLE,
            ),
        };
        xyz.push(p);
        ids.push(class.0 as u32);
    }
    labelled_cloud(xyz, ids)
}

/// The `k`-th of the poses the scattered clouds are seen from: turned and shifted about the
/// origin, some seeing the curb and the poles close up, some mostly the far ground.
fn scattered_pose(k: usize) -> Isometry3<f64> {
    let turn = UnitQuaternion::from_euler_angles(
        0.05 * (k % 3) as f64,
        0.4 * k as f64 - 2.0,
        0.02 * k as f64,
    );
    Isometry3::from_parts(
        Translation3::new(0.7 * k as f64 - 4.0, 0.1 * (k % 2) as f64, 0.5 * k as f64),
        turn,
    )
}

/// The z-buffer of the chunks `runs` of `view` drawn one point at a time in plain scalar
/// arithmetic, as the renderer is specified: each point's splat the pixel centres in its
/// footprint, the smallest key winning (holes not filled; `u32::MAX` where empty), a point
/// the lens model folds back left out.
fn plain_zbuffer(
    view: &ScoringView,
    camera: &Camera,
    map_from_camera: &Isometry3<f64>,
    cfg: &RenderConfig,
    runs: &[Draw],
) -> Vec<u32> {
    let (w, h) = (camera.width as i64, camera.height as i64);
    let mut keys = vec![u32::MAX; (w * h) as usize];
    let center = map_from_camera.translation.vector - Vector3::from(view.origin);
    let c = [center.x as f32, center.y as f32, center.z as f32];
    let r = map_from_camera.rotation.to_rotation_matrix();
    let axis = |k: usize| [0, 1, 2].map(|i| r.matrix()[(i, k)] as f32);
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (fx, fy) = (camera.fx as f32, camera.fy as f32);
    let (cx, cy) = (camera.cx as f32 + 0.5, camera.cy as f32 + 0.5);
    let distortion = camera.distortion.map(|d| d as f32);
    let pixel = |x: f32| (x.clamp(-SHIFT, SHIFT) + SHIFT).floor() - SHIFT;
    let max_size = (2 * cfg.max_splat_px + 1) as f32;
    let unfolded_r2 = camera.unfolded_r2();
    for run in runs {
        for i in run.start as usize..run.end as usize {
            let rel = [view.x[i] - c[0], view.y[i] - c[1], view.z[i] - c[2]];
            let z = dot(axis(2), rel);
            let inv_z = 1.0 / z;
            let (mut x, mut y) = (dot(axis(0), rel) * inv_z, dot(axis(1), rel) * inv_z);
            // A ray the lens model folds back (past where the distorted radius stops growing
            // with the radius) is not imaged.
            if (x * x + y * y) as f64 > unfolded_r2 {
                continue;
            }
            if camera.is_distorted() {
                (x, y) = distort_f32(&distortion, x, y);
            }
            let sine = (-rel[2] * inv_z).clamp(0.0, 1.0);
            let tall = 1.0 - view.flat[i] as f32 * (1.0 - sine);
            let half_w = 0.5 * (cfg.splat_factor * run.spacing_m * fx * inv_z).min(max_size);
            let half_h = half_w * tall;
            let (xe, ye) = (fx * x + cx, fy * y + cy);
            let (u0, v0) = (pixel(xe - half_w + 0.5), pixel(ye - half_h + 0.5));
            let (u1, v1) = (pixel(xe + half_w - 0.5), pixel(ye + half_h - 0.5));
            if !(z > cfg.near_m && z <= cfg.max_range_m) {
                continue;
            }
            let key = depth_key(z, view.class[i], key_scale(cfg));
            for v in (v0 as i64).max(0)..=(v1 as i64).min(h - 1) {
                for u in (u0 as i64).max(0)..=(u1 as i64).min(w - 1) {
                    let k = &mut keys[(v * w + u) as usize];
                    *k = (*k).min(key);
                }
            }
        }
    }
    keys
}

#[test]
fn the_splats_are_those_drawn_one_point_at_a_time() {
    let view = ScoringView::new(
        &scattered_cloud(40_000, 7),
        &crate::scoring_view::ViewConfig::default(),
    );
    // (Points alone: the patches have their own test.)
    let cfg = RenderConfig {
        patches: false,
        ..RenderConfig::default()
    };
    let pinhole = Camera::pinhole(106, 60, 53.0, 53.0, 52.5, 29.5);
    let distorted = Camera {
        distortion: [-0.1, 0.02, 0.001, -0.002, 0.0],
        ..Camera::pinhole(212, 120, 106.0, 106.0, 105.5, 59.5)
    };
    let mut out = RenderBuffers::default();
    let mut drawn = 0;
    for (k, camera) in [pinhole, distorted].iter().cycle().take(12).enumerate() {
        let pose = scattered_pose(k);
        render(&view, camera, &pose, &cfg, &mut out);
        let expected = plain_zbuffer(&view, camera, &pose, &cfg, &out.runs);
        assert_eq!(out.depth_keys(), expected, "pose {k}");
        drawn += out.points_drawn;
    }
    assert!(drawn > 10_000, "{drawn} points drawn");
}

#[test]
fn holes_close_as_the_rule_says_on_random_images() {
    // Sparse images of random keys: an empty pixel takes its nearest neighbour's key
    // where both pixels of an opposite pair (left and right, above and below, either
    // diagonal) are drawn, twice over.
    let (w, h, margin) = (37usize, 23usize, 2usize);
    let pitch = w + 2 * margin;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut next = move || rng.random::<u32>();
    let once = |image: &[u32]| -> Vec<u32> {
        let at = |u: i64, v: i64| {
            let inside = (0..w as i64).contains(&u) && (0..h as i64).contains(&v);
            if inside {
                image[v as usize * w + u as usize]
            } else {
                u32::MAX
            }
        };
        let mut out = image.to_vec();
        for v in 0..h as i64 {
            for u in 0..w as i64 {
                if at(u, v) != u32::MAX {
                    continue;
                }
                let pairs = [
                    ((-1, 0), (1, 0)),
                    ((0, -1), (0, 1)),
                    ((-1, -1), (1, 1)),
                    ((1, -1), (-1, 1)),
                ];
                let between = pairs.iter().any(|&((a, b), (c, d))| {
                    at(u + a, v + b) != u32::MAX && at(u + c, v + d) != u32::MAX
                });
                if between {
                    let nearest = pairs
                        .iter()
                        .flat_map(|&((a, b), (c, d))| [at(u + a, v + b), at(u + c, v + d)])
                        .min()
                        .unwrap_or(u32::MAX);
                    out[v as usize * w + u as usize] = nearest;
                }
            }
        }
        out
    };
    for density in [0.2, 0.5, 0.8] {
        let image: Vec<u32> = (0..w * h)
            .map(|_| {
                let r = next();
                if (r % 1000) as f64 / 1000.0 < density {
                    (r >> 10) << 8 | r & 0xFF
                } else {
                    u32::MAX
                }
            })
            .collect();
        let mut keys = vec![next(); pitch * (h + 2 * margin)];
        for v in 0..h {
            let row = (v + margin) * pitch + margin;
            keys[row..row + w].copy_from_slice(&image[v * w..(v + 1) * w]);
        }
        let class = filled(&mut keys, pitch, margin, w, h);
        let expected: Vec<u8> = once(&once(&image))
            .iter()
            .map(|&k| {
                if k == u32::MAX {
                    ClassId::UNLABELED.0
                } else {
                    k as u8
                }
            })
            .collect();
        assert_eq!(class, expected, "density {density}");
    }
}

#[test]
fn truncation_from_the_bits_is_the_cast() {
    let edges = [
        0.0,
        0.25,
        0.5,
        0.999_999,
        1.0,
        1.5,
        2.0,
        3.75,
        255.5,
        8_388_607.5,
    ];
    let top = [8_388_608.0, 8_388_609.0, 16_777_214.0, 16_777_215.0];
    let sweep = (0..100_000).map(|i| (i as f32 * 167.77).powf(1.3) % 16_777_215.0);
    for x in edges.into_iter().chain(top).chain(sweep) {
        assert_eq!(truncate_below_2_24(x), x as u32, "{x}");
    }
}

#[test]
fn holes_between_drawn_pixels_close_and_silhouettes_do_not_grow() {
    // A 5 × 3 image behind a margin of 1: its middle row drawn but for the third pixel
    // (between a far class 3 and a near class 4) and the last one (at the image's edge).
    let (w, h, margin, pitch) = (5, 3, 1, 7);
    let mut keys = vec![u32::MAX; pitch * (h + 2 * margin)];
    let row = (1 + margin) * pitch + margin;
    keys[row] = 10 << 8 | 3;
    keys[row + 1] = 10 << 8 | 3;
    keys[row + 3] = 5 << 8 | 4;
    // Splat data in the margin beside the last pixel does not count: outside is empty.
    keys[row + 5] = 5 << 8 | 4;
    let class = filled(&mut keys, pitch, margin, w, h);
    let e = ClassId::UNLABELED.0;
    assert_eq!(
        class,
        [[e; 5], [3, 3, 4, 4, e], [e; 5]].concat(),
        "the hole takes the nearer neighbour's class; nothing grows past an edge"
    );
}

#[test]
fn the_image_does_not_depend_on_the_order_points_are_drawn_in() {
    let (building, curb, pole) = (ClassId::BUILDING.0, ClassId::CURB.0, ClassId::POLE.0);
    // Two points at the same depth whose splats (12 cm, 2.4 px wide) overlap on the
    // centre pixel (the lower class wins there either way), and a nearer one beside them
    // that hides part of a farther one.
    let points = [
        ([-0.02, 0.0, 5.0], curb),
        ([0.03, 0.0, 5.0], building),
        ([0.3, 0.0, 4.0], pole),
        ([0.34, 0.0, 6.0], building),
    ];
    let forward = image_of(&points);
    let mut reversed = points;
    reversed.reverse();
    assert_eq!(forward, image_of(&reversed));
    let centre = 12 * 32 + 16;
    assert_eq!(forward[centre], building.min(curb));
    assert_eq!(
        forward[12 * 32 + 22],
        pole,
        "the nearer point hides the farther"
    );
    assert!(forward.contains(&pole));
}

#[test]
fn culling_keeps_every_point_the_image_shows_under_any_distortion() {
    // Every chunk at the finest level (a level of detail finer than any spacing), drawn
    // without culling, against the rendering with it: the frustum must not cut off what a
    // barrel or pincushion lens shows near the image's edges (the side planes through the
    // corners alone lost up to 7 pixels at k1 = 0.3, and corners widened past a strong barrel
    // model's reach gave planes that lost 183 at k1 = −0.1), and a point of a chunk the
    // frustum cuts, folded back into the image by the model, must not be drawn (252 pixels
    // at k1 = −0.05, from points more than about 69° off the axis).
    let view = ScoringView::new(
        &scattered_cloud(40_000, 9),
        &crate::scoring_view::ViewConfig::default(),
    );
    let cfg = RenderConfig {
        lod_pixels: 1e-6,
        patches: false,
        ..RenderConfig::default()
    };
    let finest = *view.level_spacing_m.last().unwrap();
    let last = crate::scoring_view::MAX_LEVELS - 1;
    let all: Vec<Draw> = view
        .chunks
        .iter()
        .flat_map(|c| {
            [
                [c.start, c.level_end[last]],
                [c.level_end[last], c.covered_end[last]],
            ]
        })
        .map(|[start, end]| Draw {
            start,
            end,
            spacing_m: finest,
            patches: [0; 2],
        })
        .collect();
    let mut out = RenderBuffers::default();
    for k1 in [-0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3, 0.5] {
        let camera = Camera {
            distortion: [k1, 0.0, 0.0, 0.0, 0.0],
            ..Camera::pinhole(212, 120, 106.0, 106.0, 105.5, 59.5)
        };
        for k in 0..12 {
            let pose = scattered_pose(k);
            render(&view, &camera, &pose, &cfg, &mut out);
            let expected = plain_zbuffer(&view, &camera, &pose, &cfg, &all);
            let got = out.depth_keys();
            let differ = got.iter().zip(&expected).filter(|(a, b)| a != b).count();
            let extra = got.iter().zip(&expected).filter(|(a, b)| a < b).count();
            assert_eq!(
                differ, 0,
                "k1 {k1}, pose {k}: {differ} pixels differ, {extra} drawn nearer than they are"
            );
        }
    }
}

/// Ground of three classes in bands across x (road, crosswalk, sidewalk raised 15 cm), its
/// points jittered about two per 10 cm cell, with a few gaps, and a building front beyond
/// it.
fn ground_cloud(seed: u64) -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut xyz, mut ids) = (Vec::new(), Vec::new());
    for j in 0..300 {
        for i in 0..300 {
            for _ in 0..2 {
                let x = (i as f32 + rng.random::<f32>()) * 0.07 - 6.0;
                let y = (j as f32 + rng.random::<f32>()) * 0.07 - 4.0;
                if rng.random::<f32>() < 0.05 {
                    continue;
                }
                let (class, z) = match x {
                    x if x < 1.0 => (ClassId::ROAD, 0.0),
                    x if x < 4.0 => (ClassId::CROSSWALK, 0.005),
                    _ => (ClassId::SIDEWALK, 0.15),
                };
                xyz.push([x, y, z]);
                ids.push(class.0 as u32);
            }
        }
    }
    // A building front 12 m long and 4 m tall beyond the ground, turned 0.3 rad.
    let along = [0.3f32.cos(), 0.3f32.sin()];
    for a in 0..170 {
        for b in 0..57 {
            let (s, z) = (
                (a as f32 + rng.random::<f32>()) * 0.07,
                (b as f32 + rng.random::<f32>()) * 0.07,
            );
            xyz.push([-4.0 + s * along[0], 17.5 + s * along[1], z]);
            ids.push(ClassId::BUILDING.0 as u32);
        }
    }
    labelled_cloud(xyz, ids)
}

/// Of `view`'s `patches`, the nearest that the ray from `origin` along `ray` (view frame)
/// meets within `range_m` of depth `ray` · `axis`: its depth along the optical axis and
/// class; `Err(())` where the ray passes within 2 mm of an edge of one (either answer holds).
fn traced_patch(
    patches: &[crate::scoring_view::Patch],
    origin: [f64; 3],
    ray: [f64; 3],
    range_m: [f64; 2],
) -> Result<Option<(f64, u8)>, ()> {
    let mut nearest: Option<(f64, u8)> = None;
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    for p in patches {
        let [corner, u, v] = [p.corner, p.side_u, p.side_v].map(|w| w.map(f64::from));
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        // origin + t·ray on its plane.
        let per_t = dot(n, ray);
        if per_t.abs() < 1e-12 {
            continue;
        }
        let t = dot(n, std::array::from_fn(|k| corner[k] - origin[k])) / per_t;
        if !(t > range_m[0] && t <= range_m[1]) {
            continue;
        }
        let d: [f64; 3] = std::array::from_fn(|k| origin[k] + t * ray[k] - corner[k]);
        // Metres inside each of its four edges.
        let (lu, lv) = (dot(u, u).sqrt(), dot(v, v).sqrt());
        let (a, b) = (dot(d, u) / lu, dot(d, v) / lv);
        let inside = [a, lu - a, b, lv - b];
        let least = inside.iter().copied().fold(f64::MAX, f64::min);
        if least.abs() < 0.002 {
            return Err(());
        }
        if least > 0.0 && nearest.is_none_or(|(z, _)| t < z) {
            nearest = Some((t, p.class));
        }
    }
    Ok(nearest)
}

#[test]
fn patches_fill_the_pixels_whose_rays_meet_them_at_their_depth() {
    let view = ScoringView::new(
        &ground_cloud(3),
        &crate::scoring_view::ViewConfig::default(),
    );
    assert!(view.patches.len() > 50, "{} patches", view.patches.len());
    let walls = view.patches.iter().filter(|p| p.side_v[2] > 0.1).count();
    assert!(walls > 5, "{walls} patches of the wall");
    let camera = Camera::pinhole(212, 120, 106.0, 106.0, 105.5, 59.5);
    let cfg = RenderConfig::default();
    let (mut checked, mut drawn) = (0, 0);
    // Level and turned views 1.6 m up, and one 0.5 m up looking down steeply, whose near
    // patches the near plane cuts.
    for k in 0..8 {
        let (height_m, pitch) = if k == 7 {
            (0.5, 1.2)
        } else {
            (1.6, 0.15 + 0.05 * k as f64)
        };
        let look =
            UnitQuaternion::from_euler_angles(-std::f64::consts::FRAC_PI_2 - pitch, 0.0, 0.0);
        let turn = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7 * k as f64);
        let roll = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05 * (k % 3) as f64);
        let pose = Isometry3::from_parts(
            Translation3::new(-2.0 + 0.5 * k as f64, 0.3 * k as f64 - 1.0, height_m),
            turn * look * roll,
        );
        // The patches of every chunk, and no points.
        let runs: Vec<Draw> = view
            .chunks
            .iter()
            .map(|c| Draw {
                start: c.start,
                end: c.start,
                spacing_m: 0.1,
                patches: c.patches,
            })
            .collect();
        let mut out = RenderBuffers::default();
        draw(&view, &camera, &pose, &cfg, &runs, &mut out);
        let keys = out.depth_keys();
        let origin: [f64; 3] = std::array::from_fn(|i| pose.translation.vector[i] - view.origin[i]);
        let range = [cfg.near_m as f64, cfg.max_range_m as f64];
        for v in 0..camera.height {
            for u in 0..camera.width {
                let ray_camera = Vector3::new(
                    (u as f64 - camera.cx) / camera.fx,
                    (v as f64 - camera.cy) / camera.fy,
                    1.0,
                );
                let ray = pose.rotation * ray_camera;
                let Ok(expected) = traced_patch(&view.patches, origin, ray.into(), range) else {
                    continue;
                };
                let got = keys[(v * camera.width + u) as usize];
                checked += 1;
                match expected {
                    None => assert_eq!(got, u32::MAX, "pose {k}, pixel ({u}, {v}) drawn"),
                    Some((z, class)) => {
                        drawn += 1;
                        assert_eq!(got & 0xff, class as u32, "pose {k}, pixel ({u}, {v})");
                        let got_z = (got >> 8) as f64 / key_scale(&cfg) as f64;
                        assert!(
                            (got_z - z).abs() < 1e-3,
                            "pose {k}, ({u}, {v}): {got_z} m, not {z}"
                        );
                    }
                }
            }
        }
    }
    assert!(drawn > checked / 2, "{drawn} of {checked} pixels drawn");
}

#[test]
fn patches_and_points_render_the_ground_alike() {
    // The same ground drawn with its patches and as points alone, looking down so that it
    // fills the image: the classes agree on nearly every pixel, and the patches leave no
    // more holes than the points.
    let view = ScoringView::new(
        &ground_cloud(5),
        &crate::scoring_view::ViewConfig::default(),
    );
    let camera = Camera::pinhole(212, 120, 106.0, 106.0, 105.5, 59.5);
    let look = UnitQuaternion::from_euler_angles(-std::f64::consts::FRAC_PI_2 - 0.75, 0.0, 0.0);
    let pose = Isometry3::from_parts(
        Translation3::new(-3.0, 0.0, 1.6),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4) * look,
    );
    let (mut with, mut without) = (RenderBuffers::default(), RenderBuffers::default());
    render(&view, &camera, &pose, &RenderConfig::default(), &mut with);
    let points = RenderConfig {
        patches: false,
        ..RenderConfig::default()
    };
    render(&view, &camera, &pose, &points, &mut without);
    assert!(with.patches_drawn > 20 && without.patches_drawn == 0);
    assert!(with.points_drawn < without.points_drawn / 2);
    let both = with
        .class
        .iter()
        .zip(&without.class)
        .filter(|(a, b)| **a != ClassId::UNLABELED.0 && **b != ClassId::UNLABELED.0)
        .count();
    let same = with
        .class
        .iter()
        .zip(&without.class)
        .filter(|(a, b)| a == b && **a != ClassId::UNLABELED.0)
        .count();
    assert!(
        same as f64 >= 0.97 * both as f64,
        "{same} of {both} pixels agree"
    );
    let holes = |c: &[u8]| c.iter().filter(|&&k| k == ClassId::UNLABELED.0).count();
    assert!(
        holes(&with.class) <= holes(&without.class),
        "{} holes against {}",
        holes(&with.class),
        holes(&without.class)
    );
}
