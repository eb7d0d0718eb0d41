//! Curbs from height steps: where a road-level cell meets a raised cell within two cells, the
//! curb's face lies between them. The edge points are chained into polylines and simplified.

use super::surface::GroundRaster;
use crate::annotation::segment_distance;

/// A curb edge point: midway between a road cell and the raised cell it steps up to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// The point on the curb's face, metres.
    pub xy_m: [f64; 2],
    /// The raised cell (the curb's top).
    pub raised_cell: usize,
}

/// The curb edges: each low cell stepping up by at least `min_step_m` to a cell one or two
/// cells away (4-neighbours).
pub fn edges(g: &GroundRaster, road: &[bool], min_step_m: f64) -> Vec<Edge> {
    let (w, h) = (g.width as i64, g.height as i64);
    let mut out = Vec::new();
    for c in 0..g.width * g.height {
        if !road[c] || g.height_m[c].is_nan() {
            continue;
        }
        let (x, y) = ((c % g.width) as i64, (c / g.width) as i64);
        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            for k in 1..=2i64 {
                let (nx, ny) = (x + dx * k, y + dy * k);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    break;
                }
                let n = (ny * w + nx) as usize;
                if road[n] {
                    break;
                }
                let step = g.height_m[n] - g.height_m[c];
                if step.is_finite() && step as f64 >= min_step_m {
                    let (a, b) = (g.centre(c), g.centre(n));
                    let half = 0.5 / k as f64;
                    out.push(Edge {
                        xy_m: [a[0] + (b[0] - a[0]) * half, a[1] + (b[1] - a[1]) * half],
                        raised_cell: n,
                    });
                    break;
                }
            }
        }
    }
    out
}

/// The raised ground reached from the tops of the curbs without stepping down: a cell joins
/// from its neighbour when the two differ by at most `smooth_m` and it lies no more than
/// `band_m` below the level carried from the curb (which may sink by `slope` per metre, so a
/// sidewalk may follow a gently sloping street but a curb ramp's descent stops it).
pub fn raised_from_curbs(
    g: &GroundRaster,
    edges: &[Edge],
    smooth_m: f64,
    band_m: f64,
    slope: f64,
) -> Vec<bool> {
    let (w, h) = (g.width, g.height);
    let mut level = vec![f32::NAN; w * h];
    let mut queue = std::collections::VecDeque::new();
    for e in edges {
        if level[e.raised_cell].is_nan() {
            level[e.raised_cell] = g.height_m[e.raised_cell];
            queue.push_back(e.raised_cell);
        }
    }
    let sink = (slope * g.cell_m) as f32;
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w as i64 && y < h as i64;
    const SIDES: [(i64, i64); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];
    while let Some(c) = queue.pop_front() {
        let (x, y) = ((c % w) as i64, (c / w) as i64);
        // A cell at the brink (a neighbour lies below the band: the curb's face, a ramp's
        // foot) belongs to the raised ground but leads no further.
        let brink = SIDES.iter().any(|(dx, dy)| {
            inside(x + dx, y + dy)
                && g.height_m[((y + dy) * w as i64 + x + dx) as usize] < level[c] - band_m as f32
        });
        if brink {
            continue;
        }
        for (dx, dy) in SIDES {
            let (nx, ny) = (x + dx, y + dy);
            if !inside(nx, ny) {
                continue;
            }
            let n = ny as usize * w + nx as usize;
            let hn = g.height_m[n];
            if !level[n].is_nan() || hn.is_nan() {
                continue;
            }
            if (hn - g.height_m[c]).abs() <= smooth_m as f32 && hn >= level[c] - band_m as f32 {
                level[n] = hn.max(level[c] - sink);
                queue.push_back(n);
            }
        }
    }
    level.iter().map(|l| !l.is_nan()).collect()
}

/// One point per `cell_m` square (the mean of the points in it), in a fixed order, so a face
/// seen from both of its cells gives one line, not two interleaved ones.
pub fn thin(points: &[[f64; 2]], cell_m: f64) -> Vec<[f64; 2]> {
    let mut cells: std::collections::BTreeMap<(i64, i64), ([f64; 2], usize)> = Default::default();
    for p in points {
        let key = (
            (p[0] / cell_m).floor() as i64,
            (p[1] / cell_m).floor() as i64,
        );
        let e = cells.entry(key).or_insert(([0.0; 2], 0));
        e.0 = [e.0[0] + p[0], e.0[1] + p[1]];
        e.1 += 1;
    }
    cells
        .values()
        .map(|(s, n)| [s[0] / *n as f64, s[1] / *n as f64])
        .collect()
}

/// The edge points chained into polylines (points closer than `link_m` are neighbours), each
/// simplified to `tolerance_m` and kept when at least `min_length_m` long.
pub fn chain(
    points: &[[f64; 2]],
    link_m: f64,
    tolerance_m: f64,
    min_length_m: f64,
) -> Vec<Vec<[f64; 2]>> {
    let cell = link_m;
    let key = |p: [f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (i, p) in points.iter().enumerate() {
        grid.entry(key(*p)).or_default().push(i);
    }
    let near = |i: usize, used: &[bool]| -> Vec<usize> {
        let (kx, ky) = key(points[i]);
        let mut out = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &j in grid.get(&(kx + dx, ky + dy)).map_or(&[][..], |v| v) {
                    let d2 = (points[j][0] - points[i][0]).powi(2)
                        + (points[j][1] - points[i][1]).powi(2);
                    if j != i && !used[j] && d2 <= link_m * link_m {
                        out.push(j);
                    }
                }
            }
        }
        out.sort_by(|a, b| {
            let d = |j: usize| {
                (points[j][0] - points[i][0]).powi(2) + (points[j][1] - points[i][1]).powi(2)
            };
            d(*a).total_cmp(&d(*b)).then(a.cmp(b))
        });
        out
    };
    let mut used = vec![false; points.len()];
    let mut lines = Vec::new();
    // Start at ends (a point with at most one free neighbour) first, so chains run end to end.
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by_key(|&i| (near(i, &used).len(), i));
    for start in order {
        if used[start] {
            continue;
        }
        let mut line = vec![points[start]];
        used[start] = true;
        let mut at = start;
        while let Some(&next) = near(at, &used).first() {
            used[next] = true;
            line.push(points[next]);
            at = next;
        }
        let length: f64 = line.windows(2).map(|w| dist(w[0], w[1])).sum();
        if length >= min_length_m {
            lines.push(simplify(&line, tolerance_m));
        }
    }
    lines
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Douglas–Peucker simplification.
fn simplify(line: &[[f64; 2]], tolerance_m: f64) -> Vec<[f64; 2]> {
    if line.len() < 3 {
        return line.to_vec();
    }
    let (a, b) = (line[0], line[line.len() - 1]);
    let (mut worst, mut at) = (0.0, 0);
    for (i, p) in line.iter().enumerate().take(line.len() - 1).skip(1) {
        let d = segment_distance(a, b, *p);
        if d > worst {
            (worst, at) = (d, i);
        }
    }
    if worst <= tolerance_m {
        return vec![a, b];
    }
    let mut left = simplify(&line[..=at], tolerance_m);
    left.pop();
    left.extend(simplify(&line[at..], tolerance_m));
    left
}
