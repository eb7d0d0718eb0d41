//! Ground patches: rectangles of a chunk's ground, one class each and planar, drawn whole
//! (rasterized) instead of as their points. Near the camera a patch fills hundreds of pixels
//! that its points would splat one by one; far off, the points of foreshortened ground
//! mostly cover no pixel centre, and a patch costs one setup instead of dozens of points.
//!
//! The ground is cut into cells of the view's finest spacing (the thinning's own grid, so a
//! cell holds about one point). A cell is one class where its ground points agree and lie
//! within [`CELL_RELIEF_M`] of each other; an empty cell takes the class of the cells on
//! both sides of it, along x or y, where they agree within [`MAX_GAP`] cells (a gap in the
//! sampling, which the renderer's hole filling closes only where it is under two pixels). Rectangles grow greedily over cells of one class, first
//! along x then along y, for as long as a least-squares plane holds every point within
//! [`PLANE_TOLERANCE_M`]; one of at least [`MIN_CELLS`] cells becomes a patch, and its points
//! leave the drawn points (the view keeps them for cameras that cannot draw patches).

use nalgebra::{Matrix3, Vector3};
use priormap_formats::ClassId;

use super::voxel_key;

/// A rectangle of ground of one class in the view frame, drawn whole.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    /// Least x and y, view frame, metres.
    pub min: [f32; 2],
    /// Greatest x and y, view frame, metres.
    pub max: [f32; 2],
    /// Its plane: height at `min` (metres, view frame) and slopes along x and y (metres per
    /// metre), z = plane[0] + plane[1]·(x − min x) + plane[2]·(y − min y).
    pub plane: [f32; 3],
    /// Its class.
    pub class: u8,
}

impl Patch {
    /// Height of the plane at (x, y), view frame, metres.
    pub fn height_at(&self, x: f32, y: f32) -> f32 {
        self.plane[0] + self.plane[1] * (x - self.min[0]) + self.plane[2] * (y - self.min[1])
    }

    /// Its four corners, view frame, metres, counter-clockwise seen from above.
    pub fn corners(&self) -> [[f32; 3]; 4] {
        let ([x0, y0], [x1, y1]) = (self.min, self.max);
        [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(|[x, y]| [x, y, self.height_at(x, y)])
    }
}

/// The widest gap in the sampling a patch closes, cells (a gap wider than the one at
/// `MAX_GAP` cells from either side is left open).
pub const MAX_GAP: usize = 2;

/// The fewest cells a patch covers (a smaller one costs more to draw than its points).
pub const MIN_CELLS: usize = 4;

/// A plane holding a patch's points holds each within this, metres.
pub const PLANE_TOLERANCE_M: f64 = 0.03;

/// A cell's ground points lie within this height of each other, metres.
pub const CELL_RELIEF_M: f32 = 0.04;

/// A chunk's patches and which of its ground points they replace.
pub(super) struct Patches {
    /// The patches.
    pub patches: Vec<Patch>,
    /// Per point given, whether a patch covers it.
    pub covered: Vec<bool>,
}

/// What a cell of the ground holds.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Cell {
    /// No ground point.
    Empty,
    /// Ground points that disagree in class or height: drawn as points.
    Mixed,
    /// Ground points of one class.
    Class(u8),
    /// No ground point, but its neighbours' class.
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

/// The patches of the ground points among `points` (positions in the view frame with
/// `origin`, classes; `flat` marks ground points), on cells of `cell_m` metres.
pub(super) fn ground_patches(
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
    let cell_of = |p: &[f32; 3]| -> [i64; 2] {
        let [i, j, _] = voxel_key(&origin, p, cell_m);
        [i, j]
    };
    // 1. The cells: each ground point's, within the chunk's bounds.
    let ground: Vec<usize> = (0..points.len()).filter(|&i| flat[i]).collect();
    let Some((lo, hi)) = ground
        .iter()
        .map(|&i| cell_of(&points[i]))
        .fold(None, |b, c| {
            let (lo, hi) = b.unwrap_or((c, c));
            Some((
                [lo[0].min(c[0]), lo[1].min(c[1])],
                [hi[0].max(c[0]), hi[1].max(c[1])],
            ))
        })
    else {
        return out;
    };
    let (ni, nj) = ((hi[0] - lo[0] + 1) as usize, (hi[1] - lo[1] + 1) as usize);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); ni * nj];
    for &i in &ground {
        let c = cell_of(&points[i]);
        members[(c[1] - lo[1]) as usize * ni + (c[0] - lo[0]) as usize].push(i);
    }
    let mut cells: Vec<Cell> = members
        .iter()
        .map(|m| {
            let Some(&first) = m.first() else {
                return Cell::Empty;
            };
            let class = classes[first].0;
            let (low, high) = m.iter().fold((f32::MAX, f32::MIN), |(l, h), &i| {
                (l.min(points[i][2]), h.max(points[i][2]))
            });
            let one_class = m.iter().all(|&i| classes[i].0 == class);
            if one_class && high - low <= CELL_RELIEF_M {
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
    // 3. Rectangles grown greedily, along x then y, while one class and planar.
    let mut taken = vec![false; ni * nj];
    let corner = |i: usize, j: usize| -> [f64; 2] {
        [
            (lo[0] + i as i64) as f64 * cell_m - origin[0],
            (lo[1] + j as i64) as f64 * cell_m - origin[1],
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
                plane_through(points, &chosen, corner(i, j))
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
            let Some(plane) = plane.filter(|_| w * h >= MIN_CELLS && samples >= 3) else {
                continue;
            };
            for c in rect {
                taken[c] = true;
                for &m in &members[c] {
                    out.covered[m] = true;
                }
            }
            let (min, max) = (corner(i, j), corner(i + w, j + h));
            out.patches.push(Patch {
                min: min.map(|v| v as f32),
                max: max.map(|v| v as f32),
                plane: plane.map(|v| v as f32),
                class,
            });
        }
    }
    out
}

/// The plane z = a + b·(x − x₀) + c·(y − y₀) that fits `chosen` of `points` (least squares,
/// slopes pulled slightly towards level so that a strip one cell wide stays determined), as
/// [a, b, c]; `None` where a point lies farther from it than [`PLANE_TOLERANCE_M`]. No points:
/// `Some` of a level plane at 0 (an adopted cell alone, which no patch is made of).
fn plane_through(points: &[[f32; 3]], chosen: &[usize], origin: [f64; 2]) -> Option<[f64; 3]> {
    if chosen.is_empty() {
        return Some([0.0; 3]);
    }
    let n = chosen.len() as f64;
    let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    let row = |i: usize| {
        let p = &points[i];
        Vector3::new(1.0, p[0] as f64 - origin[0], p[1] as f64 - origin[1])
    };
    for &i in chosen {
        let r = row(i);
        a += r * r.transpose();
        b += r * points[i][2] as f64;
    }
    // (A slope prior of about 1 in 10 over a metre: weak against a patch's spread.)
    let ridge = 1e-2 * n;
    a[(1, 1)] += ridge;
    a[(2, 2)] += ridge;
    let plane = a.cholesky()?.solve(&b);
    let fits = chosen
        .iter()
        .all(|&i| (row(i).dot(&plane) - points[i][2] as f64).abs() <= PLANE_TOLERANCE_M);
    fits.then_some([plane[0], plane[1], plane[2]])
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let p = ground_patches(&points, &classes, &flat, [0.0; 3], cell);
        assert!(!p.patches.is_empty());
        // Each covered point lies in a patch of its class, at its height; the road cell is
        // no patch; the greedy growth leaves at most a strip of two cells as points.
        let mut uncovered = 0;
        for (k, q) in points.iter().enumerate() {
            let holder = p.patches.iter().find(|r| {
                (r.min[0]..r.max[0]).contains(&q[0]) && (r.min[1]..r.max[1]).contains(&q[1])
            });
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
            assert!((r.height_at(q[0], q[1]) - 0.15).abs() < 1e-3);
        }
        assert!(uncovered <= 2, "{uncovered} sidewalk points left as points");
        // Patches do not overlap, and the empty cell amid the sidewalk is covered too.
        let area: f32 = p
            .patches
            .iter()
            .map(|r| (r.max[0] - r.min[0]) * (r.max[1] - r.min[1]))
            .sum();
        let cells = (98 - uncovered) as f32 + 1.0;
        assert!(
            (area - cells * 0.01).abs() < 1e-3,
            "area {area} for {cells} cells"
        );
        let gap = [0.55, 0.55];
        assert!(p
            .patches
            .iter()
            .any(|r| (r.min[0]..r.max[0]).contains(&gap[0])
                && (r.min[1]..r.max[1]).contains(&gap[1])));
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
        let p = ground_patches(&points, &classes, &flat, [0.0; 3], 0.1);
        assert!(p.covered.iter().all(|&c| c));
        for r in &p.patches {
            let spans = r.min[0] < 0.39 && r.max[0] > 0.41;
            assert!(!spans, "a patch spans the step: {r:?}");
        }
    }
}
