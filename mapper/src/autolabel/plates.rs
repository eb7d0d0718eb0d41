//! Tactile warning plates at a crosswalk's ends: beyond each end of its rectangle, on the
//! ramp and sidewalk (not the flat road), the cells whose intensity stands out from that
//! ground's median; the largest connected patch of them, when big enough, is the plate.

use super::crosswalks::FoundCrosswalk;
use super::surface::GroundRaster;

/// A plate found: its rectangle (closed ring, metres) and which end of its crosswalk.
#[derive(Debug, Clone, PartialEq)]
pub struct FoundPlate {
    /// Corners, metres, first repeated last.
    pub ring_m: Vec<[f64; 2]>,
    /// Index of the crosswalk in the found list.
    pub crosswalk: usize,
    /// `start` (the end the ring's first corner lies at) or `end`.
    pub role: &'static str,
}

/// How far beyond a crosswalk's end to look, metres.
const SEARCH_M: f64 = 2.5;
/// Intensity difference from the surrounding pavement that marks a plate.
const CONTRAST: f32 = 0.08;
/// Smallest plate, square metres.
const MIN_AREA_M2: f64 = 0.3;

/// The plates at both ends of every crosswalk; `flat_road[c]` marks the carriageway's cells.
pub fn plates(
    g: &GroundRaster,
    crosswalks: &[FoundCrosswalk],
    flat_road: &[bool],
) -> Vec<FoundPlate> {
    let mut out = Vec::new();
    for (k, cw) in crosswalks.iter().enumerate() {
        let r = &cw.ring_m;
        // Corners 0→1 and 3→2 run along one axis; find the walking axis (the long side).
        let side = |a: usize, b: usize| [r[b][0] - r[a][0], r[b][1] - r[a][1]];
        let (s01, s12) = (side(0, 1), side(1, 2));
        let len = |v: [f64; 2]| (v[0] * v[0] + v[1] * v[1]).sqrt();
        let (walk, across) = if len(s01) >= len(s12) {
            (s01, s12)
        } else {
            (s12, s01)
        };
        let (length, width) = (len(walk), len(across));
        let a = [walk[0] / length, walk[1] / length];
        let b = [across[0] / width, across[1] / width];
        let centre = [(r[0][0] + r[2][0]) / 2.0, (r[0][1] + r[2][1]) / 2.0];
        for (sign, role) in [(-1.0, "start"), (1.0, "end")] {
            if let Some(ring_m) =
                plate_at(g, flat_road, centre, a, b, length / 2.0, width / 2.0, sign)
            {
                out.push(FoundPlate {
                    ring_m,
                    crosswalk: k,
                    role,
                });
            }
        }
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn plate_at(
    g: &GroundRaster,
    flat_road: &[bool],
    centre: [f64; 2],
    a: [f64; 2],
    b: [f64; 2],
    half_length: f64,
    half_width: f64,
    sign: f64,
) -> Option<Vec<[f64; 2]>> {
    // The cells of the search window, in (along, across) steps of one cell.
    let step = g.cell_m;
    let (na, nb) = ((SEARCH_M / step) as i64, (2.0 * half_width / step) as i64);
    let mut cells = Vec::new();
    for i in 0..na {
        for j in 0..nb {
            let t = half_length - 0.2 + (i as f64 + 0.5) * step;
            let s = -half_width + (j as f64 + 0.5) * step;
            let p = [
                centre[0] + sign * t * a[0] + s * b[0],
                centre[1] + sign * t * a[1] + s * b[1],
            ];
            let c = g
                .cell_of(p)
                .filter(|c| !flat_road[*c] && g.intensity[*c].is_finite());
            cells.push(c);
        }
    }
    let mut values: Vec<f32> = cells.iter().flatten().map(|c| g.intensity[*c]).collect();
    if values.len() < 10 {
        return None;
    }
    values.sort_by(f32::total_cmp);
    let median = values[values.len() / 2];
    let odd: Vec<bool> = cells
        .iter()
        .map(|c| c.is_some_and(|c| (g.intensity[c] - median).abs() > CONTRAST))
        .collect();
    // The largest 4-connected patch of odd cells in the window.
    let mut seen = vec![false; odd.len()];
    let mut best: Vec<(i64, i64)> = Vec::new();
    for start in 0..odd.len() {
        if !odd[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        let mut patch = vec![(start as i64 / nb, start as i64 % nb)];
        let mut k = 0;
        while k < patch.len() {
            let (i, j) = patch[k];
            k += 1;
            for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (ni, nj) = (i + di, j + dj);
                let idx = (ni * nb + nj) as usize;
                if ni >= 0 && nj >= 0 && ni < na && nj < nb && odd[idx] && !seen[idx] {
                    seen[idx] = true;
                    patch.push((ni, nj));
                }
            }
        }
        if patch.len() > best.len() {
            best = patch;
        }
    }
    if (best.len() as f64) * step * step < MIN_AREA_M2 {
        return None;
    }
    let (i0, i1) = (
        best.iter().map(|c| c.0).min()?,
        best.iter().map(|c| c.0).max()? + 1,
    );
    let (j0, j1) = (
        best.iter().map(|c| c.1).min()?,
        best.iter().map(|c| c.1).max()? + 1,
    );
    let at = |i: i64, j: i64| {
        let t = half_length - 0.2 + i as f64 * step;
        let s = -half_width + j as f64 * step;
        [
            centre[0] + sign * t * a[0] + s * b[0],
            centre[1] + sign * t * a[1] + s * b[1],
        ]
    };
    let mut ring = vec![at(i0, j0), at(i1, j0), at(i1, j1), at(i0, j1)];
    if crate::annotation::signed_area(&[ring[0], ring[1], ring[2], ring[3], ring[0]]) < 0.0 {
        ring.reverse();
    }
    ring.push(ring[0]);
    Some(ring)
}
