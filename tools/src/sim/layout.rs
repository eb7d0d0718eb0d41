//! The 2-D plan of a simulated intersection: what surface lies at every (x, y), which objects
//! stand where, and the annotation features (crosswalks, plates, sidewalks, turn areas,
//! destinations). Map frame: x east, y north, z up, metres; the road surface at the centre is
//! z = 0.

use priormap_formats::ClassId;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::params::{Layout as Kind, SceneParams};

/// What a surface is made of: decides LiDAR intensity and camera colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Material {
    /// Road asphalt.
    Asphalt,
    /// White road paint (zebra stripes, lane markings).
    Paint,
    /// Sidewalk concrete.
    Concrete,
    /// Kerb granite.
    Granite,
    /// Yellow tactile polymer (domes and bars).
    Tactile,
    /// Building façades and stairs.
    Brick,
    /// Poles, signal heads, signs.
    Metal,
    /// Leaves.
    Foliage,
    /// Tree trunks.
    Bark,
    /// Standing water.
    Water,
    /// Benches.
    Wood,
    /// People (dynamic occluders only).
    Cloth,
    /// Cars (dynamic occluders only).
    CarPaint,
}

impl Material {
    /// Colour a camera sees in daylight, sRGB: what a stereo rig's cloud is coloured with.
    /// Bright paint and plates on dark asphalt, as on a real street (the LiDAR's
    /// reflectivity orders the ground materials the same way).
    pub fn albedo(self) -> [u8; 3] {
        match self {
            Material::Asphalt => [58, 58, 62],
            Material::Paint => [232, 232, 226],
            Material::Concrete => [160, 156, 148],
            Material::Granite => [172, 170, 166],
            Material::Tactile => [230, 190, 40],
            Material::Brick => [150, 84, 62],
            Material::Metal => [120, 124, 128],
            Material::Foliage => [70, 110, 45],
            Material::Bark => [84, 62, 44],
            Material::Water => [40, 52, 60],
            Material::Wood => [140, 104, 70],
            Material::Cloth => [90, 70, 110],
            Material::CarPaint => [150, 30, 30],
        }
    }

    /// Diffuse LiDAR reflectivity, 0..1 (KITTI-like intensity at normal incidence).
    pub fn reflectivity(self) -> f32 {
        match self {
            Material::Asphalt => 0.08,
            Material::Paint => 0.62,
            Material::Concrete => 0.30,
            Material::Granite => 0.36,
            Material::Tactile => 0.46,
            Material::Brick => 0.24,
            Material::Metal => 0.55,
            Material::Foliage => 0.18,
            Material::Bark => 0.14,
            Material::Water => 0.02,
            Material::Wood => 0.28,
            Material::Cloth => 0.20,
            Material::CarPaint => 0.40,
        }
    }
}

/// The surface at one point of the plan: class, material, height (metres) and slope.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// Semantic class.
    pub class: ClassId,
    /// Material.
    pub material: Material,
    /// Height at the queried point, metres.
    pub z_m: f64,
    /// dz/dx and dz/dy (non-zero on curb ramps).
    pub slope: [f64; 2],
}

/// An axis-aligned rectangle in the plan, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// West edge.
    pub x0: f64,
    /// South edge.
    pub y0: f64,
    /// East edge.
    pub x1: f64,
    /// North edge.
    pub y1: f64,
}

impl Rect {
    /// The rectangle spanning two corners in any order.
    pub fn new(a: [f64; 2], b: [f64; 2]) -> Rect {
        Rect {
            x0: a[0].min(b[0]),
            y0: a[1].min(b[1]),
            x1: a[0].max(b[0]),
            y1: a[1].max(b[1]),
        }
    }

    /// True when (x, y) lies inside (west and south edges included).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }

    /// The four corners counter-clockwise from the south-west.
    pub fn ring(&self) -> [[f64; 2]; 4] {
        [
            [self.x0, self.y0],
            [self.x1, self.y0],
            [self.x1, self.y1],
            [self.x0, self.y1],
        ]
    }

    /// The centre.
    pub fn center(&self) -> [f64; 2] {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }
}

/// A crosswalk: its band on the road and the ramps (with plates) at both ends.
#[derive(Debug, Clone)]
pub struct Crosswalk {
    /// `cw_e`, `cw_w`, `cw_n`, `cw_s`: the arm it crosses.
    pub id: String,
    /// The painted band, kerb to kerb.
    pub band: Rect,
    /// True when people walk along y (the crosswalk crosses an east-west road).
    pub along_y: bool,
    /// Ramps at the two ends: the first is where the canonical direction starts (south or west).
    pub ramps: [Rect; 2],
    /// Tactile warning plates, in the same order (`start`, `end`).
    pub plates: [Rect; 2],
}

/// A box-shaped or cylindrical object standing in the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solid {
    /// A box from `min` to `max` (metres).
    Box {
        /// South-west-bottom corner.
        min: [f64; 3],
        /// North-east-top corner.
        max: [f64; 3],
    },
    /// A vertical cylinder.
    Cylinder {
        /// Centre of the base.
        base: [f64; 3],
        /// Radius, metres.
        radius_m: f64,
        /// Height, metres.
        height_m: f64,
    },
}

/// An object: shape, class, material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    /// Shape.
    pub solid: Solid,
    /// Semantic class.
    pub class: ClassId,
    /// Material.
    pub material: Material,
}

impl Object {
    /// A vertical cylinder standing on `base` (metres).
    pub fn cylinder(
        base: [f64; 3],
        radius_m: f64,
        height_m: f64,
        class: ClassId,
        material: Material,
    ) -> Object {
        Object {
            solid: Solid::Cylinder {
                base,
                radius_m,
                height_m,
            },
            class,
            material,
        }
    }

    /// A box from `min` to `max` (metres).
    pub fn cuboid(min: [f64; 3], max: [f64; 3], class: ClassId, material: Material) -> Object {
        Object {
            solid: Solid::Box { min, max },
            class,
            material,
        }
    }
}

/// A named place people walk to (annotation only).
#[derive(Debug, Clone)]
pub struct Destination {
    /// Its name.
    pub name: String,
    /// Where, metres.
    pub xy_m: [f64; 2],
}

/// The whole plan.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The parameters it was built from.
    pub params: SceneParams,
    /// Half the road width.
    pub half_road_m: f64,
    /// The crosswalks.
    pub crosswalks: Vec<Crosswalk>,
    /// Sidewalk polygons (one L per corner block, as rectangles).
    pub sidewalks: Vec<Rect>,
    /// Turn areas: the sidewalk squares at block corners.
    pub turn_areas: Vec<Rect>,
    /// Building footprints with their heights.
    pub buildings: Vec<(Rect, f64)>,
    /// Stairs: footprint, steps, rising toward +y (or -y when the flag is false).
    pub stairs: Option<(Rect, u32, bool)>,
    /// The guiding tactile strip (rectangles).
    pub guiding: Vec<Rect>,
    /// A puddle.
    pub water: Option<Rect>,
    /// Lane markings and stop lines (paint on road).
    pub markings: Vec<Rect>,
    /// Standing objects.
    pub objects: Vec<Object>,
    /// Destinations.
    pub destinations: Vec<Destination>,
}

const STAIR_RISE_M: f64 = 0.15;

impl Plan {
    /// Lays out the scene described by `params`, deterministically for its seed.
    pub fn new(params: &SceneParams) -> Plan {
        let p = params.clone();
        let hw = p.road_width_m / 2.0;
        let e = p.extent_m;
        let s = p.sidewalk_width_m;
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        let four_way = p.layout == Kind::FourWay;

        // Crosswalks: one across each arm, set back from the crossing road's kerb.
        let a = hw + p.crosswalk_setback_m;
        let b = a + p.crosswalk_width_m;
        let mut crosswalks = Vec::new();
        let mut arms: Vec<(&str, Rect, bool)> = vec![
            ("cw_e", Rect::new([a, -hw], [b, hw]), true),
            ("cw_w", Rect::new([-b, -hw], [-a, hw]), true),
            ("cw_s", Rect::new([-hw, -b], [hw, -a]), false),
        ];
        if four_way {
            arms.push(("cw_n", Rect::new([-hw, a], [hw, b]), false));
        }
        let (ramp, plate) = (p.curb_ramp_length_m, p.tactile_plate_depth_m);
        for (id, band, along_y) in arms {
            let (ramps, plates) = if along_y {
                (
                    [
                        Rect::new([band.x0, -hw - ramp], [band.x1, -hw]),
                        Rect::new([band.x0, hw], [band.x1, hw + ramp]),
                    ],
                    [
                        Rect::new([band.x0, -hw - plate], [band.x1, -hw]),
                        Rect::new([band.x0, hw], [band.x1, hw + plate]),
                    ],
                )
            } else {
                (
                    [
                        Rect::new([-hw - ramp, band.y0], [-hw, band.y1]),
                        Rect::new([hw, band.y0], [hw + ramp, band.y1]),
                    ],
                    [
                        Rect::new([-hw - plate, band.y0], [-hw, band.y1]),
                        Rect::new([hw, band.y0], [hw + plate, band.y1]),
                    ],
                )
            };
            crosswalks.push(Crosswalk {
                id: id.into(),
                band,
                along_y,
                ramps,
                plates,
            });
        }

        // Blocks: sidewalk Ls, turn areas, buildings behind them.
        let mut sidewalks = Vec::new();
        let mut turn_areas = Vec::new();
        let mut buildings = Vec::new();
        let quadrants: Vec<(f64, f64)> = if four_way {
            vec![(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
        } else {
            vec![(-1.0, -1.0), (1.0, -1.0)]
        };
        let height = |rng: &mut ChaCha8Rng| {
            rng.random_range(p.building_height_min_m..=p.building_height_max_m)
                .round()
        };
        for &(sx, sy) in &quadrants {
            sidewalks.push(Rect::new([sx * hw, sy * hw], [sx * e, sy * (hw + s)]));
            sidewalks.push(Rect::new([sx * hw, sy * (hw + s)], [sx * (hw + s), sy * e]));
            turn_areas.push(Rect::new(
                [sx * hw, sy * hw],
                [sx * (hw + s), sy * (hw + s)],
            ));
            let mid = hw + s + (e - hw - s) / 2.0;
            buildings.push((
                Rect::new([sx * (hw + s), sy * (hw + s)], [sx * mid, sy * e]),
                height(&mut rng),
            ));
            buildings.push((
                Rect::new([sx * mid, sy * (hw + s)], [sx * e, sy * e]),
                height(&mut rng),
            ));
        }
        if !four_way {
            // The north side of the through road is one long block.
            sidewalks.push(Rect::new([-e, hw], [e, hw + s]));
            let mid = 0.0;
            buildings.push((Rect::new([-e, hw + s], [mid, e]), height(&mut rng)));
            buildings.push((Rect::new([mid, hw + s], [e, e]), height(&mut rng)));
        }

        // Stairs in front of the first building's street façade (rising toward it).
        let stairs = p.stairs.then(|| {
            let (r, _) = buildings[0];
            let steps = 3;
            let depth = steps as f64 * 0.3;
            let cx = r.center()[0];
            let (y_face, toward_north) = if r.y0 > 0.0 {
                (r.y0, true)
            } else {
                (r.y1, false)
            };
            let y_out = if toward_north {
                y_face - depth
            } else {
                y_face + depth
            };
            (
                Rect::new([cx - 1.0, y_out], [cx + 1.0, y_face]),
                steps,
                toward_north,
            )
        });

        // Guiding strip: from the top of the first crosswalk's far ramp along the sidewalk.
        let cw = &crosswalks[0];
        let w = p.guiding_strip_width_m;
        let x_c = cw.band.center()[0];
        // 2 cm off the 5 cm grid, so the strip's edges never sit on a raster cell's centre.
        let y_line = hw + s * 0.6 + 0.02;
        let guiding = vec![
            Rect::new(
                [x_c - w / 2.0, hw + ramp],
                [x_c + w / 2.0, y_line + w / 2.0],
            ),
            Rect::new(
                [x_c + w / 2.0, y_line - w / 2.0],
                [e - 1.0, y_line + w / 2.0],
            ),
        ];

        // A puddle on the road by the south-west kerb.
        let water = p
            .water
            .then(|| Rect::new([-hw - 12.0, -hw + 0.2], [-hw - 10.6, -hw + 1.1]));

        // Lane markings: dashed dividers and centre lines outside the junction, stop lines.
        let mut markings = Vec::new();
        let lane = p.road_width_m / (2 * p.lanes_per_direction) as f64;
        let lines: Vec<f64> = (1..2 * p.lanes_per_direction)
            .map(|k| -hw + k as f64 * lane)
            .collect();
        for &o in &lines {
            let mut x = b + 2.0;
            while x + 3.0 < e {
                markings.push(Rect::new([x, o - 0.075], [x + 3.0, o + 0.075]));
                markings.push(Rect::new([-x - 3.0, o - 0.075], [-x, o + 0.075]));
                markings.push(Rect::new([o - 0.075, -x - 3.0], [o + 0.075, -x]));
                if four_way {
                    markings.push(Rect::new([o - 0.075, x], [o + 0.075, x + 3.0]));
                }
                x += 9.0;
            }
        }
        markings.push(Rect::new([b + 1.0, -hw], [b + 1.3, 0.0]));
        markings.push(Rect::new([-b - 1.3, 0.0], [-b - 1.0, hw]));
        markings.push(Rect::new([-hw, -b - 1.3], [0.0, -b - 1.0]));
        if four_way {
            markings.push(Rect::new([0.0, b + 1.0], [hw, b + 1.3]));
        }

        let mut plan = Plan {
            params: p.clone(),
            half_road_m: hw,
            crosswalks,
            sidewalks,
            turn_areas,
            buildings,
            stairs,
            guiding,
            water,
            markings,
            objects: Vec::new(),
            destinations: Vec::new(),
        };
        plan.place_objects(&mut rng, &quadrants);
        plan
    }

    fn place_objects(&mut self, rng: &mut ChaCha8Rng, quadrants: &[(f64, f64)]) {
        let p = self.params.clone();
        let hw = self.half_road_m;
        let (e, s) = (p.extent_m, p.sidewalk_width_m);
        let clear = |plan: &Plan, x: f64, y: f64, r: f64| {
            let near = |rect: &Rect| {
                x + r > rect.x0 - 0.5
                    && x - r < rect.x1 + 0.5
                    && y + r > rect.y0 - 0.5
                    && y - r < rect.y1 + 0.5
            };
            !plan.crosswalks.iter().any(|c| c.ramps.iter().any(near))
                && !plan.guiding.iter().any(near)
                && !plan.stairs.is_some_and(|(r, _, _)| near(&r))
                && !plan.turn_areas.iter().any(near)
        };
        let z = p.curb_height_m;
        let spacing = 12.0 / p.clutter_density.max(0.05);
        // Along each street-side sidewalk: trees and street lights near the kerb, benches
        // near the buildings; sides listed as (along x?, fixed coordinate sign, sign along).
        let mut sides: Vec<(bool, f64, f64)> = Vec::new();
        for &(sx, sy) in quadrants {
            sides.push((true, sy, sx));
            sides.push((false, sx, sy));
        }
        if p.layout == Kind::TJunction {
            sides.push((true, 1.0, 1.0));
            sides.push((true, 1.0, -1.0));
        }
        for (along_x, side, dir) in sides {
            let kerb = side * (hw + 0.7);
            let wall = side * (hw + s - 0.6);
            let mut t = hw + s + 2.0 + rng.random_range(0.0..spacing / 2.0);
            let mut k = 0;
            while t < e - 2.0 {
                let u = dir * t;
                let at = |c: f64| if along_x { [u, c] } else { [c, u] };
                let [x, y] = at(kerb);
                if clear(self, x, y, 1.3) {
                    if k % 2 == 0 {
                        self.objects.push(Object::cylinder(
                            [x, y, z],
                            0.15,
                            2.6,
                            ClassId::VEGETATION,
                            Material::Bark,
                        ));
                        self.objects.push(Object::cuboid(
                            [x - 1.3, y - 1.3, z + 2.6],
                            [x + 1.3, y + 1.3, z + 4.8],
                            ClassId::VEGETATION,
                            Material::Foliage,
                        ));
                    } else {
                        self.objects.push(Object::cylinder(
                            [x, y, z],
                            0.09,
                            6.0,
                            ClassId::POLE,
                            Material::Metal,
                        ));
                    }
                }
                let [bx, by] = at(wall);
                if k % 3 == 1 && clear(self, bx, by, 1.0) {
                    let (hx, hy) = if along_x { (0.8, 0.25) } else { (0.25, 0.8) };
                    self.objects.push(Object::cuboid(
                        [bx - hx, by - hy, z],
                        [bx + hx, by + hy, z + 0.45],
                        ClassId::STREET_FURNITURE,
                        Material::Wood,
                    ));
                }
                t += spacing * rng.random_range(0.8..1.2);
                k += 1;
            }
        }
        // Pedestrian signals at every crosswalk end, on the kerb beside the ramp; a sign at
        // the first.
        let crosswalks = self.crosswalks.clone();
        for (i, cw) in crosswalks.iter().enumerate() {
            for ramp in &cw.ramps {
                let (x, y) = if cw.along_y {
                    (
                        ramp.x1 + 0.5,
                        if ramp.y0 >= 0.0 {
                            ramp.y0 + 0.5
                        } else {
                            ramp.y1 - 0.5
                        },
                    )
                } else {
                    (
                        if ramp.x0 >= 0.0 {
                            ramp.x0 + 0.5
                        } else {
                            ramp.x1 - 0.5
                        },
                        ramp.y1 + 0.5,
                    )
                };
                self.objects.push(Object::cylinder(
                    [x, y, z],
                    0.06,
                    2.4,
                    ClassId::POLE,
                    Material::Metal,
                ));
                self.objects.push(Object::cuboid(
                    [x - 0.17, y - 0.17, z + 2.4],
                    [x + 0.17, y + 0.17, z + 3.0],
                    ClassId::TRAFFIC_SIGNAL,
                    Material::Metal,
                ));
                if i == 0 {
                    self.objects.push(Object::cuboid(
                        [x - 0.3, y - 0.03, z + 3.05],
                        [x + 0.3, y + 0.03, z + 3.65],
                        ClassId::TRAFFIC_SIGN,
                        Material::Metal,
                    ));
                }
            }
        }
        // Destinations: the building entrances (stairs first).
        if let Some((r, _, north)) = self.stairs {
            self.destinations.push(Destination {
                name: "entrance with stairs".into(),
                xy_m: [r.center()[0], if north { r.y1 } else { r.y0 }],
            });
        }
        for (k, (r, _)) in self.buildings.iter().enumerate().skip(1).step_by(2) {
            let y = if r.y0 > 0.0 { r.y0 } else { r.y1 };
            self.destinations.push(Destination {
                name: format!("building {k} entrance"),
                xy_m: [r.center()[0], y],
            });
        }
    }

    /// The surface at (x, y): the rules in priority order.
    pub fn surface_at(&self, x: f64, y: f64) -> Surface {
        let p = &self.params;
        let hw = self.half_road_m;
        let flat = |class, material, z_m| Surface {
            class,
            material,
            z_m,
            slope: [0.0, 0.0],
        };
        if let Some((r, steps, north)) = self.stairs {
            if r.contains(x, y) {
                let from_out = if north { y - r.y0 } else { r.y1 - y };
                let k = ((from_out / (r.y1 - r.y0)) * steps as f64)
                    .floor()
                    .min(steps as f64 - 1.0)
                    + 1.0;
                return flat(
                    ClassId::STAIRS,
                    Material::Brick,
                    p.curb_height_m + k * STAIR_RISE_M,
                );
            }
        }
        for (r, h) in &self.buildings {
            if r.contains(x, y) {
                return flat(ClassId::BUILDING, Material::Brick, p.curb_height_m + h);
            }
        }
        for cw in &self.crosswalks {
            for k in 0..2 {
                let ramp = cw.ramps[k];
                if ramp.contains(x, y) {
                    // Height rises from the road edge to the sidewalk.
                    let g = p.curb_height_m / p.curb_ramp_length_m;
                    let (dist, slope) = if cw.along_y {
                        if ramp.y0 >= 0.0 {
                            (y - ramp.y0, [0.0, g])
                        } else {
                            (ramp.y1 - y, [0.0, -g])
                        }
                    } else if ramp.x0 >= 0.0 {
                        (x - ramp.x0, [g, 0.0])
                    } else {
                        (ramp.x1 - x, [-g, 0.0])
                    };
                    let on_plate = cw.plates[k].contains(x, y);
                    let (class, material) = if on_plate {
                        (ClassId::TACTILE_WARNING, Material::Tactile)
                    } else {
                        (ClassId::CURB_RAMP, Material::Concrete)
                    };
                    return Surface {
                        class,
                        material,
                        z_m: dist * g,
                        slope,
                    };
                }
            }
            if cw.band.contains(x, y) {
                let along = if cw.along_y {
                    y - cw.band.y0
                } else {
                    x - cw.band.x0
                };
                let period = p.stripe_width_m + p.stripe_gap_m;
                let paint = along.rem_euclid(period) < p.stripe_width_m;
                return flat(
                    ClassId::CROSSWALK,
                    if paint {
                        Material::Paint
                    } else {
                        Material::Asphalt
                    },
                    0.0,
                );
            }
        }
        let on_road = match p.layout {
            Kind::FourWay => x.abs() < hw || y.abs() < hw,
            Kind::TJunction => y.abs() < hw || (x.abs() < hw && y < 0.0),
        };
        if on_road {
            if self.water.is_some_and(|w| w.contains(x, y)) {
                return flat(ClassId::WATER, Material::Water, 0.0);
            }
            let paint = self.markings.iter().any(|m| m.contains(x, y));
            return flat(
                ClassId::ROAD,
                if paint {
                    Material::Paint
                } else {
                    Material::Asphalt
                },
                0.0,
            );
        }
        if self.guiding.iter().any(|g| g.contains(x, y)) {
            return flat(ClassId::TACTILE_GUIDING, Material::Tactile, p.curb_height_m);
        }
        // Kerb stone: the strip of sidewalk along a road edge.
        let to_road_m = match p.layout {
            Kind::TJunction if y > 0.0 => y - hw,
            _ => (x.abs() - hw).min(y.abs() - hw),
        };
        if to_road_m < p.curb_width_m {
            return flat(ClassId::CURB, Material::Granite, p.curb_height_m);
        }
        flat(ClassId::SIDEWALK, Material::Concrete, p.curb_height_m)
    }

    /// The class the truth bird's-eye raster holds at (x, y): the surface, or an object's
    /// class where the object touches the ground there (trunks, poles, benches; canopies and
    /// signal heads stand above the ground and do not count).
    pub fn bev_class_at(&self, x: f64, y: f64) -> ClassId {
        for o in &self.objects {
            let touches = match o.solid {
                Solid::Box { min, max } => {
                    min[2] <= self.params.curb_height_m + 0.01
                        && x >= min[0]
                        && x < max[0]
                        && y >= min[1]
                        && y < max[1]
                }
                Solid::Cylinder { base, radius_m, .. } => {
                    (x - base[0]).powi(2) + (y - base[1]).powi(2) < radius_m * radius_m
                }
            };
            if touches {
                return o.class;
            }
        }
        self.surface_at(x, y).class
    }
}
