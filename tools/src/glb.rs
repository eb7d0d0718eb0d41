//! Binary glTF (GLB) files of coloured triangles, lines and points, written with gltf-json:
//! one named mesh node per part, the map's z-up frame turned into glTF's y-up one.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use anyhow::Result;
use gltf_json as gj;
use gltf_json::validation::{Checked, USize64};
use priormap_formats::fsutil::atomic_write;
use serde_json::json;

/// How a part's vertices are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Every three indices a triangle.
    Triangles,
    /// Every two indices a line segment.
    Lines,
    /// Every vertex a point (no indices).
    Points,
}

/// One part of the model: vertices in the map frame (x east, y north, z up, metres), an sRGB
/// colour per vertex, and indices for triangles and lines.
#[derive(Debug, Clone, Default)]
pub struct Part {
    /// Name of the node (shown in viewers).
    pub name: String,
    /// Vertex positions, metres.
    pub positions: Vec<[f32; 3]>,
    /// Vertex colours, RGBA.
    pub colours: Vec<[u8; 4]>,
    /// Indices into `positions` (unused for points).
    pub indices: Vec<u32>,
}

/// Writes `parts` (each drawn as its mode) as one GLB file, atomically.
pub fn write_glb(path: &Path, generator: &str, parts: &[(Part, Mode)]) -> Result<()> {
    let mut bin: Vec<u8> = Vec::new();
    let mut root = gj::Root {
        asset: gj::Asset {
            generator: Some(generator.into()),
            ..Default::default()
        },
        ..Default::default()
    };
    let material = root.push(gj::Material {
        double_sided: true,
        ..Default::default()
    });
    let mut nodes = Vec::new();
    // Views are pushed before the buffer's length is known; the buffer is index 0.
    let buffer = gj::Index::<gj::Buffer>::new(0);
    for (part, mode) in parts.iter().filter(|(p, _)| !p.positions.is_empty()) {
        let n = part.positions.len();
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let pos_offset = bin.len();
        for p in &part.positions {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
                bin.extend_from_slice(&p[k].to_le_bytes());
            }
        }
        let col_offset = bin.len();
        for c in &part.colours {
            bin.extend_from_slice(c);
        }
        let idx_offset = bin.len();
        if *mode != Mode::Points {
            for i in &part.indices {
                bin.extend_from_slice(&i.to_le_bytes());
            }
        }
        let end = bin.len();
        let mut view = |offset: usize, len: usize, target| {
            root.push(gj::buffer::View {
                buffer,
                byte_length: USize64(len as u64),
                byte_offset: Some(USize64(offset as u64)),
                byte_stride: None,
                target: Some(Checked::Valid(target)),
                name: None,
                extensions: None,
                extras: Default::default(),
            })
        };
        let pos_view = view(
            pos_offset,
            col_offset - pos_offset,
            gj::buffer::Target::ArrayBuffer,
        );
        let col_view = view(
            col_offset,
            idx_offset - col_offset,
            gj::buffer::Target::ArrayBuffer,
        );
        let idx_view = (*mode != Mode::Points).then(|| {
            view(
                idx_offset,
                end - idx_offset,
                gj::buffer::Target::ElementArrayBuffer,
            )
        });
        let mut accessor = |view, count: usize, ty, comp, normalized, min, max| {
            root.push(gj::Accessor {
                buffer_view: Some(view),
                byte_offset: Some(USize64(0)),
                count: USize64(count as u64),
                component_type: Checked::Valid(gj::accessor::GenericComponentType(comp)),
                type_: Checked::Valid(ty),
                min,
                max,
                normalized,
                sparse: None,
                name: None,
                extensions: None,
                extras: Default::default(),
            })
        };
        use gj::accessor::{ComponentType as C, Type as T};
        let pos = accessor(
            pos_view,
            n,
            T::Vec3,
            C::F32,
            false,
            Some(json!(lo)),
            Some(json!(hi)),
        );
        let col = accessor(col_view, n, T::Vec4, C::U8, true, None, None);
        let indices =
            idx_view.map(|v| accessor(v, part.indices.len(), T::Scalar, C::U32, false, None, None));
        let mut attributes = BTreeMap::new();
        attributes.insert(Checked::Valid(gj::mesh::Semantic::Positions), pos);
        attributes.insert(Checked::Valid(gj::mesh::Semantic::Colors(0)), col);
        let mesh = root.push(gj::Mesh {
            primitives: vec![gj::mesh::Primitive {
                attributes,
                indices,
                material: Some(material),
                mode: Checked::Valid(match mode {
                    Mode::Triangles => gj::mesh::Mode::Triangles,
                    Mode::Lines => gj::mesh::Mode::Lines,
                    Mode::Points => gj::mesh::Mode::Points,
                }),
                targets: None,
                extensions: None,
                extras: Default::default(),
            }],
            weights: None,
            name: Some(part.name.clone()),
            extensions: None,
            extras: Default::default(),
        });
        let s = std::f32::consts::FRAC_1_SQRT_2;
        nodes.push(root.push(gj::Node {
            mesh: Some(mesh),
            name: Some(part.name.clone()),
            // glTF is y-up: the map's (x east, y north, z up) becomes (x, z, -y).
            rotation: Some(gj::scene::UnitQuaternion([-s, 0.0, 0.0, s])),
            ..Default::default()
        }));
    }
    root.push(gj::Buffer {
        byte_length: USize64(bin.len() as u64),
        uri: None,
        name: None,
        extensions: None,
        extras: Default::default(),
    });
    let scene = root.push(gj::Scene {
        nodes,
        name: Some("priormap".into()),
        extensions: None,
        extras: Default::default(),
    });
    root.scene = Some(scene);
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let mut json_bytes = gj::serialize::to_string(&root)?.into_bytes();
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: (12 + 8 + json_bytes.len() + 8 + bin.len()) as u32,
        },
        json: std::borrow::Cow::Owned(json_bytes),
        bin: Some(std::borrow::Cow::Owned(bin)),
    };
    let bytes = glb.to_vec()?;
    atomic_write(path, |w| w.write_all(&bytes))?;
    Ok(())
}
