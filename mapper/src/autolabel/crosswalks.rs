//! Crosswalks from paint: road-level cells brighter than the asphalt (an Otsu threshold over
//! the road's intensities, so any sensor's units work) form blobs; bar-shaped blobs are
//! stripes; three or more parallel stripes side by side, evenly spaced, are one crosswalk,
//! whose rectangle and walking direction follow from them.

use super::surface::GroundRaster;

/// Settings of the stripe search, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct StripeConfig {
    /// Narrowest stripe, metres.
    pub min_width_m: f64,
    /// Widest stripe, metres.
    pub max_width_m: f64,
    /// Shortest stripe, metres.
    pub min_length_m: f64,
    /// Largest angle between stripes of one crosswalk, degrees.
    pub max_angle_deg: f64,
    /// Largest gap between neighbouring stripes' edges, metres.
    pub max_gap_m: f64,
    /// Fewest stripes of a crosswalk.
    pub min_stripes: usize,
}

impl Default for StripeConfig {
    fn default() -> Self {
        StripeConfig {
            min_width_m: 0.25,
            max_width_m: 1.0,
            min_length_m: 1.0,
            max_angle_deg: 10.0,
            max_gap_m: 1.2,
            min_stripes: 3,
        }
    }
}

/// A painted bar: centre, unit long axis, length and width, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stripe {
    /// Centre, metres.
    pub centre_m: [f64; 2],
    /// Unit vector along the bar.
    pub axis: [f64; 2],
    /// Extent along the axis, metres.
    pub length_m: f64,
    /// Extent across it, metres.
    pub width_m: f64,
}

/// A crosswalk found: its rectangle (counter-clockwise, closed), the walking direction and
/// how many stripes made it.
#[derive(Debug, Clone, PartialEq)]
pub struct FoundCrosswalk {
    /// Corners, metres, first repeated last.
    pub ring_m: Vec<[f64; 2]>,
    /// Bearing of the walking direction (the rectangle's long side), degrees east of north,
    /// 0–180.
    pub bearing_deg: f64,
    /// Stripes.
    pub stripes: usize,
}

/// The Otsu threshold of `values` (NaN ignored) and how well it separates them (between-class
/// over total variance, 0–1).
pub fn otsu(values: &[f32]) -> Option<(f32, f64)> {
    let v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let (lo, hi) = v
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), x| {
            (a.min(*x), b.max(*x))
        });
    if v.len() < 10 || hi <= lo {
        return None;
    }
    const BINS: usize = 256;
    let mut hist = [0usize; BINS];
    for x in &v {
        hist[(((x - lo) / (hi - lo)) * (BINS - 1) as f32) as usize] += 1;
    }
    let n = v.len() as f64;
    let mean_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, c)| i as f64 * *c as f64)
        .sum::<f64>()
        / n;
    let var_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, c)| (i as f64 - mean_all).powi(2) * *c as f64)
        .sum::<f64>()
        / n;
    let (mut best, mut at) = (0.0, 0);
    let (mut w0, mut sum0) = (0.0, 0.0);
    for (i, c) in hist.iter().enumerate().take(BINS - 1) {
        w0 += *c as f64 / n;
        sum0 += i as f64 * *c as f64 / n;
        if w0 <= 0.0 || w0 >= 1.0 {
            continue;
        }
        let m0 = sum0 / w0;
        let m1 = (mean_all - sum0) / (1.0 - w0);
        let between = w0 * (1.0 - w0) * (m0 - m1).powi(2);
        if between > best {
            (best, at) = (between, i);
        }
    }
    let threshold = lo + (at as f32 + 1.0) / (BINS - 1) as f32 * (hi - lo);
    Some((threshold, if var_all > 0.0 { best / var_all } else { 0.0 }))
}

/// The bar-shaped blobs of `bright` cells (8-connected).
pub fn stripes(g: &GroundRaster, bright: &[bool], cfg: &StripeConfig) -> Vec<Stripe> {
    let (w, h) = (g.width, g.height);
    let mut seen = vec![false; w * h];
    let mut out = Vec::new();
    for start in 0..w * h {
        if !bright[start] || seen[start] {
            continue;
        }
        let mut blob = vec![start];
        seen[start] = true;
        let mut k = 0;
        while k < blob.len() {
            let c = blob[k];
            k += 1;
            let (x, y) = ((c % w) as i64, (c / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx >= 0 && ny >= 0 && nx < w as i64 && ny < h as i64 {
                        let n = ny as usize * w + nx as usize;
                        if bright[n] && !seen[n] {
                            seen[n] = true;
                            blob.push(n);
                        }
                    }
                }
            }
        }
        if let Some(s) = bar(g, &blob, cfg) {
            out.push(s);
        }
    }
    out
}

/// The blob as a bar, if it is one: principal axes, extents, and a filled rectangle.
fn bar(g: &GroundRaster, blob: &[usize], cfg: &StripeConfig) -> Option<Stripe> {
    let pts: Vec<[f64; 2]> = blob.iter().map(|c| g.centre(*c)).collect();
    let n = pts.len() as f64;
    let mean = pts
        .iter()
        .fold([0.0; 2], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n]);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
        (sxx, sxy, syy) = (sxx + dx * dx, sxy + dx * dy, syy + dy * dy);
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = [angle.cos(), angle.sin()];
    let (mut u0, mut u1, mut v0, mut v1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in &pts {
        let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
        let (u, v) = (dx * axis[0] + dy * axis[1], -dx * axis[1] + dy * axis[0]);
        (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
    }
    let (length_m, width_m) = (u1 - u0 + g.cell_m, v1 - v0 + g.cell_m);
    let filled = n * g.cell_m * g.cell_m / (length_m * width_m);
    let ok = width_m >= cfg.min_width_m
        && width_m <= cfg.max_width_m
        && length_m >= cfg.min_length_m
        && length_m >= 2.0 * width_m
        && filled >= 0.6;
    let centre = [
        mean[0] + (u0 + u1) / 2.0 * axis[0] - (v0 + v1) / 2.0 * axis[1],
        mean[1] + (u0 + u1) / 2.0 * axis[1] + (v0 + v1) / 2.0 * axis[0],
    ];
    ok.then_some(Stripe {
        centre_m: centre,
        axis,
        length_m,
        width_m,
    })
}

/// Stripes grouped into crosswalks (see the module text).
pub fn group(stripes: &[Stripe], cfg: &StripeConfig) -> Vec<FoundCrosswalk> {
    let n = stripes.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        p[i] = r;
        r
    }
    let cos_max = cfg.max_angle_deg.to_radians().cos();
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&stripes[i], &stripes[j]);
            let dot = a.axis[0] * b.axis[0] + a.axis[1] * b.axis[1];
            if dot.abs() < cos_max {
                continue;
            }
            let d = [b.centre_m[0] - a.centre_m[0], b.centre_m[1] - a.centre_m[1]];
            let along = (d[0] * a.axis[0] + d[1] * a.axis[1]).abs();
            let across = (-d[0] * a.axis[1] + d[1] * a.axis[0]).abs();
            let gap = across - (a.width_m + b.width_m) / 2.0;
            let aligned = along <= 0.25 * a.length_m.min(b.length_m);
            if aligned && gap > 0.0 && gap <= cfg.max_gap_m {
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for i in 0..n {
        let r = root(&mut parent, i);
        groups.entry(r).or_default().push(i);
    }
    groups
        .values()
        .filter(|m| m.len() >= cfg.min_stripes)
        .map(|m| rectangle(stripes, m))
        .collect()
}

/// The rectangle that holds a group's stripes, in the first stripe's axes, widened at both
/// ends of the row by the mean gap (the paint starts and ends a gap short of the curb).
fn rectangle(stripes: &[Stripe], members: &[usize]) -> FoundCrosswalk {
    let axis = stripes[members[0]].axis;
    let normal = [-axis[1], axis[0]];
    let origin = stripes[members[0]].centre_m;
    let (mut u0, mut u1, mut v0, mut v1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let mut centres_v = Vec::new();
    for &m in members {
        let s = &stripes[m];
        let d = [s.centre_m[0] - origin[0], s.centre_m[1] - origin[1]];
        let (u, v) = (
            d[0] * axis[0] + d[1] * axis[1],
            d[0] * normal[0] + d[1] * normal[1],
        );
        (u0, u1) = (u0.min(u - s.length_m / 2.0), u1.max(u + s.length_m / 2.0));
        (v0, v1) = (v0.min(v - s.width_m / 2.0), v1.max(v + s.width_m / 2.0));
        centres_v.push(v);
    }
    centres_v.sort_by(f64::total_cmp);
    let mean_width =
        members.iter().map(|m| stripes[*m].width_m).sum::<f64>() / members.len() as f64;
    let pitch = (centres_v[centres_v.len() - 1] - centres_v[0]) / (centres_v.len() - 1) as f64;
    let gap = (pitch - mean_width).max(0.0);
    (v0, v1) = (v0 - gap / 2.0, v1 + gap / 2.0);
    let at = |u: f64, v: f64| {
        [
            origin[0] + u * axis[0] + v * normal[0],
            origin[1] + u * axis[1] + v * normal[1],
        ]
    };
    let ring_m = vec![at(u0, v0), at(u1, v0), at(u1, v1), at(u0, v1), at(u0, v0)];
    // The walking direction runs along the rectangle's long side.
    let walk = if u1 - u0 >= v1 - v0 { axis } else { normal };
    let bearing_deg = walk[0].atan2(walk[1]).to_degrees().rem_euclid(180.0);
    FoundCrosswalk {
        ring_m,
        bearing_deg,
        stripes: members.len(),
    }
}
