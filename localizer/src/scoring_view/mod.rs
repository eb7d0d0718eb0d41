//! The map view organized for rendering many particles: labelled points grouped into cubic
//! chunks, a BVH (obvhs) over the chunks' boxes for frustum culling, and within each chunk
//! the points ordered coarse to fine so that a prefix is an even subsample: distant chunks
//! render from a short prefix (level of detail). The ground and the wall of each chunk are
//! also cut into planar rectangles of one class ([`patches`]), drawn whole instead of their
//! points.

use std::collections::HashMap;
use std::time::Duration;

use foldhash::fast::FixedState;
use glam::Vec3A;
use obvhs::aabb::Aabb as BvhAabb;
use obvhs::bvh2::builder::build_bvh2;
use obvhs::bvh2::Bvh2;
use obvhs::BvhBuildParams;
use priormap_formats::taxonomy::ClassKind;
use priormap_formats::{ClassId, PointCloud};

pub mod patches;

use patches::chunk_patches;
pub use patches::Patch;

/// How the view is organized. Lengths in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewConfig {
    /// Side of a chunk (a cube), metres.
    pub chunk_m: f64,
    /// Point spacing of the finest level, metres (points are thinned to it).
    pub base_spacing_m: f64,
    /// Levels of detail, each twice the spacing of the one before.
    pub levels: usize,
}

impl Default for ViewConfig {
    /// 2 m chunks; 10 cm finest spacing; 6 levels (10 cm to 3.2 m).
    fn default() -> Self {
        ViewConfig {
            chunk_m: 2.0,
            base_spacing_m: 0.1,
            levels: 6,
        }
    }
}

/// One chunk: a run of the points drawn as points, finest level last, then a run of the
/// points its patches replace (for cameras that draw no patches), finest level last.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chunk {
    /// First point.
    pub start: u32,
    /// Points drawn as points up to the end of each level (coarsest first); the last ends
    /// the run.
    pub level_end: [u32; MAX_LEVELS],
    /// The points its patches replace, from the end of the first run up to the end of each
    /// level (coarsest first).
    pub covered_end: [u32; MAX_LEVELS],
    /// Its patches: indices into [`ScoringView::patches`], first and one past the last.
    pub patches: [u32; 2],
    /// Box, view frame (metres from the view's origin).
    pub min: [f32; 3],
    /// Box, view frame.
    pub max: [f32; 3],
    /// Whether every point lies on a horizontal surface ([`is_flat`]).
    pub flat: bool,
}

impl Chunk {
    /// All its points (finest level), those its patches replace with them.
    pub fn all_points(&self) -> std::ops::Range<usize> {
        self.start as usize..self.covered_end[MAX_LEVELS - 1] as usize
    }
}

/// The most levels of detail a view holds.
pub const MAX_LEVELS: usize = 6;

/// Labelled points ready to render (positions relative to `origin`, metres).
pub struct ScoringView {
    /// The view frame's origin in the map frame, metres.
    pub origin: [f64; 3],
    /// Point x, view frame, metres (structure of arrays, so projection vectorizes).
    pub x: Vec<f32>,
    /// Point y, view frame, metres.
    pub y: Vec<f32>,
    /// Point z, view frame, metres.
    pub z: Vec<f32>,
    /// Point classes.
    pub class: Vec<u8>,
    /// 1 where the point lies on a horizontal surface (a ground class other than the curb's
    /// face), else 0: its splat is foreshortened as the ground is.
    pub flat: Vec<u8>,
    /// The chunks.
    pub chunks: Vec<Chunk>,
    /// The chunks' patches of ground and walls ([`patches`]), chunk by chunk.
    pub patches: Vec<Patch>,
    /// Spacing of each level, metres (coarsest first).
    pub level_spacing_m: Vec<f32>,
    /// BVH over the chunk boxes.
    pub bvh: Bvh2,
}

impl ScoringView {
    /// Organizes the static labelled points of `cloud`; others are left out.
    pub fn new(cloud: &PointCloud, cfg: &ViewConfig) -> ScoringView {
        let levels = cfg.levels.clamp(1, MAX_LEVELS);
        let classes = cloud.classes().unwrap_or_default();
        let origin = cloud.origin;
        // 1. Thin to the finest spacing (first point per voxel) and bucket by chunk.
        // (Voxel keys hashed with foldhash's fixed state.)
        let key = |p: &[f32; 3], size: f64| voxel_key(&origin, p, size);
        let mut seen: HashMap<[i64; 3], (), FixedState> = HashMap::default();
        let mut by_chunk: HashMap<[i64; 3], Vec<usize>, FixedState> = HashMap::default();
        for (i, p) in cloud.xyz.iter().enumerate() {
            if !classes.get(i).is_some_and(|c| c.is_static_labelled()) {
                continue;
            }
            if seen.insert(key(p, cfg.base_spacing_m), ()).is_some() {
                continue;
            }
            let c = key(p, cfg.chunk_m);
            by_chunk.entry(c).or_default().push(i);
        }
        let mut chunk_keys: Vec<[i64; 3]> = by_chunk.keys().copied().collect();
        chunk_keys.sort_unstable();
        let level_spacing_m: Vec<f32> = (0..levels)
            .map(|l| (cfg.base_spacing_m * (1 << (levels - 1 - l)) as f64) as f32)
            .collect();
        // 2. Per chunk, its patches, then its points ordered by the coarsest level
        //    they represent: those drawn as points, then those the patches replace.
        let mut view = ScoringView {
            origin,
            x: Vec::new(),
            y: Vec::new(),
            z: Vec::new(),
            class: Vec::new(),
            flat: Vec::new(),
            chunks: Vec::with_capacity(chunk_keys.len()),
            patches: Vec::new(),
            level_spacing_m,
            bvh: Bvh2::default(),
        };
        for ck in chunk_keys {
            let members = &by_chunk[&ck];
            // The ground's and the wall's patches, and which points they replace.
            let positions: Vec<[f32; 3]> = members.iter().map(|&i| cloud.xyz[i]).collect();
            let member_classes: Vec<ClassId> = members.iter().map(|&i| classes[i]).collect();
            let flat: Vec<bool> = member_classes.iter().map(|&c| is_flat(c)).collect();
            let patched = chunk_patches(
                &positions,
                &member_classes,
                &flat,
                origin,
                cfg.base_spacing_m,
            );
            let (covered, drawn): (Vec<usize>, Vec<usize>) =
                (0..members.len()).partition(|&m| patched.covered[m]);
            let start = view.x.len() as u32;
            // The chunk's box holds its points and its patches' corners.
            let (mut min, mut max) = ([f32::MAX; 3], [f32::MIN; 3]);
            let mut hold = |p: [f32; 3]| {
                for k in 0..3 {
                    (min[k], max[k]) = (min[k].min(p[k]), max[k].max(p[k]));
                }
            };
            let mut level_ends = [[0u32; MAX_LEVELS]; 2];
            for (part, ends) in [drawn, covered].iter().zip(&mut level_ends) {
                let part_start = view.x.len() as u32;
                let part: Vec<usize> = part.iter().map(|&m| members[m]).collect();
                for (level, i) in levels_of(cloud, &part, &view.level_spacing_m) {
                    let p = cloud.xyz[i];
                    hold(p);
                    view.x.push(p[0]);
                    view.y.push(p[1]);
                    view.z.push(p[2]);
                    view.class.push(classes[i].0);
                    view.flat.push(u8::from(is_flat(classes[i])));
                    ends[level] = view.x.len() as u32;
                }
                // Empty levels end where the previous one does.
                for l in 0..MAX_LEVELS {
                    let previous = if l == 0 { part_start } else { ends[l - 1] };
                    ends[l] = ends[l].max(previous);
                }
            }
            let patch_start = view.patches.len() as u32;
            patched
                .patches
                .iter()
                .flat_map(Patch::corners)
                .for_each(hold);
            view.patches.extend_from_slice(&patched.patches);
            view.chunks.push(Chunk {
                start,
                level_end: level_ends[0],
                covered_end: level_ends[1],
                patches: [patch_start, view.patches.len() as u32],
                min,
                max,
                flat: flat.iter().all(|&f| f),
            });
        }
        // 3. The BVH over the chunk boxes.
        let boxes: Vec<BvhAabb> = view
            .chunks
            .iter()
            .map(|c| BvhAabb::new(Vec3A::from_array(c.min), Vec3A::from_array(c.max)))
            .collect();
        if !boxes.is_empty() {
            view.bvh = build_bvh2(
                &boxes,
                BvhBuildParams::fast_build(),
                &mut Duration::default(),
            );
        }
        view
    }

    /// Points held (finest level).
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the view holds no points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Points its patches replace (drawn only by cameras that draw no patches).
    pub fn patched_points(&self) -> usize {
        let last = MAX_LEVELS - 1;
        let patched = |c: &Chunk| (c.covered_end[last] - c.level_end[last]) as usize;
        self.chunks.iter().map(patched).sum()
    }

    /// Bytes its points and chunks take (the BVH aside).
    pub fn bytes(&self) -> usize {
        let per_point = 3 * std::mem::size_of::<f32>() + 2 * std::mem::size_of::<u8>();
        self.len() * per_point
            + self.chunks.len() * std::mem::size_of::<Chunk>()
            + self.patches.len() * std::mem::size_of::<Patch>()
    }

    /// Calls `visit(chunk)` for every chunk whose box is not wholly outside one of `planes`
    /// (view frame; a point p is inside where n·p + d ≥ 0 for every plane (n, d); at most 8
    /// planes). A node wholly inside a plane is not tested against it again below it, and
    /// nothing is allocated but for a BVH deeper than 64 levels.
    pub fn visit_chunks(&self, planes: &[([f32; 3], f32)], mut visit: impl FnMut(&Chunk)) {
        if self.chunks.is_empty() || self.bvh.nodes.is_empty() {
            return;
        }
        let planes = &planes[..planes.len().min(8)];
        // Per node still to visit, the planes its box may cross (a bit each).
        let mut stack = [(0u32, 0u8); 64];
        let mut spill: Vec<(u32, u8)> = Vec::new();
        stack[0] = (0, ((1u16 << planes.len()) - 1) as u8);
        let mut top = 1;
        loop {
            let (index, crossing) = if let Some(entry) = spill.pop() {
                entry
            } else if top > 0 {
                top -= 1;
                stack[top]
            } else {
                break;
            };
            let node = &self.bvh.nodes[index as usize];
            let (min, max) = (node.aabb.min.into(), node.aabb.max.into());
            let Some(crossing) = crossing_planes(planes, crossing, min, max) else {
                continue;
            };
            if node.prim_count == 0 {
                for child in [node.first_index, node.first_index + 1] {
                    if top < stack.len() {
                        stack[top] = (child, crossing);
                        top += 1;
                    } else {
                        spill.push((child, crossing));
                    }
                }
                continue;
            }
            // A leaf may hold several chunks: each is tested on its own box.
            for k in 0..node.prim_count {
                let id = self.bvh.primitive_indices[(node.first_index + k) as usize];
                let chunk = &self.chunks[id as usize];
                if crossing_planes(planes, crossing, chunk.min, chunk.max).is_some() {
                    visit(chunk);
                }
            }
        }
    }

    /// The class of point `i`.
    pub fn class_of(&self, i: usize) -> ClassId {
        ClassId(self.class[i])
    }
}

/// The points `members` of `cloud` with the coarsest level each represents, coarsest first:
/// each level's representative of a voxel is the point nearest its centre (the first point
/// would shift coarse renderings towards the scan order), one per voxel not represented at a
/// coarser level already; the rest are of the finest level.
fn levels_of(cloud: &PointCloud, members: &[usize], spacing_m: &[f32]) -> Vec<(usize, usize)> {
    let levels = spacing_m.len();
    let origin = cloud.origin;
    let key = |p: &[f32; 3], size: f64| voxel_key(&origin, p, size);
    let mut level_of: Vec<usize> = vec![levels - 1; members.len()];
    for (l, &spacing) in spacing_m[..levels - 1].iter().enumerate() {
        let size = spacing as f64;
        let mut nearest: HashMap<[i64; 3], (f64, usize), FixedState> = HashMap::default();
        for (m, &i) in members.iter().enumerate() {
            if level_of[m] < l {
                continue;
            }
            let p = &cloud.xyz[i];
            let k = key(p, size);
            let d2: f64 = (0..3)
                .map(|a| {
                    let centre = (k[a] as f64 + 0.5) * size - origin[a];
                    (p[a] as f64 - centre).powi(2)
                })
                .sum();
            let e = nearest.entry(k).or_insert((f64::MAX, m));
            if d2 < e.0 {
                *e = (d2, m);
            }
        }
        // A voxel already represented at a coarser level needs no new point.
        let represented: std::collections::HashSet<[i64; 3]> = members
            .iter()
            .enumerate()
            .filter(|(m, _)| level_of[*m] < l)
            .map(|(_, &i)| key(&cloud.xyz[i], size))
            .collect();
        for (k, (_, m)) in nearest {
            if !represented.contains(&k) {
                level_of[m] = level_of[m].min(l);
            }
        }
    }
    let mut ranked: Vec<(usize, usize)> = members
        .iter()
        .enumerate()
        .map(|(m, &i)| (level_of[m], i))
        .collect();
    ranked.sort_by_key(|r| r.0);
    ranked
}

/// The voxel of `size` metres holding `p` (view frame with `origin`): a floor without libm's
/// call (a truncating cast, one less where it rounded up).
#[inline]
pub(crate) fn voxel_key(origin: &[f64; 3], p: &[f32; 3], size: f64) -> [i64; 3] {
    std::array::from_fn(|k| {
        let v = (origin[k] + p[k] as f64) / size;
        let t = v as i64;
        t.saturating_sub(i64::from((t as f64) > v))
    })
}

/// Whether points of `class` lie on a horizontal surface (the ground classes, but for the
/// curb, most of whose points are its vertical face).
pub fn is_flat(class: ClassId) -> bool {
    class != ClassId::CURB && class.info().is_some_and(|c| c.kind == ClassKind::Ground)
}

/// Of the planes in the bits of `crossing` (inward normals n, offsets d: inside where
/// n·p + d ≥ 0), those the box `min`–`max` crosses; `None` when it lies wholly outside one
/// (its corner farthest along the normal is outside). A box wholly inside a plane (its
/// nearest corner is) drops it: the boxes within it are inside it too, the arithmetic being
/// monotonic in the corners.
fn crossing_planes(
    planes: &[([f32; 3], f32)],
    crossing: u8,
    min: [f32; 3],
    max: [f32; 3],
) -> Option<u8> {
    let mut still = crossing;
    for (i, (n, d)) in planes.iter().enumerate() {
        if crossing >> i & 1 == 0 {
            continue;
        }
        let corner = |far: bool| {
            let c: [f32; 3] =
                std::array::from_fn(|k| if (n[k] >= 0.0) == far { max[k] } else { min[k] });
            Vec3A::from_array(c).dot(Vec3A::from_array(*n)) + d
        };
        if corner(true) < 0.0 {
            return None;
        }
        if corner(false) >= 0.0 {
            still &= !(1 << i);
        }
    }
    Some(still)
}

/// A cloud of points `xyz` with priormap class ids `ids`, for tests.
#[cfg(test)]
pub(crate) fn labelled_cloud(xyz: Vec<[f32; 3]>, ids: Vec<u32>) -> PointCloud {
    PointCloud {
        xyz,
        labels: Some(priormap_formats::cloud::Labels {
            scheme: priormap_formats::LabelScheme::Priormap,
            ids,
        }),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// Whether the box lies wholly outside one of the planes: its corner farthest along the
    /// plane's normal is.
    fn outside(planes: &[([f32; 3], f32)], min: [f32; 3], max: [f32; 3]) -> bool {
        planes.iter().any(|(n, d)| {
            let far: [f32; 3] = std::array::from_fn(|k| if n[k] >= 0.0 { max[k] } else { min[k] });
            Vec3A::from_array(far).dot(Vec3A::from_array(*n)) + d < 0.0
        })
    }

    #[test]
    fn the_chunks_visited_are_those_not_wholly_outside_a_plane() {
        // Scattered points over 120 × 80 × 10 m, a few thousand chunks.
        let (mut xyz, mut ids) = (Vec::new(), Vec::new());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut next = move || rng.random::<f32>();
        for _ in 0..60_000 {
            xyz.push([next() * 120.0 - 60.0, next() * 80.0 - 40.0, next() * 10.0]);
            ids.push(ClassId::SIDEWALK.0 as u32);
        }
        let cloud = labelled_cloud(xyz, ids);
        let view = ScoringView::new(&cloud, &ViewConfig::default());
        assert!(view.chunks.len() > 1000);
        for trial in 0..200 {
            // Six planes of random normals through points near the middle: some trials see
            // nothing, some most of the map.
            let planes: Vec<([f32; 3], f32)> = (0..6)
                .map(|_| {
                    let n = Vec3A::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize();
                    let through = Vec3A::new(next() * 40.0 - 20.0, next() * 30.0 - 15.0, 5.0);
                    (n.to_array(), -n.dot(through))
                })
                .take(1 + trial % 6)
                .collect();
            let mut visited = Vec::new();
            view.visit_chunks(&planes, |c| visited.push(c.start));
            visited.sort_unstable();
            let mut expected: Vec<u32> = view
                .chunks
                .iter()
                .filter(|c| !outside(&planes, c.min, c.max))
                .map(|c| c.start)
                .collect();
            expected.sort_unstable();
            assert_eq!(visited, expected, "trial {trial}");
        }
    }
}
