//! The label taxonomy of pedestrian maps and the mappings into it from other schemes.
//!
//! | id | name | RGB | kind |
//! |---:|---|---|---|
//! | 0 | unlabeled | 0,0,0 | none |
//! | 1 | road | 128,64,128 | ground |
//! | 2 | sidewalk | 244,35,232 | ground |
//! | 3 | crosswalk | 255,255,255 | ground |
//! | 4 | tactile_warning | 255,200,0 | ground (truncated domes at curb ramps) |
//! | 5 | tactile_guiding | 255,140,0 | ground (directional bars) |
//! | 6 | curb | 196,196,196 | ground |
//! | 7 | curb_ramp | 160,120,200 | ground |
//! | 8 | stairs | 120,60,20 | structure |
//! | 9 | building | 70,70,70 | structure |
//! | 10 | wall_fence | 190,153,153 | structure |
//! | 11 | vegetation | 107,142,35 | nature |
//! | 12 | terrain | 152,251,152 | ground |
//! | 13 | pole | 153,153,153 | object |
//! | 14 | traffic_signal | 250,170,30 | object (pedestrian signal heads) |
//! | 15 | traffic_sign | 220,220,0 | object |
//! | 16 | street_furniture | 0,160,160 | object (benches, bins, bollards) |
//! | 17 | water | 30,110,255 | ground |
//! | 18 | person | 220,20,60 | dynamic |
//! | 19 | rider | 255,0,0 | dynamic |
//! | 20 | car | 0,0,142 | dynamic |
//! | 21 | truck_bus | 0,60,100 | dynamic (trucks, buses, trains, other vehicles) |
//! | 22 | bicycle | 119,11,32 | dynamic (bicycles and motorcycles) |
//!
//! Dynamic classes are never part of a map, but a segmentation may contain them. The mappings from
//! SemanticKITTI, Cityscapes trainIds and ASPRS LAS codes are documented on [`LabelScheme`].

use serde::{Deserialize, Serialize};

/// A class of the priormap taxonomy (see the module table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ClassId(pub u8);

/// What kind of thing a class is; decides whether it belongs in a map and on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassKind {
    /// No label.
    None,
    /// A walkable or drivable surface, seen from above in a bird's-eye raster.
    Ground,
    /// Buildings, walls, stairs.
    Structure,
    /// Vegetation.
    Nature,
    /// Poles, signs, signals, furniture.
    Object,
    /// Moving things that are never part of a map.
    Dynamic,
}

/// One row of the taxonomy table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ClassInfo {
    /// The class id.
    pub id: ClassId,
    /// The snake_case name used in files and on the command line.
    pub name: &'static str,
    /// Display colour (sRGB).
    pub rgb: [u8; 3],
    /// What kind of class it is.
    pub kind: ClassKind,
}

macro_rules! taxonomy {
    ($( $konst:ident = $id:literal, $name:literal, [$r:literal, $g:literal, $b:literal], $kind:ident; )*) => {
        impl ClassId {
            $(
                #[doc = concat!("`", $name, "` (id ", stringify!($id), ").")]
                pub const $konst: ClassId = ClassId($id);
            )*
        }
        /// The taxonomy table, indexed by class id.
        pub const CLASSES: &[ClassInfo] = &[
            $( ClassInfo { id: ClassId($id), name: $name, rgb: [$r, $g, $b], kind: ClassKind::$kind }, )*
        ];
    };
}

taxonomy! {
    UNLABELED = 0, "unlabeled", [0, 0, 0], None;
    ROAD = 1, "road", [128, 64, 128], Ground;
    SIDEWALK = 2, "sidewalk", [244, 35, 232], Ground;
    CROSSWALK = 3, "crosswalk", [255, 255, 255], Ground;
    TACTILE_WARNING = 4, "tactile_warning", [255, 200, 0], Ground;
    TACTILE_GUIDING = 5, "tactile_guiding", [255, 140, 0], Ground;
    CURB = 6, "curb", [196, 196, 196], Ground;
    CURB_RAMP = 7, "curb_ramp", [160, 120, 200], Ground;
    STAIRS = 8, "stairs", [120, 60, 20], Structure;
    BUILDING = 9, "building", [70, 70, 70], Structure;
    WALL_FENCE = 10, "wall_fence", [190, 153, 153], Structure;
    VEGETATION = 11, "vegetation", [107, 142, 35], Nature;
    TERRAIN = 12, "terrain", [152, 251, 152], Ground;
    POLE = 13, "pole", [153, 153, 153], Object;
    TRAFFIC_SIGNAL = 14, "traffic_signal", [250, 170, 30], Object;
    TRAFFIC_SIGN = 15, "traffic_sign", [220, 220, 0], Object;
    STREET_FURNITURE = 16, "street_furniture", [0, 160, 160], Object;
    WATER = 17, "water", [30, 110, 255], Ground;
    PERSON = 18, "person", [220, 20, 60], Dynamic;
    RIDER = 19, "rider", [255, 0, 0], Dynamic;
    CAR = 20, "car", [0, 0, 142], Dynamic;
    TRUCK_BUS = 21, "truck_bus", [0, 60, 100], Dynamic;
    BICYCLE = 22, "bicycle", [119, 11, 32], Dynamic;
}

impl ClassId {
    /// The table row of this class, or `None` for an id outside the taxonomy.
    pub fn info(self) -> Option<&'static ClassInfo> {
        CLASSES.get(self.0 as usize)
    }

    /// The class's name, or `"invalid"` for an id outside the taxonomy.
    pub fn name(self) -> &'static str {
        self.info().map_or("invalid", |c| c.name)
    }

    /// The class named `name` (the snake_case names of the table).
    pub fn from_name(name: &str) -> Option<ClassId> {
        CLASSES.iter().find(|c| c.name == name).map(|c| c.id)
    }

    /// True for classes that move and are never stored in a map.
    pub fn is_dynamic(self) -> bool {
        self.info().is_some_and(|c| c.kind == ClassKind::Dynamic)
    }

    /// True for classes that may be stored in a map (labelled, static, known).
    pub fn is_static_labelled(self) -> bool {
        self.info()
            .is_some_and(|c| !matches!(c.kind, ClassKind::Dynamic | ClassKind::None))
    }
}

/// The label scheme a file's label or classification field is written in.
///
/// Mappings into the priormap taxonomy (anything not listed becomes `unlabeled`):
///
/// - **SemanticKITTI** (raw ids of `semantic-kitti.yaml`; the low 16 bits of a `.label` entry):
///   road 40, parking 44, lane-marking 60 → road; sidewalk 48 → sidewalk; other-ground 49,
///   terrain 72 → terrain; building 50, other-structure 52 → building; fence 51 → wall_fence;
///   vegetation 70, trunk 71 → vegetation; pole 80 → pole; traffic-sign 81 → traffic_sign;
///   other-object 99 → street_furniture; car 10, 252 → car; bicycle 11, motorcycle 15 → bicycle;
///   bus 13, on-rails 16, truck 18, other-vehicle 20 and their moving ids 256–259 → truck_bus;
///   person 30, 254 → person; bicyclist 31, motorcyclist 32, 253, 255 → rider;
///   unlabeled 0, outlier 1 → unlabeled.
/// - **Cityscapes trainIds**: 0 road, 1 sidewalk, 2 building, 3 wall and 4 fence → wall_fence,
///   5 pole, 6 traffic light → traffic_signal, 7 traffic sign, 8 vegetation, 9 terrain,
///   10 sky → unlabeled, 11 person, 12 rider, 13 car, 14 truck, 15 bus and 16 train → truck_bus,
///   17 motorcycle and 18 bicycle → bicycle, 255 (ignore) → unlabeled.
/// - **ASPRS LAS** classification codes: 2 ground, 20 ignored ground, 21 snow → terrain;
///   3, 4, 5 vegetation → vegetation; 6 building, 19 overhead structure → building; 9 water;
///   10 rail, 11 road surface, 17 bridge deck → road; 15 transmission tower → pole; 0, 1, 7, 8,
///   12, 13, 14, 16, 18, 22 → unlabeled. Codes 64 + *id* (user-definable range) carry priormap
///   class *id*, which is how priormap writes classes that ASPRS has no code for.
/// - **Priormap**: the ids of this taxonomy as they are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelScheme {
    /// priormap's own ids.
    Priormap,
    /// SemanticKITTI raw label ids.
    #[serde(rename = "semantickitti")]
    SemanticKitti,
    /// Cityscapes trainIds.
    Cityscapes,
    /// ASPRS LAS classification codes (with priormap's 64 + id extension).
    Las,
}

/// The first LAS code of the user-definable range priormap uses for its own classes.
pub const LAS_PRIORMAP_BASE: u32 = 64;

impl LabelScheme {
    /// Every scheme, for help texts.
    pub const ALL: [LabelScheme; 4] = [
        LabelScheme::Priormap,
        LabelScheme::SemanticKitti,
        LabelScheme::Cityscapes,
        LabelScheme::Las,
    ];

    /// The scheme's command-line name.
    pub fn name(self) -> &'static str {
        match self {
            LabelScheme::Priormap => "priormap",
            LabelScheme::SemanticKitti => "semantickitti",
            LabelScheme::Cityscapes => "cityscapes",
            LabelScheme::Las => "las",
        }
    }

    /// The scheme named `name` (`priormap`, `semantickitti`, `cityscapes`, `las`).
    pub fn from_name(name: &str) -> Option<LabelScheme> {
        LabelScheme::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Maps a label of this scheme into the priormap taxonomy.
    pub fn to_class(self, label: u32) -> ClassId {
        match self {
            LabelScheme::Priormap => {
                if (label as usize) < CLASSES.len() {
                    ClassId(label as u8)
                } else {
                    ClassId::UNLABELED
                }
            }
            LabelScheme::SemanticKitti => semantickitti_to_class(label),
            LabelScheme::Cityscapes => cityscapes_to_class(label),
            LabelScheme::Las => las_to_class(label),
        }
    }
}

fn semantickitti_to_class(label: u32) -> ClassId {
    match label {
        40 | 44 | 60 => ClassId::ROAD,
        48 => ClassId::SIDEWALK,
        49 | 72 => ClassId::TERRAIN,
        50 | 52 => ClassId::BUILDING,
        51 => ClassId::WALL_FENCE,
        70 | 71 => ClassId::VEGETATION,
        80 => ClassId::POLE,
        81 => ClassId::TRAFFIC_SIGN,
        99 => ClassId::STREET_FURNITURE,
        10 | 252 => ClassId::CAR,
        11 | 15 => ClassId::BICYCLE,
        13 | 16 | 18 | 20 | 256..=259 => ClassId::TRUCK_BUS,
        30 | 254 => ClassId::PERSON,
        31 | 32 | 253 | 255 => ClassId::RIDER,
        _ => ClassId::UNLABELED,
    }
}

fn cityscapes_to_class(train_id: u32) -> ClassId {
    match train_id {
        0 => ClassId::ROAD,
        1 => ClassId::SIDEWALK,
        2 => ClassId::BUILDING,
        3 | 4 => ClassId::WALL_FENCE,
        5 => ClassId::POLE,
        6 => ClassId::TRAFFIC_SIGNAL,
        7 => ClassId::TRAFFIC_SIGN,
        8 => ClassId::VEGETATION,
        9 => ClassId::TERRAIN,
        11 => ClassId::PERSON,
        12 => ClassId::RIDER,
        13 => ClassId::CAR,
        14..=16 => ClassId::TRUCK_BUS,
        17 | 18 => ClassId::BICYCLE,
        _ => ClassId::UNLABELED,
    }
}

fn las_to_class(code: u32) -> ClassId {
    match code {
        2 | 20 | 21 => ClassId::TERRAIN,
        3..=5 => ClassId::VEGETATION,
        6 | 19 => ClassId::BUILDING,
        9 => ClassId::WATER,
        10 | 11 | 17 => ClassId::ROAD,
        15 => ClassId::POLE,
        c if c >= LAS_PRIORMAP_BASE && ((c - LAS_PRIORMAP_BASE) as usize) < CLASSES.len() => {
            ClassId((c - LAS_PRIORMAP_BASE) as u8)
        }
        _ => ClassId::UNLABELED,
    }
}

/// The ASPRS code priormap writes for `class`: the standard code where one means the same
/// thing, else 64 + id. [`LabelScheme::Las`] maps every result back to `class`.
pub fn class_to_las(class: ClassId) -> u8 {
    match class {
        ClassId::UNLABELED => 1,
        ClassId::TERRAIN => 2,
        ClassId::VEGETATION => 5,
        ClassId::BUILDING => 6,
        ClassId::WATER => 9,
        ClassId::ROAD => 11,
        other => (LAS_PRIORMAP_BASE as u8).saturating_add(other.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_indexed_by_id_and_names_are_unique() {
        for (i, c) in CLASSES.iter().enumerate() {
            assert_eq!(c.id.0 as usize, i);
            assert_eq!(ClassId::from_name(c.name), Some(c.id));
        }
        assert!(CLASSES.len() >= 23);
    }

    #[test]
    fn dynamic_classes_are_never_map_classes() {
        for c in [
            ClassId::PERSON,
            ClassId::RIDER,
            ClassId::CAR,
            ClassId::TRUCK_BUS,
            ClassId::BICYCLE,
        ] {
            assert!(c.is_dynamic());
            assert!(!c.is_static_labelled());
        }
        assert!(!ClassId::UNLABELED.is_static_labelled());
        assert!(ClassId::CROSSWALK.is_static_labelled());
        assert!(!ClassId(200).is_static_labelled());
    }

    #[test]
    fn semantickitti_mapping() {
        let s = LabelScheme::SemanticKitti;
        assert_eq!(s.to_class(40), ClassId::ROAD);
        assert_eq!(s.to_class(60), ClassId::ROAD);
        assert_eq!(s.to_class(48), ClassId::SIDEWALK);
        assert_eq!(s.to_class(50), ClassId::BUILDING);
        assert_eq!(s.to_class(51), ClassId::WALL_FENCE);
        assert_eq!(s.to_class(71), ClassId::VEGETATION);
        assert_eq!(s.to_class(80), ClassId::POLE);
        assert_eq!(s.to_class(81), ClassId::TRAFFIC_SIGN);
        assert_eq!(s.to_class(252), ClassId::CAR);
        assert_eq!(s.to_class(254), ClassId::PERSON);
        assert_eq!(s.to_class(258), ClassId::TRUCK_BUS);
        assert_eq!(s.to_class(1), ClassId::UNLABELED);
        assert_eq!(s.to_class(12345), ClassId::UNLABELED);
    }

    #[test]
    fn cityscapes_mapping() {
        let s = LabelScheme::Cityscapes;
        let expected = [
            ClassId::ROAD,
            ClassId::SIDEWALK,
            ClassId::BUILDING,
            ClassId::WALL_FENCE,
            ClassId::WALL_FENCE,
            ClassId::POLE,
            ClassId::TRAFFIC_SIGNAL,
            ClassId::TRAFFIC_SIGN,
            ClassId::VEGETATION,
            ClassId::TERRAIN,
            ClassId::UNLABELED,
            ClassId::PERSON,
            ClassId::RIDER,
            ClassId::CAR,
            ClassId::TRUCK_BUS,
            ClassId::TRUCK_BUS,
            ClassId::TRUCK_BUS,
            ClassId::BICYCLE,
            ClassId::BICYCLE,
        ];
        for (train_id, class) in expected.iter().enumerate() {
            assert_eq!(s.to_class(train_id as u32), *class, "trainId {train_id}");
        }
        assert_eq!(s.to_class(255), ClassId::UNLABELED);
    }

    #[test]
    fn las_mapping_round_trips_every_class() {
        let s = LabelScheme::Las;
        assert_eq!(s.to_class(2), ClassId::TERRAIN);
        assert_eq!(s.to_class(6), ClassId::BUILDING);
        assert_eq!(s.to_class(9), ClassId::WATER);
        assert_eq!(s.to_class(11), ClassId::ROAD);
        assert_eq!(s.to_class(7), ClassId::UNLABELED);
        for c in CLASSES {
            assert_eq!(s.to_class(class_to_las(c.id) as u32), c.id, "{}", c.name);
        }
    }

    #[test]
    fn scheme_names_round_trip() {
        for s in LabelScheme::ALL {
            assert_eq!(LabelScheme::from_name(s.name()), Some(s));
        }
    }
}
