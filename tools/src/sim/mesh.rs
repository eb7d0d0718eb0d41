//! The truth mesh: triangles with a class and a material each, built from the plan (a
//! heightfield for the ground, façades, kerbs and stairs; boxes and cylinders for objects).

use priormap_formats::ClassId;

use super::layout::{Material, Object, Plan, Solid, Surface};

/// Ground cells are this size; every plan edge lies on this grid, metres.
pub const CELL_M: f64 = 0.05;

/// Triangles with per-triangle class and material, in the map frame (metres).
#[derive(Debug, Clone, Default)]
pub struct TriMesh {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Class of each triangle.
    pub class: Vec<ClassId>,
    /// Material of each triangle.
    pub material: Vec<Material>,
}

impl TriMesh {
    /// Adds a quad `a b c d` (counter-clockwise) as two triangles.
    pub fn quad(&mut self, q: [[f64; 3]; 4], class: ClassId, material: Material) {
        let base = self.positions.len() as u32;
        self.positions
            .extend(q.iter().map(|v| [v[0] as f32, v[1] as f32, v[2] as f32]));
        self.triangles.push([base, base + 1, base + 2]);
        self.triangles.push([base, base + 2, base + 3]);
        self.class.extend([class, class]);
        self.material.extend([material, material]);
    }

    /// Adds an object's surface.
    pub fn object(&mut self, o: &Object) {
        match o.solid {
            Solid::Box { min, max } => {
                let c = |i: usize| {
                    [
                        if i & 1 == 0 { min[0] } else { max[0] },
                        if i & 2 == 0 { min[1] } else { max[1] },
                        if i & 4 == 0 { min[2] } else { max[2] },
                    ]
                };
                for f in [
                    [0, 2, 3, 1],
                    [4, 5, 7, 6],
                    [0, 1, 5, 4],
                    [2, 6, 7, 3],
                    [0, 4, 6, 2],
                    [1, 3, 7, 5],
                ] {
                    self.quad([c(f[0]), c(f[1]), c(f[2]), c(f[3])], o.class, o.material);
                }
            }
            Solid::Cylinder {
                base,
                radius_m,
                height_m,
            } => {
                const SIDES: usize = 12;
                let at = |k: usize, z: f64| {
                    let a = k as f64 * std::f64::consts::TAU / SIDES as f64;
                    [
                        base[0] + radius_m * a.cos(),
                        base[1] + radius_m * a.sin(),
                        z,
                    ]
                };
                let top = base[2] + height_m;
                for k in 0..SIDES {
                    self.quad(
                        [
                            at(k, base[2]),
                            at(k + 1, base[2]),
                            at(k + 1, top),
                            at(k, top),
                        ],
                        o.class,
                        o.material,
                    );
                    let b = self.positions.len() as u32;
                    for v in [[base[0], base[1], top], at(k, top), at(k + 1, top)] {
                        self.positions.push([v[0] as f32, v[1] as f32, v[2] as f32]);
                    }
                    self.triangles.push([b, b + 1, b + 2]);
                    self.class.push(o.class);
                    self.material.push(o.material);
                }
            }
        }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles.len()
    }

    /// True when there are no triangles.
    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// The corners of triangle `t`.
    pub fn corners(&self, t: usize) -> [[f32; 3]; 3] {
        self.triangles[t].map(|i| self.positions[i as usize])
    }
}

/// The class a vertical face between two surfaces takes: that of the higher one, with the
/// walkable surfaces' sides being kerb.
fn face_class(higher: &Surface) -> ClassId {
    match higher.class {
        ClassId::SIDEWALK
        | ClassId::TACTILE_GUIDING
        | ClassId::TACTILE_WARNING
        | ClassId::CURB_RAMP => ClassId::CURB,
        c => c,
    }
}

fn same_flat(a: &Surface, b: &Surface) -> bool {
    a.class == b.class
        && a.material == b.material
        && a.z_m == b.z_m
        && a.slope == [0.0, 0.0]
        && b.slope == [0.0, 0.0]
}

/// Height of a surface sampled at its cell centre `c`, at point (x, y).
fn z_at(s: &Surface, c: [f64; 2], x: f64, y: f64) -> f64 {
    s.z_m + s.slope[0] * (x - c[0]) + s.slope[1] * (y - c[1])
}

fn flat_quad(mesh: &mut TriMesh, x0: f64, x1: f64, y0: f64, y1: f64, s: &Surface) {
    mesh.quad(
        [
            [x0, y0, s.z_m],
            [x1, y0, s.z_m],
            [x1, y1, s.z_m],
            [x0, y1, s.z_m],
        ],
        s.class,
        s.material,
    );
}

/// Builds the truth mesh of `plan`.
pub fn build(plan: &Plan) -> TriMesh {
    let e = plan.params.extent_m;
    let n = (2.0 * e / CELL_M).round() as usize;
    let center = |i: usize| -e + (i as f64 + 0.5) * CELL_M;
    let edge = |i: usize| -e + i as f64 * CELL_M;
    let mut mesh = TriMesh::default();
    let mut prev: Vec<Surface> = Vec::new();
    let mut open: Vec<(usize, usize, usize, Surface)> = Vec::new();
    // Open vertical-face runs along the x boundaries: (start row, left, right) per boundary.
    let mut runs: Vec<Option<(usize, Surface, Surface)>> = vec![None; n];
    let close_run =
        |mesh: &mut TriMesh, i: usize, run: (usize, Surface, Surface), end_row: usize| {
            let (j0, l, r) = run;
            let x = edge(i + 1);
            let (lo, hi) = if l.z_m < r.z_m { (l, r) } else { (r, l) };
            let (y0, y1) = (edge(j0), edge(end_row));
            let q = if l.z_m > r.z_m {
                [
                    [x, y0, lo.z_m],
                    [x, y1, lo.z_m],
                    [x, y1, hi.z_m],
                    [x, y0, hi.z_m],
                ]
            } else {
                [
                    [x, y1, lo.z_m],
                    [x, y0, lo.z_m],
                    [x, y0, hi.z_m],
                    [x, y1, hi.z_m],
                ]
            };
            mesh.quad(q, face_class(&hi), hi.material);
        };
    for j in 0..n {
        let y = center(j);
        let row: Vec<Surface> = (0..n).map(|i| plan.surface_at(center(i), y)).collect();
        // Ground: merge runs of equal cells along the row; flat runs also merge with the same
        // run of the rows before (open rectangles), so the ground is a few thousand quads.
        let mut still_open: Vec<(usize, usize, usize, Surface)> = Vec::new();
        let mut i = 0;
        while i < n {
            let s = row[i];
            let mut k = i + 1;
            if s.slope[0] == 0.0 {
                while k < n
                    && row[k].class == s.class
                    && row[k].material == s.material
                    && row[k].z_m == s.z_m
                    && row[k].slope == s.slope
                {
                    k += 1;
                }
            }
            if s.slope == [0.0, 0.0] {
                let start = open
                    .iter()
                    .position(|&(oi, ok, _, os)| oi == i && ok == k && same_flat(&os, &s));
                let j0 = start.map_or(j, |p| open.swap_remove(p).2);
                still_open.push((i, k, j0, s));
            } else {
                let c = [center(i), y];
                let (x0, x1, y0, y1) = (edge(i), edge(k), edge(j), edge(j + 1));
                mesh.quad(
                    [
                        [x0, y0, z_at(&s, c, x0, y0)],
                        [x1, y0, z_at(&s, c, x1, y0)],
                        [x1, y1, z_at(&s, c, x1, y1)],
                        [x0, y1, z_at(&s, c, x0, y1)],
                    ],
                    s.class,
                    s.material,
                );
            }
            i = k;
        }
        for (oi, ok, oj, os) in std::mem::replace(&mut open, still_open) {
            flat_quad(&mut mesh, edge(oi), edge(ok), edge(oj), edge(j), &os);
        }
        // Vertical faces on x boundaries (between cells i and i+1 of this row).
        for i in 0..n - 1 {
            let (l, r) = (row[i], row[i + 1]);
            let xb = edge(i + 1);
            let (cl, cr) = ([center(i), y], [center(i + 1), y]);
            let step = (z_at(&l, cl, xb, y) - z_at(&r, cr, xb, y)).abs() > 1e-3;
            let continues = runs[i]
                .as_ref()
                .is_some_and(|(_, pl, pr)| same_flat(pl, &l) && same_flat(pr, &r));
            if !continues {
                if let Some(run) = runs[i].take() {
                    close_run(&mut mesh, i, run, j);
                }
            }
            if step && (l.slope != [0.0, 0.0] || r.slope != [0.0, 0.0]) {
                // Sloped neighbours: one face per cell, following the slope.
                let (y0, y1) = (edge(j), edge(j + 1));
                let (a0, a1, b0, b1) = (
                    z_at(&l, cl, xb, y0),
                    z_at(&l, cl, xb, y1),
                    z_at(&r, cr, xb, y0),
                    z_at(&r, cr, xb, y1),
                );
                let hi = if a0 + a1 > b0 + b1 { l } else { r };
                let q = if a0 + a1 > b0 + b1 {
                    [[xb, y0, b0], [xb, y1, b1], [xb, y1, a1], [xb, y0, a0]]
                } else {
                    [[xb, y1, a1], [xb, y0, a0], [xb, y0, b0], [xb, y1, b1]]
                };
                mesh.quad(q, face_class(&hi), hi.material);
            } else if step && runs[i].is_none() {
                runs[i] = Some((j, l, r));
            }
        }
        // Vertical faces on the y boundary between the previous row and this one.
        if !prev.is_empty() {
            let yb = edge(j);
            let mut i = 0;
            while i < n {
                let (s, nn) = (prev[i], row[i]);
                let c = center(i);
                let (cs, cn) = ([c, center(j - 1)], [c, y]);
                let gap = (z_at(&s, cs, c, yb) - z_at(&nn, cn, c, yb)).abs() > 1e-3;
                if !gap {
                    i += 1;
                    continue;
                }
                let mut k = i + 1;
                if same_flat(&s, &s) && same_flat(&nn, &nn) {
                    while k < n && same_flat(&prev[k], &s) && same_flat(&row[k], &nn) {
                        k += 1;
                    }
                }
                let (x0, x1) = (edge(i), edge(k));
                let (s0, s1, n0, n1) = (
                    z_at(&s, cs, x0, yb),
                    z_at(&s, cs, x1, yb),
                    z_at(&nn, cn, x0, yb),
                    z_at(&nn, cn, x1, yb),
                );
                let south_higher = s0 + s1 > n0 + n1;
                let hi = if south_higher { s } else { nn };
                let q = if south_higher {
                    [[x1, yb, n1], [x0, yb, n0], [x0, yb, s0], [x1, yb, s1]]
                } else {
                    [[x0, yb, s0], [x1, yb, s1], [x1, yb, n1], [x0, yb, n0]]
                };
                mesh.quad(q, face_class(&hi), hi.material);
                i = k;
            }
        }
        prev = row;
    }
    for (oi, ok, oj, os) in open {
        flat_quad(&mut mesh, edge(oi), edge(ok), edge(oj), edge(n), &os);
    }
    for (i, run) in runs.into_iter().enumerate() {
        if let Some(run) = run {
            close_run(&mut mesh, i, run, n);
        }
    }
    for o in &plan.objects {
        mesh.object(o);
    }
    mesh
}
