//! The point cloud type: positions kept exact at UTM scale, and optional per-point fields.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::taxonomy::{ClassId, LabelScheme};

/// An axis-aligned box in metres, in the frame of the cloud or map it bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Smallest x, y, z in metres.
    pub min: [f64; 3],
    /// Largest x, y, z in metres.
    pub max: [f64; 3],
}

impl Aabb {
    /// The empty box: grows to the first point added.
    pub const EMPTY: Aabb = Aabb {
        min: [f64::INFINITY; 3],
        max: [f64::NEG_INFINITY; 3],
    };

    /// True when no point was added.
    pub fn is_empty(&self) -> bool {
        self.min[0] > self.max[0]
    }

    /// Grows the box to hold `p` (metres).
    pub fn grow(&mut self, p: [f64; 3]) {
        for (k, v) in p.into_iter().enumerate() {
            self.min[k] = self.min[k].min(v);
            self.max[k] = self.max[k].max(v);
        }
    }

    /// Grows the box to hold `other`.
    pub fn union(&mut self, other: &Aabb) {
        if !other.is_empty() {
            self.grow(other.min);
            self.grow(other.max);
        }
    }

    /// True when the two boxes overlap in x and y (heights ignored), edges included.
    pub fn intersects_xy(&self, other: &Aabb) -> bool {
        !self.is_empty()
            && !other.is_empty()
            && self.min[0] <= other.max[0]
            && other.min[0] <= self.max[0]
            && self.min[1] <= other.max[1]
            && other.min[1] <= self.max[1]
    }
}

/// Raw per-point labels as a file stored them, with the scheme they are written in.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// Which scheme the ids belong to.
    pub scheme: LabelScheme,
    /// One id per point.
    pub ids: Vec<u32>,
}

/// A per-point field a format carried that has no slot of its own (kept, not interpreted).
#[derive(Debug, Clone, PartialEq)]
pub struct ExtraField {
    /// The field's name in the source file.
    pub name: String,
    /// One value per point.
    pub values: Vec<f64>,
}

/// Points with optional per-point fields. Positions are `origin + xyz` in metres: an `f64`
/// origin with `f32` offsets keeps millimetres at UTM scale (5e6 m) while halving memory.
///
/// Every `Some` field and every extra holds exactly one entry per point ([`PointCloud::check`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Origin of the offsets, metres, in the cloud's frame.
    pub origin: [f64; 3],
    /// Offsets from `origin`, metres.
    pub xyz: Vec<[f32; 3]>,
    /// Return strength in the source's units (KITTI 0..1, LAS 0..65535).
    pub intensity: Option<Vec<f32>>,
    /// Colour, 8 bits per channel.
    pub rgb: Option<Vec<[u8; 3]>>,
    /// Semantic labels in the scheme the file used.
    pub labels: Option<Labels>,
    /// Instance ids (SemanticKITTI's high 16 bits).
    pub instance: Option<Vec<u16>>,
    /// Unit surface normals.
    pub normal: Option<Vec<[f32; 3]>>,
    /// Per-point time stamps, nanoseconds.
    pub stamp_ns: Option<Vec<i64>>,
    /// Laser ring (beam) index.
    pub ring: Option<Vec<u16>>,
    /// Fields without a slot, kept so a round trip loses nothing.
    pub extras: Vec<ExtraField>,
    /// Coordinate reference system text the file carried (WKT, or `EPSG:n`), if any.
    pub crs: Option<String>,
}

impl PointCloud {
    /// A cloud of positions only (metres), with offsets taken from `origin`.
    pub fn from_points(origin: [f64; 3], points: impl IntoIterator<Item = [f64; 3]>) -> Self {
        let xyz = points
            .into_iter()
            .map(|p| {
                [
                    (p[0] - origin[0]) as f32,
                    (p[1] - origin[1]) as f32,
                    (p[2] - origin[2]) as f32,
                ]
            })
            .collect();
        PointCloud {
            origin,
            xyz,
            ..Default::default()
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }

    /// Position of point `i` in metres (`origin + offset`).
    pub fn point(&self, i: usize) -> [f64; 3] {
        let o = self.xyz[i];
        [
            self.origin[0] + o[0] as f64,
            self.origin[1] + o[1] as f64,
            self.origin[2] + o[2] as f64,
        ]
    }

    /// Bounds of all points, metres.
    pub fn bounds(&self) -> Aabb {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.xyz {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if self.is_empty() {
            return Aabb::EMPTY;
        }
        Aabb {
            min: std::array::from_fn(|k| self.origin[k] + lo[k] as f64),
            max: std::array::from_fn(|k| self.origin[k] + hi[k] as f64),
        }
    }

    /// Names of the fields present, in a fixed order (`x`, `y`, `z` first, extras last).
    pub fn field_names(&self) -> Vec<String> {
        let mut names: Vec<String> = ["x", "y", "z"].iter().map(|s| s.to_string()).collect();
        let optional = [
            ("intensity", self.intensity.is_some()),
            ("rgb", self.rgb.is_some()),
            ("label", self.labels.is_some()),
            ("instance", self.instance.is_some()),
            ("normal", self.normal.is_some()),
            ("stamp_ns", self.stamp_ns.is_some()),
            ("ring", self.ring.is_some()),
        ];
        names.extend(
            optional
                .iter()
                .filter(|(_, present)| *present)
                .map(|(n, _)| n.to_string()),
        );
        names.extend(self.extras.iter().map(|e| e.name.clone()));
        names
    }

    /// The priormap class of every point, when the cloud has labels.
    pub fn classes(&self) -> Option<Vec<ClassId>> {
        self.labels
            .as_ref()
            .map(|l| l.ids.iter().map(|&id| l.scheme.to_class(id)).collect())
    }

    /// Points per priormap class, indexed by class id (empty when there are no labels).
    pub fn class_counts(&self) -> Vec<(ClassId, usize)> {
        let Some(classes) = self.classes() else {
            return Vec::new();
        };
        let mut counts = [0usize; 256];
        for c in classes {
            counts[c.0 as usize] += 1;
        }
        counts
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(id, &n)| (ClassId(id as u8), n))
            .collect()
    }

    /// Reinterprets the labels as written in `scheme` (a file's own guess can be wrong).
    pub fn set_label_scheme(&mut self, scheme: LabelScheme) {
        if let Some(labels) = &mut self.labels {
            labels.scheme = scheme;
        }
    }

    /// Rewrites the labels into the priormap taxonomy.
    pub fn labels_to_priormap(&mut self) {
        if let Some(classes) = self.classes() {
            self.labels = Some(Labels {
                scheme: LabelScheme::Priormap,
                ids: classes.iter().map(|c| c.0 as u32).collect(),
            });
        }
    }

    /// Checks that every field holds one entry per point; returns the name of the first that
    /// does not.
    pub fn check(&self) -> Result<(), String> {
        let n = self.len();
        let lens = [
            ("intensity", self.intensity.as_ref().map(Vec::len)),
            ("rgb", self.rgb.as_ref().map(Vec::len)),
            ("label", self.labels.as_ref().map(|l| l.ids.len())),
            ("instance", self.instance.as_ref().map(Vec::len)),
            ("normal", self.normal.as_ref().map(Vec::len)),
            ("stamp_ns", self.stamp_ns.as_ref().map(Vec::len)),
            ("ring", self.ring.as_ref().map(Vec::len)),
        ];
        for (name, len) in lens {
            if let Some(len) = len {
                if len != n {
                    return Err(format!("field {name} has {len} entries for {n} points"));
                }
            }
        }
        for e in &self.extras {
            if e.values.len() != n {
                return Err(format!(
                    "field {} has {} entries for {n} points",
                    e.name,
                    e.values.len()
                ));
            }
        }
        Ok(())
    }

    /// The points at `indices`, in that order, with every field.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        fn pick<T: Copy>(v: &Option<Vec<T>>, idx: &[usize]) -> Option<Vec<T>> {
            v.as_ref().map(|v| idx.iter().map(|&i| v[i]).collect())
        }
        PointCloud {
            origin: self.origin,
            xyz: indices.iter().map(|&i| self.xyz[i]).collect(),
            intensity: pick(&self.intensity, indices),
            rgb: pick(&self.rgb, indices),
            labels: self.labels.as_ref().map(|l| Labels {
                scheme: l.scheme,
                ids: indices.iter().map(|&i| l.ids[i]).collect(),
            }),
            instance: pick(&self.instance, indices),
            normal: pick(&self.normal, indices),
            stamp_ns: pick(&self.stamp_ns, indices),
            ring: pick(&self.ring, indices),
            extras: self
                .extras
                .iter()
                .map(|e| ExtraField {
                    name: e.name.clone(),
                    values: indices.iter().map(|&i| e.values[i]).collect(),
                })
                .collect(),
            crs: self.crs.clone(),
        }
    }

    /// Moves the origin to `origin` (metres) without moving any point.
    pub fn set_origin(&mut self, origin: [f64; 3]) {
        let shift: [f64; 3] = std::array::from_fn(|k| self.origin[k] - origin[k]);
        for p in &mut self.xyz {
            for k in 0..3 {
                p[k] = (p[k] as f64 + shift[k]) as f32;
            }
        }
        self.origin = origin;
    }

    /// Applies `target_from_source` to every point and normal; the origin stays the origin
    /// of the target frame's offsets.
    pub fn transform(&mut self, target_from_source: &Isometry3<f64>) {
        let new_origin = target_from_source * Point3::from(Vector3::from(self.origin));
        let rotation = target_from_source.rotation;
        for p in &mut self.xyz {
            let v = rotation * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            *p = [v.x as f32, v.y as f32, v.z as f32];
        }
        if let Some(normals) = &mut self.normal {
            for n in normals {
                let v = rotation * Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
                *n = [v.x as f32, v.y as f32, v.z as f32];
            }
        }
        self.origin = [new_origin.x, new_origin.y, new_origin.z];
    }

    /// Appends `other`'s points (moved onto this cloud's origin). Fields present in only one of
    /// the two are dropped, except labels, whose schemes must agree (else they are dropped).
    pub fn append(&mut self, other: &PointCloud) {
        fn join<T: Clone>(a: &mut Option<Vec<T>>, b: &Option<Vec<T>>, a_was_empty: bool) {
            match (a.as_mut(), b) {
                (Some(a), Some(b)) => a.extend_from_slice(b),
                (None, Some(b)) if a_was_empty => *a = Some(b.clone()),
                _ => *a = None,
            }
        }
        let was_empty = self.is_empty();
        if was_empty {
            self.origin = other.origin;
        }
        let shift: [f64; 3] = std::array::from_fn(|k| other.origin[k] - self.origin[k]);
        self.xyz.extend(other.xyz.iter().map(|p| {
            [
                (p[0] as f64 + shift[0]) as f32,
                (p[1] as f64 + shift[1]) as f32,
                (p[2] as f64 + shift[2]) as f32,
            ]
        }));
        join(&mut self.intensity, &other.intensity, was_empty);
        join(&mut self.rgb, &other.rgb, was_empty);
        join(&mut self.instance, &other.instance, was_empty);
        join(&mut self.normal, &other.normal, was_empty);
        join(&mut self.stamp_ns, &other.stamp_ns, was_empty);
        join(&mut self.ring, &other.ring, was_empty);
        self.labels = match (self.labels.take(), &other.labels) {
            (Some(mut a), Some(b)) if a.scheme == b.scheme => {
                a.ids.extend_from_slice(&b.ids);
                Some(a)
            }
            (None, Some(b)) if was_empty => Some(b.clone()),
            _ => None,
        };
        if was_empty {
            self.extras = other.extras.clone();
            self.crs = other.crs.clone();
        } else {
            let mut kept = Vec::new();
            for mut e in std::mem::take(&mut self.extras) {
                if let Some(o) = other.extras.iter().find(|o| o.name == e.name) {
                    e.values.extend_from_slice(&o.values);
                    kept.push(e);
                }
            }
            self.extras = kept;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utm_scale_coordinates_keep_millimetres() {
        let origin = [500_000.0, 5_000_000.0, 100.0];
        let pts = [
            [500_123.456_7, 5_000_456.789, 101.234],
            [499_987.001, 4_999_900.002, 99.999],
        ];
        let cloud = PointCloud::from_points(origin, pts);
        for (i, p) in pts.iter().enumerate() {
            let q = cloud.point(i);
            for k in 0..3 {
                assert!((p[k] - q[k]).abs() < 1e-3, "{p:?} vs {q:?}");
            }
        }
    }

    #[test]
    fn append_moves_points_onto_one_origin() {
        let mut a = PointCloud::from_points([10.0, 0.0, 0.0], [[11.0, 1.0, 1.0]]);
        let b = PointCloud::from_points([1000.0, 0.0, 0.0], [[1001.0, 2.0, 2.0]]);
        a.append(&b);
        assert_eq!(a.len(), 2);
        assert!((a.point(1)[0] - 1001.0).abs() < 1e-4);
        assert_eq!(a.origin, [10.0, 0.0, 0.0]);
    }

    #[test]
    fn transform_moves_points_and_turns_normals() {
        let mut c = PointCloud::from_points([0.0; 3], [[1.0, 0.0, 0.0]]);
        c.normal = Some(vec![[1.0, 0.0, 0.0]]);
        let t = Isometry3::new(
            Vector3::new(5.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        c.transform(&t);
        let p = c.point(0);
        assert!((p[0] - 5.0).abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6);
        let n = c.normal.as_ref().unwrap()[0];
        assert!(n[0].abs() < 1e-6 && (n[1] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn check_names_the_short_field() {
        let mut c = PointCloud::from_points([0.0; 3], [[0.0; 3], [1.0; 3]]);
        c.ring = Some(vec![1]);
        assert!(c.check().unwrap_err().contains("ring"));
    }
}
