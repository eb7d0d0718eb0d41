//! Ray casting against the truth mesh through a BVH (obvhs).

use std::time::Duration;

use glam::Vec3A;
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::bvh2::Bvh2;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

use super::mesh::TriMesh;

/// A BVH over a mesh's triangles.
pub struct Caster {
    bvh: Bvh2,
    tris: Vec<Triangle>,
}

/// Where a ray first met the mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray, metres.
    pub range_m: f32,
    /// The triangle hit (index into the mesh).
    pub triangle: usize,
    /// Cosine between the ray and the surface normal (1 = head on).
    pub cos_incidence: f32,
}

impl Caster {
    /// Builds the BVH.
    pub fn new(mesh: &TriMesh) -> Caster {
        let tris: Vec<Triangle> = (0..mesh.len())
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                Triangle {
                    v0: Vec3A::from_array(a),
                    v1: Vec3A::from_array(b),
                    v2: Vec3A::from_array(c),
                }
            })
            .collect();
        let bvh = build_bvh2_from_tris(
            &tris,
            BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        Caster { bvh, tris }
    }

    /// The first hit of the ray from `origin` along unit `dir` within `max_range_m`.
    pub fn cast(&self, origin: [f32; 3], dir: [f32; 3], max_range_m: f32) -> Option<Hit> {
        let ray = Ray::new(
            Vec3A::from_array(origin),
            Vec3A::from_array(dir),
            0.0,
            max_range_m,
        );
        let mut hit = RayHit::none();
        if !self.bvh.ray_traverse(ray, &mut hit, |r, id| {
            self.tris[self.bvh.primitive_indices[id] as usize].intersect(r)
        }) {
            return None;
        }
        let triangle = self.bvh.primitive_indices[hit.primitive_id as usize] as usize;
        let normal = self.tris[triangle].compute_normal();
        Some(Hit {
            range_m: hit.t,
            triangle,
            cos_incidence: normal.dot(Vec3A::from_array(dir)).abs(),
        })
    }
}
