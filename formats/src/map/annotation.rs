//! The vector annotation layer: a GeoJSON (RFC 7946) FeatureCollection in WGS84.

use serde::{Deserialize, Serialize};

/// A GeoJSON position: longitude, latitude in degrees, optional height in metres.
pub type Position = Vec<f64>;

/// A GeoJSON geometry (RFC 7946 §3.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", content = "coordinates")]
pub enum Geometry {
    /// One position.
    Point(Position),
    /// Several positions.
    MultiPoint(Vec<Position>),
    /// A polyline.
    LineString(Vec<Position>),
    /// Several polylines.
    MultiLineString(Vec<Vec<Position>>),
    /// An outer ring (counter-clockwise) and holes (clockwise), each closed.
    Polygon(Vec<Vec<Position>>),
    /// Several polygons.
    MultiPolygon(Vec<Vec<Vec<Position>>>),
}

/// A GeoJSON feature with free-form properties (`class`, `id`, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    /// Always `"Feature"`.
    #[serde(rename = "type")]
    pub kind: String,
    /// Optional feature id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<serde_json::Value>,
    /// The geometry (null is allowed by RFC 7946).
    pub geometry: Option<Geometry>,
    /// Properties.
    #[serde(default)]
    pub properties: serde_json::Map<String, serde_json::Value>,
}

/// A GeoJSON FeatureCollection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureCollection {
    /// Always `"FeatureCollection"`.
    #[serde(rename = "type")]
    pub kind: String,
    /// The features.
    pub features: Vec<Feature>,
}

impl Default for FeatureCollection {
    fn default() -> Self {
        FeatureCollection {
            kind: "FeatureCollection".into(),
            features: Vec::new(),
        }
    }
}

impl FeatureCollection {
    /// Parses and checks a FeatureCollection; the error says which feature is wrong and why.
    pub fn from_json(text: &str) -> Result<FeatureCollection, String> {
        let fc: FeatureCollection = serde_json::from_str(text)
            .map_err(|e| format!("line {}, column {}: {e}", e.line(), e.column()))?;
        fc.validate()?;
        Ok(fc)
    }

    /// Checks types and coordinate ranges (longitude in [-180, 180], latitude in [-90, 90]).
    pub fn validate(&self) -> Result<(), String> {
        if self.kind != "FeatureCollection" {
            return Err(format!(
                "expected type FeatureCollection, found {:?}",
                self.kind
            ));
        }
        for (i, f) in self.features.iter().enumerate() {
            if f.kind != "Feature" {
                return Err(format!(
                    "feature {i}: expected type Feature, found {:?}",
                    f.kind
                ));
            }
            let Some(g) = &f.geometry else { continue };
            let mut positions: Vec<&Position> = Vec::new();
            match g {
                Geometry::Point(p) => positions.push(p),
                Geometry::MultiPoint(ps) | Geometry::LineString(ps) => positions.extend(ps),
                Geometry::MultiLineString(ls) | Geometry::Polygon(ls) => {
                    positions.extend(ls.iter().flatten())
                }
                Geometry::MultiPolygon(ps) => positions.extend(ps.iter().flatten().flatten()),
            }
            for p in positions {
                let ok = (2..=3).contains(&p.len())
                    && p.iter().all(|v| v.is_finite())
                    && (-180.0..=180.0).contains(&p[0])
                    && (-90.0..=90.0).contains(&p[1]);
                if !ok {
                    return Err(format!("feature {i}: expected [longitude, latitude(, height)] in degrees, found {p:?}"));
                }
            }
        }
        Ok(())
    }

    /// The collection as pretty-printed GeoJSON text.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self)
            .unwrap_or_else(|_| String::from("{\"type\":\"FeatureCollection\",\"features\":[]}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_validates() {
        let text = r#"{"type":"FeatureCollection","features":[
            {"type":"Feature","id":"cw1","geometry":{"type":"Polygon","coordinates":[[[-79.9,40.4],[-79.89,40.4],[-79.89,40.41],[-79.9,40.4]]]},
             "properties":{"class":"crosswalk","footway":"crossing"}},
            {"type":"Feature","geometry":null,"properties":{}}]}"#;
        let fc = FeatureCollection::from_json(text).unwrap();
        assert_eq!(fc.features.len(), 2);
        let again = FeatureCollection::from_json(&fc.to_json()).unwrap();
        assert_eq!(fc, again);
        let bad = text.replace("40.41", "140.41");
        assert!(FeatureCollection::from_json(&bad)
            .unwrap_err()
            .contains("feature 0"));
        assert!(FeatureCollection::from_json("{\"type\":\"Feature\"}").is_err());
    }
}
