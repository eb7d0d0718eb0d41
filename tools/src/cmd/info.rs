//! `priormap info PATH`: what a cloud file or a map holds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use priormap_formats::io::{read_cloud, CloudFormat, ReadOptions};
use priormap_formats::map::Map;
use priormap_formats::session::{Payload, SessionConfig, SessionReader};
use priormap_formats::{Aabb, LabelScheme, PointCloud};
use serde_json::{json, Value};

/// Arguments of `priormap info`.
#[derive(clap::Args)]
pub struct Args {
    /// A cloud file (.pcd .ply .las .laz .bin), a map folder or a session (.mcap).
    pub path: PathBuf,
    /// The scheme the cloud's label field is written in (priormap, semantickitti, cityscapes, las).
    #[arg(long, value_parser = super::parse_scheme)]
    pub labels: Option<LabelScheme>,
    /// Skip points with NaN or infinite coordinates instead of failing.
    #[arg(long)]
    pub drop_non_finite: bool,
    /// Print a JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let is_session = args
        .path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let value = if args.path.is_dir() {
        map_info(&Map::open(&args.path)?)
    } else if is_session {
        session_info(&args.path)?
    } else {
        let mut cloud = read_cloud(
            &args.path,
            &ReadOptions {
                drop_non_finite: args.drop_non_finite,
            },
        )?;
        if let Some(s) = args.labels {
            cloud.set_label_scheme(s);
        }
        cloud_info(&args.path, &cloud)
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        print_text(&value);
    }
    Ok(())
}

fn bounds_json(b: &Aabb) -> (Value, Value) {
    if b.is_empty() {
        (Value::Null, Value::Null)
    } else {
        (json!(b.min), json!(b.max))
    }
}

/// The JSON description of a cloud.
pub fn cloud_info(path: &Path, cloud: &PointCloud) -> Value {
    let (bmin, bmax) = bounds_json(&cloud.bounds());
    let classes: BTreeMap<&str, usize> = cloud
        .class_counts()
        .into_iter()
        .map(|(c, n)| (c.name(), n))
        .collect();
    let mut raw: BTreeMap<u32, usize> = BTreeMap::new();
    if let Some(l) = &cloud.labels {
        for &id in &l.ids {
            *raw.entry(id).or_insert(0) += 1;
        }
    }
    json!({
        "kind": "cloud",
        "path": path.display().to_string(),
        "format": CloudFormat::from_path(path).map(|f| format!("{f:?}")),
        "points": cloud.len(),
        "bounds_min": bmin,
        "bounds_max": bmax,
        "fields": cloud.field_names(),
        "label_scheme": cloud.labels.as_ref().map(|l| l.scheme.name()),
        "classes": classes,
        "raw_labels": raw,
        "crs": cloud.crs,
    })
}

/// The JSON description of a map (from its manifest alone: no tile is read).
pub fn map_info(map: &Map) -> Value {
    let m = map.manifest();
    let (bmin, bmax) = bounds_json(&m.bounds());
    json!({
        "kind": "map",
        "path": map.dir().display().to_string(),
        "name": m.name,
        "version": m.version,
        "generation": m.generation,
        "georeferenced": m.georef.is_some(),
        "origin_wgs84": m.georef.map(|g| json!([g.origin.lat_deg, g.origin.lon_deg, g.origin.height_m])),
        "frame": m.frame,
        "tile_size_m": m.tile_size_m,
        "tiles": m.tiles.len(),
        "points": m.point_count(),
        "bounds_min": bmin,
        "bounds_max": bmax,
        "fields": m.fields,
        "classes": m.class_counts(),
        "annotations": m.annotations.is_some(),
    })
}

/// The JSON description of a session: duration and, per topic, what was read.
fn session_info(path: &Path) -> Result<Value> {
    let mut reader = SessionReader::open(path, &SessionConfig::default())?;
    let (mut first, mut last) = (u64::MAX, 0u64);
    let mut camera = Value::Null;
    let mut error = Value::Null;
    for event in reader.by_ref() {
        match event {
            Ok(e) => {
                (first, last) = (first.min(e.log_time_ns), last.max(e.log_time_ns));
                if let Payload::CameraInfo(c) = &e.payload {
                    camera = json!({"width": c.width, "height": c.height, "k": c.k});
                }
            }
            Err(e) => error = json!(e.to_string()),
        }
    }
    let topics: serde_json::Map<String, Value> = reader
        .stats()
        .iter()
        .map(|(t, s)| {
            let v = json!({"messages": s.messages, "decoded": s.decoded, "undecodable": s.undecodable,
                           "out_of_order": s.out_of_order, "last_problem": s.last_problem});
            (t.clone(), v)
        })
        .collect();
    Ok(json!({
        "kind": "session", "path": path, "topics": topics, "camera": camera, "error": error,
        "duration_s": if last >= first { (last - first) as f64 * 1e-9 } else { 0.0 },
    }))
}

fn print_text(v: &Value) {
    if v["kind"] == "session" {
        println!("session {}", v["path"].as_str().unwrap_or(""));
        println!(
            "  duration    {:.1} s",
            v["duration_s"].as_f64().unwrap_or(0.0)
        );
        if let Some(t) = v["topics"].as_object() {
            for (name, s) in t {
                println!(
                    "  {name}: {} messages, {} decoded, {} undecodable, {} out of order",
                    s["messages"], s["decoded"], s["undecodable"], s["out_of_order"]
                );
            }
        }
        if let Some(e) = v["error"].as_str() {
            println!("  stopped at  {e}");
        }
        return;
    }
    let fmt3 = |v: &Value| match v.as_array() {
        Some(a) => a
            .iter()
            .map(|x| format!("{:.3}", x.as_f64().unwrap_or(f64::NAN)))
            .collect::<Vec<_>>()
            .join(", "),
        None => "-".into(),
    };
    println!(
        "{} {}",
        v["kind"].as_str().unwrap_or(""),
        v["path"].as_str().unwrap_or("")
    );
    if v["kind"] == "map" {
        println!("  name        {}", v["name"].as_str().unwrap_or(""));
        println!(
            "  format      v{} (generation {})",
            v["version"], v["generation"]
        );
        match v["origin_wgs84"].as_array() {
            Some(o) => println!("  origin      {}, {}, {} m (ENU frame)", o[0], o[1], o[2]),
            None => println!("  origin      none: local frame, not georeferenced"),
        }
        println!("  tiles       {} of {} m", v["tiles"], v["tile_size_m"]);
    } else {
        println!("  format      {}", v["format"].as_str().unwrap_or("?"));
        if let Some(crs) = v["crs"].as_str() {
            println!(
                "  crs         {}",
                crs.chars().take(100).collect::<String>()
            );
        }
    }
    println!("  points      {}", v["points"]);
    println!("  bounds min  [{}] m", fmt3(&v["bounds_min"]));
    println!("  bounds max  [{}] m", fmt3(&v["bounds_max"]));
    let fields: Vec<&str> = v["fields"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    println!("  fields      {}", fields.join(" "));
    if let Some(classes) = v["classes"].as_object() {
        if !classes.is_empty() {
            let scheme = v["label_scheme"]
                .as_str()
                .map(|s| format!(" ({s} labels)"))
                .unwrap_or_default();
            println!("  classes{scheme}");
            for (name, n) in classes {
                println!("    {name:<18} {n}");
            }
        }
    }
}
