//! PLY point clouds: `ascii`, `binary_little_endian` and `binary_big_endian`, any property
//! order, other elements (faces) skipped, unknown vertex properties kept as extras.
//!
//! Writing emits `binary_little_endian` with `x y z` as `float` (or `double` beyond 10 km from
//! zero), `intensity`, `red green blue` (`uchar`), `label` (`uint`), `instance` (`ushort`),
//! `nx ny nz`, `time` (`double` seconds after the `priormap stamp_base_ns` comment) and `ring`.

use std::io::Write;
use std::path::Path;

use super::fields::{self, Column, HeaderMeta};
use super::scalar::{Cursor, HeaderLines, Scalar};
use super::ReadOptions;
use crate::cloud::PointCloud;
use crate::error::{FormatError, Location, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Ascii,
    LittleEndian,
    BigEndian,
}

#[derive(Debug)]
enum Property {
    Scalar { name: String, ty: Scalar },
    List { count_ty: Scalar, item_ty: Scalar },
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    data_offset: usize,
    data_line: usize,
    meta: HeaderMeta,
}

fn scalar_named(name: &str) -> Option<Scalar> {
    Some(match name {
        "char" | "int8" => Scalar::I8,
        "uchar" | "uint8" => Scalar::U8,
        "short" | "int16" => Scalar::I16,
        "ushort" | "uint16" => Scalar::U16,
        "int" | "int32" => Scalar::I32,
        "uint" | "uint32" => Scalar::U32,
        "int64" | "long" => Scalar::I64,
        "uint64" | "ulong" => Scalar::U64,
        "float" | "float32" => Scalar::F32,
        "double" | "float64" => Scalar::F64,
        _ => return None,
    })
}

fn parse_header(path: &Path, data: &[u8]) -> Result<Header> {
    if !data.starts_with(b"ply") {
        return Err(FormatError::invalid(
            path,
            Location::Byte(0),
            "expected the PLY magic 'ply'",
        ));
    }
    let mut lines = HeaderLines::new(path, data);
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut meta = HeaderMeta::default();
    loop {
        let text = lines.next_line("'end_header'")?;
        let line_no = lines.line_no;
        let bad = |msg: String| FormatError::invalid(path, Location::Line(line_no), msg);
        let words: Vec<&str> = text.split_whitespace().collect();
        match words.as_slice() {
            ["ply"] if line_no == 1 => {}
            [] => {}
            ["comment", rest @ ..] => meta.parse_comment(&rest.join(" ")),
            ["obj_info", ..] => {}
            ["format", kind, _version] => {
                encoding = Some(match *kind {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::LittleEndian,
                    "binary_big_endian" => Encoding::BigEndian,
                    other => return Err(bad(format!("expected format ascii, binary_little_endian or binary_big_endian, found {other:?}"))),
                })
            }
            ["element", name, count] => {
                let count = count.parse().map_err(|_| bad(format!("expected a whole number of {name} elements, found {count:?}")))?;
                elements.push(Element { name: name.to_string(), count, properties: Vec::new() });
            }
            ["property", "list", count_ty, item_ty, _name] => {
                let (Some(count_ty), Some(item_ty)) = (scalar_named(count_ty), scalar_named(item_ty)) else {
                    return Err(bad(format!("expected PLY scalar types in the list property, found {count_ty:?} {item_ty:?}")));
                };
                if count_ty.is_float() {
                    return Err(bad("expected an integer list count type".into()));
                }
                let el = elements.last_mut().ok_or_else(|| bad("expected an element line before this property".into()))?;
                el.properties.push(Property::List { count_ty, item_ty });
            }
            ["property", ty, name] => {
                let ty = scalar_named(ty).ok_or_else(|| bad(format!("expected a PLY scalar type, found {ty:?}")))?;
                let el = elements.last_mut().ok_or_else(|| bad("expected an element line before this property".into()))?;
                el.properties.push(Property::Scalar { name: name.to_string(), ty });
            }
            ["end_header"] => {
                let encoding = encoding.ok_or_else(|| bad("expected a format line before end_header".into()))?;
                return Ok(Header { encoding, elements, data_offset: lines.pos, data_line: line_no + 1, meta });
            }
            _ => return Err(bad(format!("expected a PLY header line (format, comment, element, property, end_header), found {text:?}"))),
        }
    }
}

/// Reads a PLY file already in memory (`data` is the whole file).
pub fn read(path: &Path, data: &[u8], options: &ReadOptions) -> Result<PointCloud> {
    let header = parse_header(path, data)?;
    let Some(vertex_index) = header.elements.iter().position(|e| e.name == "vertex") else {
        return Err(FormatError::invalid(
            path,
            Location::File,
            "expected an element named vertex",
        ));
    };
    match header.encoding {
        Encoding::Ascii => read_ascii(path, data, &header, vertex_index, options),
        Encoding::LittleEndian | Encoding::BigEndian => {
            read_binary(path, data, &header, vertex_index, options)
        }
    }
}

/// One column per scalar vertex property; `file_len` caps what a lying header can reserve.
fn vertex_columns(el: &Element, file_len: usize) -> Vec<Column> {
    el.properties
        .iter()
        .filter_map(|p| match p {
            Property::Scalar { name, ty } => Some(Column {
                name: name.clone(),
                ty: *ty,
                values: Vec::with_capacity(el.count.min(file_len)),
            }),
            Property::List { .. } => None,
        })
        .collect()
}

fn read_binary(
    path: &Path,
    data: &[u8],
    header: &Header,
    vertex_index: usize,
    options: &ReadOptions,
) -> Result<PointCloud> {
    let be = header.encoding == Encoding::BigEndian;
    let mut cur = Cursor::new(path, data, header.data_offset);
    for el in &header.elements[..vertex_index] {
        skip_binary_element(&mut cur, el, be)?;
    }
    let el = &header.elements[vertex_index];
    let mut cols = vertex_columns(el, data.len());
    let fixed: Option<usize> = el
        .properties
        .iter()
        .map(|p| match p {
            Property::Scalar { ty, .. } => Some(ty.size()),
            Property::List { .. } => None,
        })
        .sum();
    let start = cur.pos;
    let mut starts: Vec<usize> = Vec::new();
    if let Some(record) = fixed {
        let need = el.count.saturating_mul(record);
        let body = cur.take(
            need,
            &format!("{} vertices of {record} bytes as the header says", el.count),
        )?;
        let mut offsets = Vec::new();
        let mut off = 0;
        for p in &el.properties {
            if let Property::Scalar { ty, .. } = p {
                offsets.push(off);
                off += ty.size();
            }
        }
        // Column by column: each inner loop has one type and one stride.
        for (c, &o) in cols.iter_mut().zip(&offsets) {
            c.ty.read_column(body, record, o, be, &mut c.values);
        }
    } else {
        for i in 0..el.count {
            starts.push(cur.pos);
            let mut c = 0;
            for p in &el.properties {
                match p {
                    Property::Scalar { ty, .. } => {
                        let b = cur.take(ty.size(), &format!("vertex {i}"))?;
                        cols[c].values.push(ty.read(b, be));
                        c += 1;
                    }
                    Property::List { count_ty, item_ty } => {
                        skip_list(&mut cur, *count_ty, *item_ty, be)?
                    }
                }
            }
        }
    }
    let record = fixed.unwrap_or(0);
    let locate =
        |i: usize| Location::Byte(starts.get(i).copied().unwrap_or(start + i * record) as u64);
    fields::assemble(path, cols, header.meta, &locate, options)
}

fn skip_list(cur: &mut Cursor, count_ty: Scalar, item_ty: Scalar, be: bool) -> Result<()> {
    let at = cur.pos;
    let count = count_ty.read(cur.take(count_ty.size(), "a list count")?, be);
    if count < 0.0 {
        return Err(FormatError::invalid(
            cur.path,
            Location::Byte(at as u64),
            "expected a non-negative list count",
        ));
    }
    cur.take(count as usize * item_ty.size(), "list items")?;
    Ok(())
}

fn skip_binary_element(cur: &mut Cursor, el: &Element, be: bool) -> Result<()> {
    for _ in 0..el.count {
        for p in &el.properties {
            match p {
                Property::Scalar { ty, .. } => {
                    cur.take(ty.size(), &format!("an {} element", el.name))?;
                }
                Property::List { count_ty, item_ty } => skip_list(cur, *count_ty, *item_ty, be)?,
            }
        }
    }
    Ok(())
}

fn read_ascii(
    path: &Path,
    data: &[u8],
    header: &Header,
    vertex_index: usize,
    options: &ReadOptions,
) -> Result<PointCloud> {
    let text = std::str::from_utf8(&data[header.data_offset..]).map_err(|e| {
        FormatError::invalid(
            path,
            Location::Byte((header.data_offset + e.valid_up_to()) as u64),
            "expected ASCII data",
        )
    })?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let skip: usize = header.elements[..vertex_index]
        .iter()
        .map(|e| e.count)
        .sum();
    for _ in 0..skip {
        if lines.next().is_none() {
            return Err(FormatError::invalid(
                path,
                Location::Line(header.data_line + text.lines().count()),
                "expected more element lines than the file has",
            ));
        }
    }
    let el = &header.elements[vertex_index];
    let mut cols = vertex_columns(el, data.len());
    let mut first_line = header.data_line;
    for i in 0..el.count {
        let Some((k, line)) = lines.next() else {
            return Err(FormatError::invalid(
                path,
                Location::Line(header.data_line + text.lines().count()),
                format!(
                    "expected {} vertex lines as the header says, found {i}",
                    el.count
                ),
            ));
        };
        let line_no = header.data_line + k;
        if i == 0 {
            first_line = line_no;
        }
        let mut tokens = line.split_whitespace();
        let mut next = |what: &str| -> Result<f64> {
            let tok = tokens.next().ok_or_else(|| {
                FormatError::invalid(
                    path,
                    Location::Line(line_no),
                    format!("expected a value for {what}, the line ended"),
                )
            })?;
            tok.parse::<f64>().map_err(|_| {
                FormatError::invalid(
                    path,
                    Location::Line(line_no),
                    format!("expected a number for {what}, found {tok:?}"),
                )
            })
        };
        let mut c = 0;
        for p in &el.properties {
            match p {
                Property::Scalar { name, .. } => {
                    let v = next(name)?;
                    cols[c].values.push(v);
                    c += 1;
                }
                Property::List { .. } => {
                    let count = next("a list count")?;
                    for _ in 0..count.max(0.0) as usize {
                        next("a list item")?;
                    }
                }
            }
        }
    }
    let locate = |i: usize| Location::Line(first_line + i);
    fields::assemble(path, cols, header.meta, &locate, options)
}

/// The value of one property for point `i`.
type ValueOf<'a> = Box<dyn Fn(usize) -> f64 + 'a>;

/// Encodes `cloud` as a binary little-endian PLY file.
pub fn write(cloud: &PointCloud, out: &mut impl Write) -> std::io::Result<()> {
    let n = cloud.len();
    let pos_ty = if fields::needs_double_positions(cloud) {
        Scalar::F64
    } else {
        Scalar::F32
    };
    let base = fields::stamp_base_ns(cloud);
    let mut props: Vec<(String, Scalar, ValueOf<'_>)> = Vec::new();
    for k in 0..3 {
        props.push((
            ["x", "y", "z"][k].into(),
            pos_ty,
            Box::new(move |i| cloud.point(i)[k]),
        ));
    }
    if let Some(v) = &cloud.intensity {
        props.push((
            "intensity".into(),
            Scalar::F32,
            Box::new(move |i| v[i] as f64),
        ));
    }
    if let Some(v) = &cloud.rgb {
        for (k, name) in ["red", "green", "blue"].into_iter().enumerate() {
            props.push((name.into(), Scalar::U8, Box::new(move |i| v[i][k] as f64)));
        }
    }
    if let Some(l) = &cloud.labels {
        props.push((
            "label".into(),
            Scalar::U32,
            Box::new(move |i| l.ids[i] as f64),
        ));
    }
    if let Some(v) = &cloud.instance {
        props.push((
            "instance".into(),
            Scalar::U16,
            Box::new(move |i| v[i] as f64),
        ));
    }
    if let Some(v) = &cloud.normal {
        for (k, name) in ["nx", "ny", "nz"].into_iter().enumerate() {
            props.push((name.into(), Scalar::F32, Box::new(move |i| v[i][k] as f64)));
        }
    }
    if let Some(v) = &cloud.stamp_ns {
        props.push((
            "time".into(),
            Scalar::F64,
            Box::new(move |i| (v[i] - base) as f64 * 1e-9),
        ));
    }
    if let Some(v) = &cloud.ring {
        props.push(("ring".into(), Scalar::U16, Box::new(move |i| v[i] as f64)));
    }
    for e in &cloud.extras {
        let name: String = e
            .name
            .chars()
            .map(|c| if c.is_ascii_graphic() { c } else { '_' })
            .collect();
        props.push((name, Scalar::F64, Box::new(move |i| e.values[i])));
    }
    let mut head =
        String::from("ply\nformat binary_little_endian 1.0\ncomment written by priormap\n");
    if let Some(l) = &cloud.labels {
        head += &format!("comment priormap label_scheme {}\n", l.scheme.name());
    }
    if cloud.stamp_ns.is_some() {
        head += &format!("comment priormap stamp_base_ns {base}\n");
    }
    head += &format!("element vertex {n}\n");
    for (name, ty, _) in &props {
        let t = match ty {
            Scalar::F32 => "float",
            Scalar::F64 => "double",
            Scalar::U8 => "uchar",
            Scalar::U16 => "ushort",
            Scalar::U32 => "uint",
            _ => "int",
        };
        head += &format!("property {t} {name}\n");
    }
    head += "end_header\n";
    out.write_all(head.as_bytes())?;
    let mut buf = Vec::with_capacity(1 << 20);
    for i in 0..n {
        for (_, ty, get) in &props {
            ty.write_le(get(i), &mut buf);
        }
        if buf.len() > (1 << 20) {
            out.write_all(&buf)?;
            buf.clear();
        }
    }
    out.write_all(&buf)
}
