//! Patches: rectangles of a chunk's ground and of its wall, one class each and planar, drawn
//! whole (rasterized) instead of as their points. Near the camera a patch fills hundreds of
//! pixels that its points would splat one by one; far off, the points of foreshortened
//! ground mostly cover no pixel centre, and a patch costs one setup instead of dozens of
//! points.
//!
//! A surface is cut into cells of the view's finest spacing in a frame of its own: the ground
//! in the thinning's own grid (so a cell holds about one point), a chunk's standing points in
//! the vertical plane that fits them best where they lie close to one (a wall), heights
//! measured along its normal. A cell is one class where its points agree and lie within
//! [`CELL_RELIEF_M`] of each other along the normal; an empty cell takes the class of the
//! cells on both sides of it, along u or v, where they agree within [`MAX_GAP`] cells (a gap
//! in the sampling, which the renderer's hole filling closes only where it is under two
//! pixels). Rectangles grow greedily over cells of one class, first along u then along v,
//! for as long as a least-squares plane holds every point within [`PLANE_TOLERANCE_M`]; one
//! of at least [`MIN_CELLS`] cells becomes a patch, and its points leave the drawn points
//! (the view keeps them for cameras that cannot draw patches).

use nalgebra::{Matrix3, Vector3};
use priormap_formats::ClassId;

/// A rectangle of one class in the view frame, drawn whole: its corners `corner`,
/// `corner + side_u`, `corner + side_u + side_v` and `corner + side_v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    /// Its first corner, view frame, metres.
    pub corner: [f32; 3],
    /// One side from it, metres.
    pub side_u: [f32; 3],
    /// The other side from it (perpendicular), metres.
    pub side_v: [f32; 3],
    /// Its class.
    pub class: u8,
}

impl Patch {
    /// The point `a` of the way along `side_u` and `b` along `side_v`, view frame, metres.
    pub fn point_at(&self, a: f32, b: f32) -> [f32; 3] {
        std::array::from_fn(|k| self.corner[k] + a * self.side_u[k] + b * self.side_v[k])
    }

    /// Its four corners in order around it, view frame, metres.
    pub fn corners(&self) -> [[f32; 3]; 4] {
        [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)].map(|(a, b)| self.point_at(a, b))
    }
}

/// Where a surface's cells lie: an origin and three perpendicular unit axes (view frame), u
/// and v across the surface, n along its normal.
#[derive(Debug, Clone, Copy)]
struct Frame {
    origin: [f64; 3],
    u: [f64; 3],
    v: [f64; 3],
    n: [f64; 3],
}

impl Frame {
    /// `p` (view frame) in the frame: along u, v and n, metres.
    fn local(&self, p: &[f32; 3]) -> [f64; 3] {
        let d: [f64; 3] = std::array::from_fn(|k| p[k] as f64 - self.origin[k]);
        let dot = |a: &[f64; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
        [dot(&self.u), dot(&self.v), dot(&self.n)]
    }

    /// The point at local `l`, view frame.
    fn point(&self, l: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|k| {
            self.origin[k] + l[0] * self.u[k] + l[1] * self.v[k] + l[2] * self.n[k]
        })
    }

    /// The vector of local `l`, view frame.
    fn vector(&self, l: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|k| l[0] * self.u[k] + l[1] * self.v[k] + l[2] * self.n[k])
    }
}

/// The widest gap in the sampling a patch closes, cells (a gap wider than the one at
/// `MAX_GAP` cells from either side is left open).
pub const MAX_GAP: usize = 2;

/// The fewest cells a patch covers (a smaller one costs more to draw than its points).
pub const MIN_CELLS: usize = 4;

/// The fewest cells along each side of a wall's patch (a strip one cell wide is more likely a
/// pole, seen edge on from the side).
pub const MIN_WALL_SIDE: usize = 2;

/// A chunk's standing points make a wall where they lie this close to one vertical plane
/// (their spread about it, 1σ, metres); those within [`WALL_BAND_M`] of it are its cells'.
pub const WALL_SPREAD_M: f64 = 0.05;

/// See [`WALL_SPREAD_M`], metres.
pub const WALL_BAND_M: f64 = 0.1;

/// The fewest standing points of a chunk that make a wall.
pub const MIN_WALL_POINTS: usize = 24;

/// A plane holding a patch's points holds each within this, metres.
pub const PLANE_TOLERANCE_M: f64 = 0.03;

/// A cell's points lie within this height of each other (along the normal), metres.
pub const CELL_RELIEF_M: f32 = 0.04;

/// A chunk's patches and which of its points they replace.
pub(super) struct Patches {
    /// The patches.
    pub patches: Vec<Patch>,
    /// Per point given, whether a patch covers it.
    pub covered: Vec<bool>,
}

/// What a cell of a surface holds.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Cell {
    /// No point.
    Empty,
    /// Points that disagree in class or height: drawn as points.
    Mixed,
    /// Points of one class.
    Class(u8),
    /// No point, but its neighbours' class.
    Adopted(u8),
}

impl Cell {
    fn class(self) -> Option<u8> {
        match self {
            Cell::Class(c) | Cell::Adopted(c) => Some(c),
            _ => None,
        }
    }
}

/// The patches of a chunk's `points` (positions in the view frame with `origin`, classes;
/// `flat` marks ground points): its ground's, on the thinning's cells of `cell_m` metres, and
/// its wall's, where its standing points lie along one vertical plane.
pub(super) fn chunk_patches(
    points: &[[f32; 3]],
    classes: &[ClassId],
    flat: &[bool],
    origin: [f64; 3],
    cell_m: f64,
) -> Patches {
    let mut out = Patches {
        patches: Vec::new(),
        covered: vec![false; points.len()],
    };
    let (ground, standing): (Vec<usize>, Vec<usize>) = (0..points.len()).partition(|&i| flat[i]);
    // The ground's frame: the map's own axes, from the map's origin (the thinning's grid).
    let level = Frame {
        origin: [-origin[0], -origin[1], 0.0],
        u: [1.0, 0.0, 0.0],
        v: [0.0, 1.0, 0.0],
        n: [0.0, 0.0, 1.0],
    };
    surface_patches(points, classes, &ground, &level, cell_m, 1, &mut out);
    if let Some(wall) = wall_frame(points, &standing) {
        let near: Vec<usize> = standing
            .into_iter()
            .filter(|&i| wall.local(&points[i])[2].abs() <= WALL_BAND_M)
            .collect();
        surface_patches(
            points,
            classes,
            &near,
            &wall,
            cell_m,
            MIN_WALL_SIDE,
            &mut out,
        );
    }
    out
}

/// The vertical plane `members` of `points` lie along (least squares), as a frame with u
/// along it, v up and n across it from their centroid; `None` where they are too few or
/// spread farther from it than [`WALL_SPREAD_M`].
fn wall_frame(points: &[[f32; 3]], members: &[usize]) -> Option<Frame> {
    if members.len() < MIN_WALL_POINTS {
        return None;
    }
    let n = members.len() as f64;
    let mean: [f64; 2] =
        std::array::from_fn(|k| members.iter().map(|&i| points[i][k] as f64).sum::<f64>() / n);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for &i in members {
        let (dx, dy) = (points[i][0] as f64 - mean[0], points[i][1] as f64 - mean[1]);
        (sxx, sxy, syy) = (sxx + dx * dx, sxy + dx * dy, syy + dy * dy);
    }
    let (sxx, sxy, syy) = (sxx / n, sxy / n, syy / n);
    // The smaller eigenvalue of the 2 × 2 covariance, and its eigenvector: the normal.
    let half_trace = 0.5 * (sxx + syy);
    let root = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let least = half_trace - root;
    if least > WALL_SPREAD_M * WALL_SPREAD_M {
        return None;
    }
    let (nx, ny) = if sxy.abs() > 1e-12 {
        (sxy, least - sxx)
    } else if sxx <= syy {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    let norm = (nx * nx + ny * ny).sqrt();
    let (nx, ny) = (nx / norm, ny / norm);
    Some(Frame {
        origin: [mean[0], mean[1], 0.0],
        u: [-ny, nx, 0.0],
        v: [0.0, 0.0, 1.0],
        n: [nx, ny, 0.0],
    })
}

/// Adds the patches of `members` of `points` on cells of `cell_m` in `frame` (rectangles at
/// least `min_side` cells along each side) to `out`, marking the points they cover.
fn surface_patches(
    points: &[[f32; 3]],
    classes: &[ClassId],
    members_of: &[usize],
    frame: &Frame,
    cell_m: f64,
    min_side: usize,
    out: &mut Patches,
) {
    let local: Vec<[f64; 3]> = members_of
        .iter()
        .map(|&i| frame.local(&points[i]))
        .collect();
    let cell_of = |l: &[f64; 3]| -> [i64; 2] {
        [
            (l[0] / cell_m).floor() as i64,
            (l[1] / cell_m).floor() as i64,
        ]
    };
    // 1. The cells, within the points' bounds.
    let Some((lo, hi)) = local.iter().map(cell_of).fold(None, |b, c| {
        let (lo, hi) = b.unwrap_or((c, c));
        Some((
            [lo[0].min(c[0]), lo[1].min(c[1])],
            [hi[0].max(c[0]), hi[1].max(c[1])],
        ))
    }) else {
        return;
    };
    let (ni, nj) = ((hi[0] - lo[0] + 1) as usize, (hi[1] - lo[1] + 1) as usize);
    // (Indices into `local` and `members_of`.)
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); ni * nj];
    for (m, l) in local.iter().enumerate() {
        let c = cell_of(l);
        members[(c[1] - lo[1]) as usize * ni + (c[0] - lo[0]) as usize].push(m);
    }
    let mut cells: Vec<Cell> = members
        .iter()
        .map(|m| {
            let Some(&first) = m.first() else {
                return Cell::Empty;
            };
            let class = classes[members_of[first]].0;
            let (low, high) = m.iter().fold((f64::MAX, f64::MIN), |(l, h), &k| {
                (l.min(local[k][2]), h.max(local[k][2]))
            });
            let one_class = m.iter().all(|&k| classes[members_of[k]].0 == class);
            if one_class && high - low <= CELL_RELIEF_M as f64 {
                Cell::Class(class)
            } else {
                Cell::Mixed
            }
        })
        .collect();
    // 2. Gaps in the sampling (up to [`MAX_GAP`] cells across, along x or y) take the class
    //    of the cells on both sides of them where those agree; the ground's own edges, with
    //    ground on one side only, stay where they are.
    let real = cells.clone();
    let at = |i: isize, j: isize| -> Option<Cell> {
        (i >= 0 && j >= 0 && (i as usize) < ni && (j as usize) < nj)
            .then(|| real[j as usize * ni + i as usize])
    };
    // The first cell that is not empty from (i, j) in a direction, within the gap's reach.
    let beyond = |i: usize, j: usize, di: isize, dj: isize| -> Option<Cell> {
        (1..=MAX_GAP as isize)
            .map(|s| at(i as isize + s * di, j as isize + s * dj))
            .find(|c| *c != Some(Cell::Empty))
            .flatten()
    };
    for j in 0..nj {
        for i in 0..ni {
            if real[j * ni + i] != Cell::Empty {
                continue;
            }
            for (di, dj) in [(1, 0), (0, 1)] {
                let sides = (beyond(i, j, -di, -dj), beyond(i, j, di, dj));
                if let (Some(Cell::Class(a)), Some(Cell::Class(b))) = sides {
                    if a == b {
                        cells[j * ni + i] = Cell::Adopted(a);
                        break;
                    }
                }
            }
        }
    }
    // 3. Rectangles grown greedily, along u then v, while one class and planar.
    let mut taken = vec![false; ni * nj];
    let corner = |i: usize, j: usize| -> [f64; 2] {
        [
            (lo[0] + i as i64) as f64 * cell_m,
            (lo[1] + j as i64) as f64 * cell_m,
        ]
    };
    for j in 0..nj {
        for i in 0..ni {
            let Some(class) = cells[j * ni + i].class() else {
                continue;
            };
            if taken[j * ni + i] {
                continue;
            }
            let free =
                |i: usize, j: usize| !taken[j * ni + i] && cells[j * ni + i].class() == Some(class);
            let fit = |w: usize, h: usize| {
                let mine = (j..j + h).flat_map(|b| (i..i + w).map(move |a| b * ni + a));
                let chosen: Vec<usize> = mine.flat_map(|c| members[c].iter().copied()).collect();
                plane_through(&local, &chosen, corner(i, j))
            };
            let (mut w, mut h) = (1, 1);
            let mut plane = fit(1, 1);
            while i + w < ni && free(i + w, j) {
                match fit(w + 1, 1) {
                    Some(p) => (plane, w) = (Some(p), w + 1),
                    None => break,
                }
            }
            while j + h < nj && (i..i + w).all(|a| free(a, j + h)) {
                match fit(w, h + 1) {
                    Some(p) => (plane, h) = (Some(p), h + 1),
                    None => break,
                }
            }
            let rect = (j..j + h).flat_map(|b| (i..i + w).map(move |a| b * ni + a));
            let samples = rect.clone().filter(|&c| !members[c].is_empty()).count();
            let big = w * h >= MIN_CELLS && w.min(h) >= min_side && samples >= 3;
            let Some([height, slope_u, slope_v]) = plane.filter(|_| big) else {
                continue;
            };
            for c in rect {
                taken[c] = true;
                for &m in &members[c] {
                    out.covered[members_of[m]] = true;
                }
            }
            let [u0, v0] = corner(i, j);
            let (du, dv) = (w as f64 * cell_m, h as f64 * cell_m);
            let f32s = |p: [f64; 3]| p.map(|v| v as f32);
            out.patches.push(Patch {
                corner: f32s(frame.point([u0, v0, height])),
                side_u: f32s(frame.vector([du, 0.0, slope_u * du])),
                side_v: f32s(frame.vector([0.0, dv, slope_v * dv])),
                class,
            });
        }
    }
}

/// The plane h = a + b·(u − u₀) + c·(v − v₀) that fits `chosen` of `local` (least
/// squares, slopes pulled slightly towards level so that a strip one cell wide stays
/// determined), as [a, b, c]; `None` where a point lies farther from it than
/// [`PLANE_TOLERANCE_M`]. No points: `Some` of a level plane at 0 (an adopted cell alone,
/// which no patch is made of).
fn plane_through(local: &[[f64; 3]], chosen: &[usize], origin: [f64; 2]) -> Option<[f64; 3]> {
    if chosen.is_empty() {
        return Some([0.0; 3]);
    }
    let n = chosen.len() as f64;
    let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    let row = |i: usize| Vector3::new(1.0, local[i][0] - origin[0], local[i][1] - origin[1]);
    for &i in chosen {
        let r = row(i);
        a += r * r.transpose();
        b += r * local[i][2];
    }
    // (A slope prior of about 1 in 10 over a metre: weak against a patch's spread.)
    let ridge = 1e-2 * n;
    a[(1, 1)] += ridge;
    a[(2, 2)] += ridge;
    let plane = a.cholesky()?.solve(&b);
    let fits = chosen
        .iter()
        .all(|&i| (row(i).dot(&plane) - local[i][2]).abs() <= PLANE_TOLERANCE_M);
    fits.then_some([plane[0], plane[1], plane[2]])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How far along its sides `r` holds `q` seen along its normal (0 to 1 each), if it does.
    fn along(r: &Patch, q: &[f32; 3]) -> Option<(f32, f32)> {
        let d: [f32; 3] = std::array::from_fn(|k| q[k] - r.corner[k]);
        let dot = |a: &[f32; 3], b: &[f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let a = dot(&d, &r.side_u) / dot(&r.side_u, &r.side_u);
        let b = dot(&d, &r.side_v) / dot(&r.side_v, &r.side_v);
        ((0.0..1.0).contains(&a) && (0.0..1.0).contains(&b)).then_some((a, b))
    }

    /// A level square of sidewalk with one road cell in it and one cell left empty.
    #[test]
    fn patches_cover_cells_of_one_class_and_leave_the_others_as_points() {
        let cell = 0.1;
        let (mut points, mut classes) = (Vec::new(), Vec::new());
        for j in 0..10 {
            for i in 0..10 {
                if (i, j) == (5, 5) {
                    continue;
                }
                let class = if (i, j) == (2, 7) {
                    ClassId::ROAD
                } else {
                    ClassId::SIDEWALK
                };
                points.push([(i as f32 + 0.3) * 0.1, (j as f32 + 0.6) * 0.1, 0.15]);
                classes.push(class);
            }
        }
        let flat = vec![true; points.len()];
        let p = chunk_patches(&points, &classes, &flat, [0.0; 3], cell);
        assert!(!p.patches.is_empty());
        // Each covered point lies in a patch of its class, at its height; the road cell is
        // no patch; the greedy growth leaves at most a strip of two cells as points.
        let mut uncovered = 0;
        for (k, q) in points.iter().enumerate() {
            let holder = p.patches.iter().find(|r| along(r, q).is_some());
            if classes[k] == ClassId::ROAD {
                assert!(
                    !p.covered[k] && holder.is_none(),
                    "the road cell is a patch"
                );
                continue;
            }
            let Some(r) = holder.filter(|_| p.covered[k]) else {
                assert!(holder.is_none(), "point {k} in a patch but drawn too");
                uncovered += 1;
                continue;
            };
            assert_eq!(r.class, ClassId::SIDEWALK.0);
            let (a, b) = along(r, q).unwrap();
            assert!((r.point_at(a, b)[2] - 0.15).abs() < 1e-3);
        }
        assert!(uncovered <= 2, "{uncovered} sidewalk points left as points");
        // Patches do not overlap, and the empty cell amid the sidewalk is covered too.
        let area: f32 = p.patches.iter().map(|r| r.side_u[0] * r.side_v[1]).sum();
        let cells = (98 - uncovered) as f32 + 1.0;
        assert!(
            (area - cells * 0.01).abs() < 1e-3,
            "area {area} for {cells} cells"
        );
        assert!(p
            .patches
            .iter()
            .any(|r| along(r, &[0.55, 0.55, 0.15]).is_some()));
    }

    #[test]
    fn a_step_in_the_ground_splits_the_patches() {
        // Two level halves 15 cm apart, of one class: no patch spans the step.
        let (mut points, mut classes) = (Vec::new(), Vec::new());
        for j in 0..8 {
            for i in 0..8 {
                let z = if i < 4 { 0.0 } else { 0.15 };
                points.push([(i as f32 + 0.5) * 0.1, (j as f32 + 0.5) * 0.1, z]);
                classes.push(ClassId::SIDEWALK);
            }
        }
        let flat = vec![true; points.len()];
        let p = chunk_patches(&points, &classes, &flat, [0.0; 3], 0.1);
        assert!(p.covered.iter().all(|&c| c));
        for r in &p.patches {
            let spans = r.corner[0] < 0.39 && r.corner[0] + r.side_u[0] > 0.41;
            assert!(!spans, "a patch spans the step: {r:?}");
        }
    }

    #[test]
    fn a_wall_turned_off_the_axes_becomes_patches_in_its_plane() {
        // A building front 1.8 m wide and 2 m tall, turned 0.4 rad from the x axis, sampled
        // about every 7 cm, with a pole standing 30 cm in front of it.
        let (dir, normal) = (
            [0.4f32.cos(), 0.4f32.sin()],
            [-(0.4f32.sin()), 0.4f32.cos()],
        );
        let (mut points, mut classes) = (Vec::new(), Vec::new());
        for a in 0..26 {
            for b in 0..29 {
                let (s, z) = (a as f32 * 0.07 + 0.02, b as f32 * 0.07 + 0.01);
                points.push([0.1 + s * dir[0], 0.1 + s * dir[1], z]);
                classes.push(ClassId::BUILDING);
            }
        }
        let pole = [
            0.9 * dir[0] + 0.3 * normal[0],
            0.9 * dir[1] + 0.3 * normal[1],
        ];
        for b in 0..20 {
            points.push([pole[0], pole[1], b as f32 * 0.1]);
            classes.push(ClassId::POLE);
        }
        let flat = vec![false; points.len()];
        let p = chunk_patches(&points, &classes, &flat, [0.0; 3], 0.1);
        assert!(!p.patches.is_empty());
        let walls = p
            .covered
            .iter()
            .zip(&classes)
            .filter(|(c, k)| **c && **k == ClassId::BUILDING);
        let covered = walls.count();
        assert!(
            covered as f64 > 0.8 * 754.0,
            "{covered} of 754 wall points covered"
        );
        for (k, q) in points.iter().enumerate() {
            if classes[k] == ClassId::POLE {
                assert!(!p.covered[k], "a pole point is covered");
                continue;
            }
            if !p.covered[k] {
                continue;
            }
            // Its patch is vertical, in the wall's plane, and holds it.
            let r = p.patches.iter().find(|r| {
                let d: [f32; 3] = std::array::from_fn(|i| q[i] - r.corner[i]);
                let off = d[0] * normal[0] + d[1] * normal[1];
                off.abs() < 0.01 && along(r, q).is_some()
            });
            let r = r.unwrap_or_else(|| panic!("no patch holds wall point {k}"));
            assert_eq!(r.class, ClassId::BUILDING.0);
            let level = r.side_u[2].abs() + r.side_v[0].abs() + r.side_v[1].abs();
            assert!(level < 1e-3, "{r:?} not a vertical rectangle");
        }
    }
}
