//! Global 6-DoF localization by frustum-projected particle scoring (the first source
//! system's method): particles drawn around a prior, each rendered and scored by mIoU against
//! the segmentation, then rounds of resampling around the best with shrinking spread; the
//! estimate is the score-weighted mean of the best particles, with their covariance, the best
//! and runner-up scores and a status.

use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::camera::Camera;
use crate::depth_fit::{fit_depth, DepthFit, DepthFitConfig};
use crate::estimate::{angle_diff, map_from_camera, yaw_pitch_roll, Status};
use crate::ground::GroundGrid;
use crate::render::RenderConfig;
use crate::score::{Segmentation, CLASS_SLOTS};
use crate::scorer::{CpuScorer, ParticleScorer};
use crate::scoring_view::ScoringView;

/// Where the camera probably is: GPS position, compass heading, gravity's tilt, its height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// Position in the map frame, metres.
    pub xy_m: [f64; 2],
    /// Its uncertainty per axis (1σ), metres.
    pub sigma_xy_m: f64,
    /// Viewing direction, counter-clockwise from the map's +x axis, radians.
    pub yaw_rad: f64,
    /// Its uncertainty (1σ), radians.
    pub sigma_yaw_rad: f64,
    /// Downward tilt of the viewing direction (from gravity), radians.
    pub pitch_rad: f64,
    /// Roll of the image (from gravity), radians.
    pub roll_rad: f64,
    /// Uncertainty of pitch and roll (1σ), radians.
    pub sigma_tilt_rad: f64,
    /// Camera height above the ground, metres.
    pub camera_height_m: f64,
    /// Its uncertainty (1σ), metres.
    pub sigma_height_m: f64,
}

/// How the search runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ParticleConfig {
    /// Particles of the first round, drawn from the prior.
    pub first_round: usize,
    /// Particles of each later round, drawn around the best so far.
    pub per_round: usize,
    /// Later rounds.
    pub rounds: usize,
    /// Particles the later rounds resample around.
    pub elite: usize,
    /// Spread of the first resampling round: metres, radians (yaw), radians (tilt), metres
    /// (height); each round multiplies it by `shrink`.
    pub spread: [f64; 4],
    /// Factor of the spread from one round to the next. With patches drawn the score peaks
    /// more sharply: at 0.6 over 9 rounds (5 coarse), 86 of 100 wide-avenue frames came
    /// within 30 cm and 3°, the search missing the truth's mode along the view; at 0.7 over
    /// 10 (6 coarse), 91, and 92 and 99 on the t-junction and plain presets.
    pub shrink: f64,
    /// Scoring resolution of the last rounds and the answer, relative to the segmentation
    /// (0.5: half per side). `render.max_splat_px` is the splats' cap at it, and at the
    /// coarser resolutions too. The score pins the position along the view by where the far
    /// kerb and the buildings' feet lie, a pixel or less of a quarter resolution for half a
    /// metre: with the last rounds at a quarter, 91–92% of 100 frames came within 30 cm and
    /// 3° (wide-avenue, t-junction), most of the rest 30–100 cm along the view; with the
    /// last 2 at half, 95%.
    pub scoring_scale: f64,
    /// The coarsest resolution, of the early rounds.
    pub coarse_scale: f64,
    /// The first round and this many resampling rounds score at `coarse_scale`.
    pub coarse_rounds: usize,
    /// The resolution between, of the middle rounds.
    pub mid_scale: f64,
    /// This many resampling rounds after the coarse ones score at `mid_scale`, the rest at
    /// `scoring_scale`.
    pub mid_rounds: usize,
    /// The coarse and middle rounds render the coarsest level of detail whose spacing is at
    /// most this many pixels (the last rounds, `render.lod_pixels`). At 2 they score 1.3
    /// times faster, but a view along a blank building front then settled 1.15 m off, `ok`
    /// (with the last rounds at half resolution and a 2-pixel level of detail in the coarse
    /// rounds alone, 3 of 200 frames came back `ok` more than 30 cm or 3° off).
    pub coarse_lod_pixels: f64,
    /// The renderer.
    pub render: RenderConfig,
    /// Per-class weights of the score (`None`: plain mIoU).
    pub weights: Option<[f64; CLASS_SLOTS]>,
    /// A class counts in the score from this share of the scored pixels (see [`crate::score`]).
    pub min_class_share: f64,
    /// Fewer scored pixels than this share of the image: `no_signal`.
    pub min_labelled_share: f64,
    /// Particles the estimate averages.
    pub estimate_from: usize,
    /// A runner-up this far from the best (metres, or radians of yaw) …
    pub separation: (f64, f64),
    /// … scoring within this of the best makes the answer `ambiguous`.
    pub ambiguity_margin: f64,
    /// Particles scoring within this of the best are plausible poses; their spread is the
    /// covariance. An estimate scoring lower than the best by more than this is `ambiguous`.
    pub plausible_margin: f64,
    /// A plausible spread wider than this (metres, radians of yaw; 1σ) is `ambiguous`. At
    /// 20 cm, 3.2σ lie within a white cane's reach (65 cm). With patches drawn (and the
    /// search's spread shrinking ×0.6 over 9 rounds), over 100 simulated frames on each of
    /// two presets (plain, t-junction), no right `ok` answer was
    /// spread wider than 19.5 cm, and an `ok` one 1.09 m off was spread 25 cm (the limit
    /// was 25 cm: with the ground as points no right answer had spread wider than 24 cm).
    pub max_ok_sigma: (f64, f64),
    /// The neighbourhood check: poses this far from the estimate in eight level directions,
    /// every 45° from straight ahead (metres; the estimate's own angles to start from) …
    pub probe_m: f64,
    /// … each with its angles, height and place across its direction searched by this many
    /// particles; …
    pub probe_particles: usize,
    /// … one that scores within this of the best makes the answer `ambiguous` (the image
    /// does not pin the position to `probe_m`). Over 100 simulated frames on each of two
    /// presets (`priormap bench particles`), 7 of 185 `ok` answers were off by more than
    /// 30 cm or 3° without the check; at 0.02 it made 4 of those 7 `ambiguous`, and 26 of
    /// the 178 right ones; at 0.03, 5 and 63. Later, over 100 frames on each of three
    /// presets (t-junction, plain, wide-avenue): at 0.02, 4 of 234 `ok` answers were off
    /// (0.43–1.01 m, all within 0.027 of the best); at 0.025, 1 of 211 (0.43 m); at 0.028,
    /// none of 187. With patches drawn and the search's spread shrinking by 0.7 over 10
    /// rounds, on the same presets: at 0.025, 1 of 204 (1.01 m, within 0.026, a frame that
    /// scored 0.02 higher 1 m ahead of the truth whatever the renderer); at 0.028, none of
    /// 185.
    pub probe_margin: f64,
    /// A best score below this is `ambiguous`: the map explains too little of the image to
    /// trust the match (right answers score 0.55–0.75 with 10% of the segmentation wrong; a
    /// frame mostly hidden by a truck matched 9 m off at 0.32).
    pub min_ok_score: f64,
    /// Seed of the sampling.
    pub seed: u64,
}

impl Default for ParticleConfig {
    /// 2000 particles from the prior, then 10 rounds of 800 around the best 40, spreads from
    /// 1.5 m / 8° / 1° / 5 cm shrinking ×0.7 each round; the first round and 6 resampling
    /// rounds at an eighth of the segmentation's resolution, the next 2 at a quarter, the
    /// last 2 and the answer at half (levels of detail up to a pixel apart at each; splats
    /// at most 17 px wide); classes weighted up to 0.5% of the scored
    /// pixels; at least 5% of the image labelled; the estimate from the best 20; plausible
    /// poses within 0.03 of the best; ambiguous when a pose 1.5 m or 15° away scores within
    /// 0.02, or the best of 8 × 80 particles 30 cm away scores within 0.028, the plausible
    /// poses spread wider than 20 cm or 3°, the estimate itself scores more than 0.03 below
    /// the best particle, or the best scores under 0.4.
    fn default() -> Self {
        ParticleConfig {
            first_round: 2000,
            per_round: 800,
            rounds: 10,
            elite: 40,
            spread: [1.5, 8f64.to_radians(), 1f64.to_radians(), 0.05],
            shrink: 0.7,
            scoring_scale: 0.5,
            coarse_scale: 0.125,
            coarse_rounds: 6,
            mid_scale: 0.25,
            mid_rounds: 2,
            coarse_lod_pixels: 1.0,
            render: RenderConfig {
                max_splat_px: 8,
                ..RenderConfig::default()
            },
            weights: None,
            min_class_share: 0.005,
            min_labelled_share: 0.05,
            estimate_from: 20,
            separation: (1.5, 15f64.to_radians()),
            ambiguity_margin: 0.02,
            plausible_margin: 0.03,
            max_ok_sigma: (0.2, 3f64.to_radians()),
            probe_m: 0.3,
            probe_particles: 80,
            probe_margin: 0.028,
            min_ok_score: 0.4,
            seed: 1,
        }
    }
}

/// A particle: camera position (metres, map frame) and heading, tilt, roll (radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Particle {
    /// Position, map frame, metres.
    pub position_m: Vector3<f64>,
    /// Yaw, pitch, roll, radians (see [`map_from_camera`]).
    pub angles_rad: [f64; 3],
    /// mIoU score, 0 to 1.
    pub score: f64,
}

impl Particle {
    /// The particle's camera pose.
    pub fn map_from_camera(&self) -> Isometry3<f64> {
        let [yaw, pitch, roll] = self.angles_rad;
        map_from_camera(&self.position_m, yaw, pitch, roll)
    }
}

/// The answer of a particle search.
#[derive(Debug, Clone, PartialEq)]
pub struct ParticleEstimate {
    /// The estimate: score-weighted mean of the best particles.
    pub map_from_camera: Isometry3<f64>,
    /// Covariance of (x, y, z in metres; yaw, pitch, roll in radians) over those particles.
    pub covariance: Matrix6<f64>,
    /// How far to trust it.
    pub status: Status,
    /// The best particle's score.
    pub score: f64,
    /// The best score of a particle well away from the best.
    pub runner_up_score: f64,
    /// The best particle.
    pub best: Particle,
    /// Particles scored.
    pub particles_scored: usize,
    /// Share of the scoring image holding a scored class.
    pub labelled_share: f64,
    /// The best score of the neighbourhood check (`probe_m` away; 0 where it did not run).
    pub neighbour_score: f64,
}

/// Localizes a camera seeing `segmentation` against `view` from `prior`, scoring on the CPU.
pub fn localize(
    view: &ScoringView,
    ground: &GroundGrid,
    camera: &Camera,
    segmentation: &Segmentation,
    prior: &Prior,
    cfg: &ParticleConfig,
) -> ParticleEstimate {
    let scorer = CpuScorer { view };
    match localize_with(&scorer, ground, camera, segmentation, prior, cfg) {
        Ok(estimate) => estimate,
        Err(never) => match never {},
    }
}

/// [`localize`] with particles scored by `scorer` (the CPU, or the GPU backend): the same
/// seed draws the same particles on every backend.
pub fn localize_with<S: ParticleScorer>(
    scorer: &S,
    ground: &GroundGrid,
    camera: &Camera,
    segmentation: &Segmentation,
    prior: &Prior,
    cfg: &ParticleConfig,
) -> Result<ParticleEstimate, S::Error> {
    // 1. Three scoring resolutions (the camera scaled, the segmentation's block majorities):
    //    coarse for the wide early rounds, then finer as the spread shrinks, the finest for
    //    the last ones and the answer.
    let fine = Resolution::new(camera, segmentation, cfg.scoring_scale, cfg.render);
    let early_render = RenderConfig {
        lod_pixels: cfg.coarse_lod_pixels as f32,
        ..cfg.render
    };
    let coarse = Resolution::new(camera, segmentation, cfg.coarse_scale, early_render);
    let mid = Resolution::new(camera, segmentation, cfg.mid_scale, early_render);
    let resolution_of = |round: usize| {
        if round < cfg.coarse_rounds {
            &coarse
        } else if round < cfg.coarse_rounds + cfg.mid_rounds {
            &mid
        } else {
            &fine
        }
    };
    let labelled_share = fine.seg.labelled_share();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut count = 0;
    let height =
        |xy: [f64; 2], dz: f64| ground.height_at(xy).map(|g| g + prior.camera_height_m + dz);
    // 2. The first round from the prior.
    let mut scored: Vec<Particle> = Vec::new();
    let first: Vec<Particle> = (0..cfg.first_round)
        .filter_map(|_| {
            let xy = [
                prior.xy_m[0] + prior.sigma_xy_m * gauss(&mut rng),
                prior.xy_m[1] + prior.sigma_xy_m * gauss(&mut rng),
            ];
            let z = height(xy, prior.sigma_height_m * gauss(&mut rng))?;
            Some(Particle {
                position_m: Vector3::new(xy[0], xy[1], z),
                angles_rad: [
                    prior.yaw_rad + prior.sigma_yaw_rad * gauss(&mut rng),
                    prior.pitch_rad + prior.sigma_tilt_rad * gauss(&mut rng),
                    prior.roll_rad + prior.sigma_tilt_rad * gauss(&mut rng),
                ],
                score: 0.0,
            })
        })
        .collect();
    if labelled_share >= cfg.min_labelled_share {
        let mut at = resolution_of(0);
        scored.extend(score_all(scorer, at, first, cfg, &mut count)?);
        // 3. Rounds of resampling around the best, the spread shrinking by `shrink` each
        //    round.
        for round in 0..cfg.rounds {
            scored.sort_by(|a, b| b.score.total_cmp(&a.score));
            if !std::ptr::eq(at, resolution_of(round)) {
                // Scores of two resolutions do not compare: the best so far, and the best of
                // each other mode, are scored again at the finer one.
                at = resolution_of(round);
                let keep = leaders(&scored, cfg);
                scored = score_all(scorer, at, keep, cfg, &mut count)?;
                scored.sort_by(|a, b| b.score.total_cmp(&a.score));
            }
            let elite: Vec<Particle> = scored.iter().take(cfg.elite.max(1)).copied().collect();
            let f = cfg.shrink.powi(round as i32);
            let [s_xy, s_yaw, s_tilt, s_z] = cfg.spread.map(|s| s * f);
            let next: Vec<Particle> = (0..cfg.per_round)
                .filter_map(|k| {
                    let parent = &elite[k % elite.len()];
                    let xy = [
                        parent.position_m.x + s_xy * gauss(&mut rng),
                        parent.position_m.y + s_xy * gauss(&mut rng),
                    ];
                    let dz = parent.position_m.z
                        - height([parent.position_m.x, parent.position_m.y], 0.0)
                            .unwrap_or(parent.position_m.z);
                    let z = height(xy, dz + s_z * gauss(&mut rng))?;
                    let [yaw, pitch, roll] = parent.angles_rad;
                    Some(Particle {
                        position_m: Vector3::new(xy[0], xy[1], z),
                        angles_rad: [
                            yaw + s_yaw * gauss(&mut rng),
                            pitch + s_tilt * gauss(&mut rng),
                            roll + s_tilt * gauss(&mut rng),
                        ],
                        score: 0.0,
                    })
                })
                .collect();
            scored.extend(score_all(scorer, at, next, cfg, &mut count)?);
        }
        if !std::ptr::eq(at, &fine) {
            let keep = leaders(&scored, cfg);
            scored = score_all(scorer, &fine, keep, cfg, &mut count)?;
        }
    }
    scored.sort_by(|a, b| b.score.total_cmp(&a.score));
    // 4. The estimate and how far to trust it. The estimate (a mean) must itself score about
    //    as well as the best particle: where it does not, the best particles straddle more
    //    than one peak and their mean is no answer.
    let mut estimate = summarize(&scored, count, prior, labelled_share, cfg);
    if estimate.status == Status::Ok {
        let (yaw, pitch, roll) = yaw_pitch_roll(&estimate.map_from_camera);
        let mean = Particle {
            position_m: estimate.map_from_camera.translation.vector,
            angles_rad: [yaw, pitch, roll],
            score: 0.0,
        };
        let checked = score_all(
            scorer,
            &fine,
            vec![mean],
            cfg,
            &mut estimate.particles_scored,
        )?;
        if checked[0].score < estimate.score - cfg.plausible_margin {
            estimate.status = Status::Ambiguous;
        }
    }
    // 5. The neighbourhood check: the best pose `probe_m` away (in eight directions, each
    //    with its angles searched) must score clearly below the best, or the image does
    //    not pin the position that closely (a view along a blank front, or across a wide road
    //    where a step forward and a tilt explain the far kerb alike).
    if estimate.status == Status::Ok && cfg.probe_particles > 0 {
        let probes = neighbours(&estimate, ground, prior, cfg);
        let estimate_m = estimate.map_from_camera.translation.vector;
        let count = &mut estimate.particles_scored;
        let best = best_of_probes(scorer, &fine, &estimate_m, probes, cfg, count, &mut rng)?;
        estimate.neighbour_score = best;
        if best >= estimate.score - cfg.probe_margin {
            estimate.status = Status::Ambiguous;
        }
    }
    Ok(estimate)
}

/// A particle estimate refined on the camera's depth image ([`refine_on_depth`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthRefined {
    /// The estimate: the depth fit's pose where it was applied, else the particles' own.
    pub estimate: ParticleEstimate,
    /// The fit.
    pub fit: DepthFit,
    /// The mIoU of the fit's pose at the search's final resolution (0 where it did not run).
    pub fit_score: f64,
    /// Whether the fit's pose replaced the particles' estimate.
    pub applied: bool,
}

/// Refines `estimate` (found by [`localize_with`] from the same frame) on the camera's depth
/// image: point-to-plane ICP of the depth points against the map ([`fit_depth`]). The fit's
/// pose replaces the estimate where the fit is well posed (converged, most points paired,
/// every direction pinned: a fit along a weakly pinned direction moved one `ok` answer on
/// simulated frames from 20 to 46 cm off), is its own fixed point (a second fit from where
/// it ended moves it less than [`DepthFitConfig::max_refit_shift`]: on 100 wide-avenue
/// frames, 25 of 28 second fits moved 0–3 cm, two 7–8 cm, and one that had stopped 38 cm
/// off, and would have been made `ok`, moved 28 cm on), stayed within
/// [`DepthFitConfig::max_shift`] of its start, scores within
/// [`DepthFitConfig::max_score_drop`] of the best particle (the labels agree with it) and is
/// sure of its position to [`DepthFitConfig::max_applied_sigma_m`]. The covariance is then the fit's, its residuals floored at 2 cm. An `ambiguous` estimate
/// becomes `ok` where only the neighbourhood could not be told apart (no separate mode scored
/// alike, the best score above `cfg.min_ok_score`): depth measures the distance that the label
/// image measures weakly. A `no_signal` estimate is left as it is.
#[allow(clippy::too_many_arguments)]
pub fn refine_on_depth<S: ParticleScorer>(
    scorer: &S,
    view: &ScoringView,
    camera: &Camera,
    segmentation: &Segmentation,
    depth_m: &[f32],
    estimate: ParticleEstimate,
    cfg: &ParticleConfig,
    fit_cfg: &DepthFitConfig,
) -> Result<DepthRefined, S::Error> {
    let start = estimate.map_from_camera;
    if estimate.status == Status::NoSignal {
        return Ok(DepthRefined {
            fit: DepthFit::not_run(&start),
            estimate,
            fit_score: 0.0,
            applied: false,
        });
    }
    // The fit, and again from where it ended: a fit that is not its own fixed point (the
    // second moved it on) stopped between surfaces and is not trusted.
    let first = fit_depth(view, camera, segmentation, depth_m, &start, fit_cfg);
    let (fit, settled) = if first.well_posed {
        let fit = fit_depth(
            view,
            camera,
            segmentation,
            depth_m,
            &first.map_from_camera,
            fit_cfg,
        );
        let again = first.map_from_camera.inverse() * fit.map_from_camera;
        let settled = again.translation.vector.norm() <= fit_cfg.max_refit_shift.0
            && again.rotation.angle() <= fit_cfg.max_refit_shift.1;
        (fit, settled)
    } else {
        (first, false)
    };
    let paired = fit.inliers as f64 >= fit_cfg.min_inlier_share * fit.points as f64;
    let fit_score = if fit.converged && paired {
        let fine = Resolution::new(camera, segmentation, cfg.scoring_scale, cfg.render);
        let (yaw, pitch, roll) = yaw_pitch_roll(&fit.map_from_camera);
        let at = Particle {
            position_m: fit.map_from_camera.translation.vector,
            angles_rad: [yaw, pitch, roll],
            score: 0.0,
        };
        let mut count = 0;
        score_all(scorer, &fine, vec![at], cfg, &mut count)?[0].score
    } else {
        0.0
    };
    let moved = start.inverse() * fit.map_from_camera;
    let near = moved.translation.vector.norm() <= fit_cfg.max_shift.0
        && moved.rotation.angle() <= fit_cfg.max_shift.1;
    let covariance = fit.covariance_yaw_pitch_roll(0.02);
    let sigma_m = covariance[(0, 0)].max(covariance[(1, 1)]).max(0.0).sqrt();
    let applied = fit.well_posed
        && settled
        && near
        && fit_score >= estimate.score - fit_cfg.max_score_drop
        && sigma_m <= fit_cfg.max_applied_sigma_m;
    let mut refined = estimate;
    if applied {
        let local_only = refined.runner_up_score < refined.score - cfg.ambiguity_margin
            && refined.score >= cfg.min_ok_score;
        if refined.status == Status::Ambiguous && local_only {
            refined.status = Status::Ok;
        }
        refined.map_from_camera = fit.map_from_camera;
        refined.covariance = covariance;
    }
    Ok(DepthRefined {
        estimate: refined,
        fit,
        fit_score,
        applied,
    })
}

/// The eight neighbours of the estimate `cfg.probe_m` away, level, every 45° from straight
/// ahead, each at the estimate's height over the ground and its angles.
fn neighbours(
    estimate: &ParticleEstimate,
    ground: &GroundGrid,
    prior: &Prior,
    cfg: &ParticleConfig,
) -> Vec<Particle> {
    let (yaw, pitch, roll) = yaw_pitch_roll(&estimate.map_from_camera);
    let p = estimate.map_from_camera.translation.vector;
    let over = ground
        .height_at([p.x, p.y])
        .map_or(prior.camera_height_m, |g| p.z - g);
    (0..8)
        .filter_map(|k| {
            let a = yaw + k as f64 * std::f64::consts::FRAC_PI_4;
            let xy = [p.x + cfg.probe_m * a.cos(), p.y + cfg.probe_m * a.sin()];
            let z = ground.height_at(xy)? + over;
            Some(Particle {
                position_m: Vector3::new(xy[0], xy[1], z),
                angles_rad: [yaw, pitch, roll],
                score: 0.0,
            })
        })
        .collect()
}

/// The best score of poses at the `probes`' distances, their angles, height and place across
/// the probe's direction searched: half of `cfg.probe_particles` each drawn around the probe
/// (1.5° of yaw, 0.5° of tilt and roll, 3 cm of height, 5 cm across, at most 12 cm), then two
/// rounds of a quarter around its best eight, the spread halving.
fn best_of_probes<S: ParticleScorer>(
    scorer: &S,
    at: &Resolution,
    estimate_m: &Vector3<f64>,
    probes: Vec<Particle>,
    cfg: &ParticleConfig,
    count: &mut usize,
    rng: &mut ChaCha8Rng,
) -> Result<f64, S::Error> {
    let mut best = 0.0f64;
    let mut elites: Vec<Vec<Particle>> = probes.iter().map(|p| vec![*p]).collect();
    let mut spread = [1.5f64.to_radians(), 0.5f64.to_radians(), 0.03, 0.05];
    for round in 0..3 {
        let n = (cfg.probe_particles / if round == 0 { 2 } else { 4 }).max(1);
        let mut batch = Vec::new();
        for (probe, elite) in probes.iter().zip(&elites) {
            let out = (probe.position_m - estimate_m).xy().normalize();
            let across = Vector3::new(-out.y, out.x, 0.0);
            let offset_of = |p: &Particle| (p.position_m - probe.position_m).dot(&across);
            for k in 0..n {
                let parent = &elite[k % elite.len()];
                let [yaw, pitch, roll] = parent.angles_rad;
                let slide = (offset_of(parent) + spread[3] * gauss(rng)).clamp(-0.12, 0.12);
                let mut p = *parent;
                p.position_m = probe.position_m + across * slide;
                p.position_m.z = parent.position_m.z + spread[2] * gauss(rng);
                p.angles_rad = [
                    yaw + spread[0] * gauss(rng),
                    pitch + spread[1] * gauss(rng),
                    roll + spread[1] * gauss(rng),
                ];
                batch.push(p);
            }
        }
        let scored = score_all(scorer, at, batch, cfg, count)?;
        for (elite, chunk) in elites.iter_mut().zip(scored.chunks(n)) {
            elite.extend_from_slice(chunk);
            elite.sort_by(|a, b| b.score.total_cmp(&a.score));
            elite.truncate(8);
            best = best.max(elite[0].score);
        }
        spread = spread.map(|s| s * 0.5);
    }
    Ok(best)
}

/// A scoring resolution: the camera and the segmentation at one scale, and the renderer.
struct Resolution {
    camera: Camera,
    seg: Segmentation,
    render: RenderConfig,
}

impl Resolution {
    fn new(
        camera: &Camera,
        segmentation: &Segmentation,
        scale: f64,
        render: RenderConfig,
    ) -> Resolution {
        let camera = camera.scaled(scale);
        let seg = segmentation.downsampled(camera.width, camera.height);
        Resolution {
            camera,
            seg,
            render,
        }
    }
}

/// The best `cfg.elite` particles of `sorted` and the best of each other mode (up to
/// `cfg.elite` of them), modes `cfg.separation` apart.
fn leaders(sorted: &[Particle], cfg: &ParticleConfig) -> Vec<Particle> {
    let mut keep: Vec<Particle> = sorted.iter().take(cfg.elite.max(1)).copied().collect();
    let mut modes: Vec<Particle> = Vec::new();
    for p in sorted {
        if modes.len() >= cfg.elite.max(1) {
            break;
        }
        if modes.iter().all(|m| apart(p, m, cfg.separation)) {
            modes.push(*p);
        }
    }
    keep.extend(modes.into_iter().skip(1));
    keep
}

/// Whether two particles lie in different modes: `separation` (metres, radians of yaw) apart.
fn apart(a: &Particle, b: &Particle, separation: (f64, f64)) -> bool {
    (a.position_m - b.position_m).xy().norm() > separation.0
        || angle_diff(a.angles_rad[0], b.angles_rad[0]).abs() > separation.1
}

/// Scores particles with `scorer` at one resolution.
fn score_all<S: ParticleScorer>(
    scorer: &S,
    at: &Resolution,
    mut particles: Vec<Particle>,
    cfg: &ParticleConfig,
    count: &mut usize,
) -> Result<Vec<Particle>, S::Error> {
    *count += particles.len();
    let poses: Vec<Isometry3<f64>> = particles.iter().map(Particle::map_from_camera).collect();
    let counts = scorer.confusions(&at.camera, &at.seg, &poses, &at.render)?;
    for (p, c) in particles.iter_mut().zip(&counts) {
        p.score = c.miou(cfg.weights.as_ref(), cfg.min_class_share);
    }
    Ok(particles)
}

/// The weighted mean and covariance of the best particles, the runner-up, the status.
fn summarize(
    sorted: &[Particle],
    particles_scored: usize,
    prior: &Prior,
    labelled_share: f64,
    cfg: &ParticleConfig,
) -> ParticleEstimate {
    let Some(best) = sorted.first().copied() else {
        let still = Particle {
            position_m: Vector3::new(prior.xy_m[0], prior.xy_m[1], prior.camera_height_m),
            angles_rad: [prior.yaw_rad, prior.pitch_rad, prior.roll_rad],
            score: 0.0,
        };
        return ParticleEstimate {
            map_from_camera: still.map_from_camera(),
            covariance: Matrix6::identity() * f64::INFINITY,
            status: Status::NoSignal,
            score: 0.0,
            runner_up_score: 0.0,
            best: still,
            particles_scored: 0,
            labelled_share,
            neighbour_score: 0.0,
        };
    };
    let apart = |p: &Particle| apart(p, &best, cfg.separation);
    let runner_up_score = sorted.iter().find(|p| apart(p)).map_or(0.0, |p| p.score);
    // The best particles of the best mode, weighted by score.
    let mode: Vec<&Particle> = sorted
        .iter()
        .filter(|p| !apart(p))
        .take(cfg.estimate_from.max(1))
        .collect();
    let total: f64 = mode.iter().map(|p| p.score.max(1e-9)).sum();
    let w = |p: &Particle| p.score.max(1e-9) / total;
    let position: Vector3<f64> = mode.iter().map(|p| p.position_m * w(p)).sum();
    let mean_angle = |k: usize| {
        let (s, c) = mode.iter().fold((0.0, 0.0), |(s, c), p| {
            (
                s + w(p) * p.angles_rad[k].sin(),
                c + w(p) * p.angles_rad[k].cos(),
            )
        });
        s.atan2(c)
    };
    let angles = [mean_angle(0), mean_angle(1), mean_angle(2)];
    let mean = Particle {
        position_m: position,
        angles_rad: angles,
        score: best.score,
    };
    // The covariance of every pose that scores about as well as the best (within
    // `plausible_margin`): the region the score cannot tell apart, not just the last round's
    // spread.
    let plausible: Vec<&Particle> = sorted
        .iter()
        .take_while(|p| p.score >= best.score - cfg.plausible_margin)
        .collect();
    let mut covariance = Matrix6::zeros();
    for p in &plausible {
        let d = Vector6::new(
            p.position_m.x - position.x,
            p.position_m.y - position.y,
            p.position_m.z - position.z,
            angle_diff(p.angles_rad[0], angles[0]),
            angle_diff(p.angles_rad[1], angles[1]),
            angle_diff(p.angles_rad[2], angles[2]),
        );
        covariance += d * d.transpose() / plausible.len() as f64;
    }
    let sigma_xy_m = covariance
        .fixed_view::<2, 2>(0, 0)
        .symmetric_eigenvalues()
        .max()
        .max(0.0)
        .sqrt();
    let sigma_yaw_rad = covariance[(3, 3)].max(0.0).sqrt();
    let status = if labelled_share < cfg.min_labelled_share || best.score <= 0.0 {
        Status::NoSignal
    } else if runner_up_score >= best.score - cfg.ambiguity_margin
        || best.score < cfg.min_ok_score
        || sigma_xy_m > cfg.max_ok_sigma.0
        || sigma_yaw_rad > cfg.max_ok_sigma.1
    {
        Status::Ambiguous
    } else {
        Status::Ok
    };
    ParticleEstimate {
        map_from_camera: mean.map_from_camera(),
        covariance,
        status,
        score: best.score,
        runner_up_score,
        best,
        particles_scored,
        labelled_share,
        neighbour_score: 0.0,
    }
}

/// A standard normal sample (Box–Muller).
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
