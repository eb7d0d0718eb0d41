//! Scene parameters (TOML), with documented defaults, units in every name, and presets.

use serde::{Deserialize, Serialize};

/// The street layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Two roads crossing: four arms, four crosswalks, four corner blocks.
    FourWay,
    /// A road ending at a through road from the south: three arms, three crosswalks.
    TJunction,
}

/// Everything that shapes a simulated intersection. Lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneParams {
    /// Seed of every random choice (tree spacing, building heights, clutter).
    pub seed: u64,
    /// WGS84 latitude of the intersection centre, degrees.
    pub origin_lat_deg: f64,
    /// WGS84 longitude of the intersection centre, degrees.
    pub origin_lon_deg: f64,
    /// Height of the road surface at the centre above the WGS84 ellipsoid, metres.
    pub origin_height_m: f64,
    /// Four-way or T junction.
    pub layout: Layout,
    /// Half the edge of the square scene, metres (the scene spans ±extent).
    pub extent_m: f64,
    /// Kerb-to-kerb road width, metres.
    pub road_width_m: f64,
    /// Lanes in each direction (lane markings between them).
    pub lanes_per_direction: u32,
    /// Sidewalk width from the kerb to the building line, metres.
    pub sidewalk_width_m: f64,
    /// Kerb height above the road, metres.
    pub curb_height_m: f64,
    /// Width of the top of the kerb stone, metres.
    pub curb_width_m: f64,
    /// Width of a crosswalk (the walking band), metres.
    pub crosswalk_width_m: f64,
    /// Distance from the crossing road's kerb line to the crosswalk, metres.
    pub crosswalk_setback_m: f64,
    /// Width of a painted zebra stripe, metres.
    pub stripe_width_m: f64,
    /// Gap between zebra stripes, metres.
    pub stripe_gap_m: f64,
    /// Length of a curb ramp from the road edge up to the sidewalk, metres.
    pub curb_ramp_length_m: f64,
    /// Depth of a tactile warning plate (truncated domes) at the ramp's road edge, metres.
    pub tactile_plate_depth_m: f64,
    /// Width of the guiding tactile strip (directional bars), metres.
    pub guiding_strip_width_m: f64,
    /// Lowest building height, metres.
    pub building_height_min_m: f64,
    /// Highest building height, metres.
    pub building_height_max_m: f64,
    /// Multiplies the number of trees, poles, benches and signs (1 = one tree per 12 m).
    pub clutter_density: f64,
    /// Put a puddle on the road by one kerb.
    pub water: bool,
    /// Put stairs in front of one building.
    pub stairs: bool,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            seed: 7,
            origin_lat_deg: 40.444_6,
            origin_lon_deg: -79.942_7,
            origin_height_m: 270.0,
            layout: Layout::FourWay,
            extent_m: 40.0,
            road_width_m: 12.0,
            lanes_per_direction: 2,
            sidewalk_width_m: 4.0,
            curb_height_m: 0.15,
            curb_width_m: 0.15,
            crosswalk_width_m: 3.0,
            crosswalk_setback_m: 1.0,
            stripe_width_m: 0.5,
            stripe_gap_m: 0.5,
            curb_ramp_length_m: 1.5,
            tactile_plate_depth_m: 0.6,
            guiding_strip_width_m: 0.3,
            building_height_min_m: 8.0,
            building_height_max_m: 20.0,
            clutter_density: 1.0,
            water: true,
            stairs: true,
        }
    }
}

/// The names of the presets.
pub const PRESETS: [&str; 4] = ["plain", "dense", "wide-avenue", "t-junction"];

impl SceneParams {
    /// A preset: `plain` (the defaults, light clutter), `dense` (narrow sidewalks, twice the
    /// clutter), `wide-avenue` (a 20 m road with three lanes each way) or `t-junction`.
    pub fn preset(name: &str) -> Option<SceneParams> {
        let d = SceneParams::default();
        Some(match name {
            "plain" => SceneParams {
                clutter_density: 0.6,
                ..d
            },
            "dense" => SceneParams {
                sidewalk_width_m: 3.0,
                clutter_density: 2.0,
                building_height_min_m: 12.0,
                seed: 11,
                ..d
            },
            "wide-avenue" => SceneParams {
                road_width_m: 20.0,
                lanes_per_direction: 3,
                sidewalk_width_m: 5.0,
                extent_m: 45.0,
                seed: 23,
                ..d
            },
            "t-junction" => SceneParams {
                layout: Layout::TJunction,
                seed: 31,
                ..d
            },
            _ => return None,
        })
    }

    /// Parses TOML; unknown keys are errors, missing keys take the defaults.
    pub fn from_toml(text: &str) -> Result<SceneParams, String> {
        let p: SceneParams = toml::from_str(text).map_err(|e| e.to_string())?;
        p.check()?;
        Ok(p)
    }

    /// The parameters as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks that the layout is buildable.
    pub fn check(&self) -> Result<(), String> {
        let positive = [
            ("extent_m", self.extent_m),
            ("road_width_m", self.road_width_m),
            ("sidewalk_width_m", self.sidewalk_width_m),
            ("crosswalk_width_m", self.crosswalk_width_m),
            ("stripe_width_m", self.stripe_width_m),
            ("curb_ramp_length_m", self.curb_ramp_length_m),
            ("tactile_plate_depth_m", self.tactile_plate_depth_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "{name} must be a positive number of metres, got {v}"
                ));
            }
        }
        let block_room = self.extent_m - self.road_width_m / 2.0;
        if block_room < self.sidewalk_width_m + 4.0 {
            return Err(format!(
                "extent_m {} leaves no room for sidewalks and buildings beside a {} m road",
                self.extent_m, self.road_width_m
            ));
        }
        if self.curb_ramp_length_m + 0.5 > self.sidewalk_width_m
            || self.tactile_plate_depth_m > self.curb_ramp_length_m
        {
            return Err(
                "the curb ramp (and its tactile plate) must fit inside the sidewalk".into(),
            );
        }
        if self.building_height_min_m > self.building_height_max_m
            || self.building_height_min_m < 2.5
        {
            return Err("building heights must satisfy 2.5 <= min <= max".into());
        }
        if !(0.0..=5.0).contains(&self.clutter_density) {
            return Err(format!(
                "clutter_density must lie in [0, 5], got {}",
                self.clutter_density
            ));
        }
        Ok(())
    }
}
