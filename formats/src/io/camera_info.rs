//! Camera calibration in the ROS `camera_info` YAML layout (as `camera_calibration` and
//! `camera_info_manager` write it): `image_width`, `image_height`, `camera_matrix` (3 × 3),
//! `distortion_model`, `distortion_coefficients`, `rectification_matrix` (3 × 3),
//! `projection_matrix` (3 × 4); each matrix as `rows`, `cols` and row-major `data`.
//!
//! ```
//! use priormap_formats::io::camera_info::{parse, to_yaml};
//! let text = "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
//!             data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_model: plumb_bob\n\
//!             distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.1, 0, 0, 0, 0]\n";
//! let info = parse(std::path::Path::new("cam.yaml"), text).unwrap();
//! assert_eq!((info.width, info.k[0], info.d[0]), (640, 500.0, 0.1));
//! assert_eq!(parse(std::path::Path::new("cam.yaml"), &to_yaml(&info, "cam")).unwrap(), info);
//! ```

use std::path::Path;

use yaml_rust2::{Yaml, YamlLoader};

use crate::error::{FormatError, Location, Result};
use crate::ros2::CameraInfo;

/// Reads a camera_info YAML file.
pub fn read(path: &Path) -> Result<CameraInfo> {
    let text = std::fs::read_to_string(path).map_err(|e| FormatError::io(path, e))?;
    parse(path, &text)
}

/// Parses camera_info YAML text (`path` names it in errors).
pub fn parse(path: &Path, text: &str) -> Result<CameraInfo> {
    let docs = YamlLoader::load_from_str(text).map_err(|e| {
        FormatError::invalid(
            path,
            Location::Line(e.marker().line()),
            e.info().to_string(),
        )
    })?;
    let Some(doc) = docs.first() else {
        return Err(FormatError::invalid(
            path,
            Location::File,
            "empty; expected camera_info YAML",
        ));
    };
    let bad = |message: String| FormatError::invalid(path, Location::File, message);
    let size = |key: &str| -> Result<u32> {
        doc[key]
            .as_i64()
            .and_then(|v| u32::try_from(v).ok())
            .filter(|&v| v > 0)
            .ok_or_else(|| bad(format!("expected a positive integer `{key}`")))
    };
    let (width, height) = (size("image_width")?, size("image_height")?);
    let matrix =
        |key: &str, rows: usize, cols: usize, required: bool| -> Result<Option<Vec<f64>>> {
            let m = &doc[key];
            if m.is_badvalue() && !required {
                return Ok(None);
            }
            let data = m["data"]
                .as_vec()
                .ok_or_else(|| bad(format!("expected `{key}` with a `data` list")))?;
            let values: Option<Vec<f64>> = data.iter().map(number).collect();
            let values =
                values.ok_or_else(|| bad(format!("`{key}.data` holds something not a number")))?;
            let declared = (m["rows"].as_i64(), m["cols"].as_i64());
            let expected = rows * cols;
            // Matrices have a fixed shape; the distortion row is as long as its model needs.
            let wrong_shape = values.len() != expected
                || declared.0.is_some_and(|r| r as usize != rows)
                || declared.1.is_some_and(|c| c as usize != cols);
            if rows > 1 && wrong_shape {
                return Err(bad(format!(
                    "`{key}` must be {rows} × {cols}, found {} values",
                    values.len()
                )));
            }
            Ok(Some(values))
        };
    let k_values = matrix("camera_matrix", 3, 3, true)?.unwrap_or_default();
    let mut k = [0.0; 9];
    k.copy_from_slice(&k_values);
    if !(k[0] > 0.0 && k[4] > 0.0) {
        return Err(bad("`camera_matrix` must have positive fx and fy".into()));
    }
    let d = matrix("distortion_coefficients", 1, 5, false)?.unwrap_or_default();
    let distortion_model = doc["distortion_model"]
        .as_str()
        .unwrap_or(if d.is_empty() { "" } else { "plumb_bob" })
        .to_string();
    if !distortion_model.is_empty()
        && distortion_model != "plumb_bob"
        && distortion_model != "rational_polynomial"
    {
        return Err(bad(format!(
            "distortion model {distortion_model:?} is not supported; expected plumb_bob"
        )));
    }
    let mut r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    if let Some(v) = matrix("rectification_matrix", 3, 3, false)? {
        r.copy_from_slice(&v);
    }
    let mut p = [
        k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
    ];
    if let Some(v) = matrix("projection_matrix", 3, 4, false)? {
        p.copy_from_slice(&v);
    }
    Ok(CameraInfo {
        header: Default::default(),
        height,
        width,
        distortion_model,
        d,
        k,
        r,
        p,
    })
}

/// A YAML number (integers too).
fn number(v: &Yaml) -> Option<f64> {
    match v {
        Yaml::Integer(i) => Some(*i as f64),
        Yaml::Real(_) => v.as_f64(),
        _ => None,
    }
}

/// The camera_info YAML text of `info`.
pub fn to_yaml(info: &CameraInfo, camera_name: &str) -> String {
    let list = |v: &[f64]| {
        let items: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
        format!("[{}]", items.join(", "))
    };
    format!(
        "image_width: {}\nimage_height: {}\ncamera_name: {camera_name}\n\
         camera_matrix:\n  rows: 3\n  cols: 3\n  data: {}\n\
         distortion_model: {}\n\
         distortion_coefficients:\n  rows: 1\n  cols: {}\n  data: {}\n\
         rectification_matrix:\n  rows: 3\n  cols: 3\n  data: {}\n\
         projection_matrix:\n  rows: 3\n  cols: 4\n  data: {}\n",
        info.width,
        info.height,
        list(&info.k),
        if info.distortion_model.is_empty() {
            "plumb_bob"
        } else {
            &info.distortion_model
        },
        info.d.len(),
        list(&info.d),
        list(&info.r),
        list(&info.p),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_files_name_what_is_wrong() {
        let p = Path::new("cam.yaml");
        for (text, expected) in [
            ("", "empty"),
            ("image_width: 640\n", "image_height"),
            ("image_width: 640\nimage_height: 480\n", "camera_matrix"),
            (
                "image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n",
                "3 × 3",
            ),
            (
                "image_width: 640\nimage_height: 480\ncamera_matrix: {data: [1, 0, 0, 0, 1, 0, 0, 0, x]}\n",
                "not a number",
            ),
            ("image_width: [\n", "line"),
            (
                "image_width: 64\nimage_height: 48\ncamera_matrix: {data: [5, 0, 3, 0, 5, 2, 0, 0, 1]}\ndistortion_model: equidistant\n",
                "not supported",
            ),
        ] {
            let e = parse(p, text).unwrap_err().to_string();
            assert!(e.contains("cam.yaml") && e.contains(expected), "{text:?}: {e}");
        }
    }
}
