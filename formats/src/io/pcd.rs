//! PCD v0.7 (and v0.5/v0.6) point clouds: `ascii`, `binary` and `binary_compressed` data.
//!
//! Reading accepts any field order, sizes 1/2/4/8 of types `I`, `U`, `F`, `COUNT` above one
//! (expanded to `name_0`, `name_1`, …) and `_` padding fields. Writing emits PCL-compatible
//! headers: `x y z` as `F 4` (or `F 8` beyond 10 km from zero), packed `rgb` as `F 4`, normals
//! as `normal_x/y/z`, labels as `label U 4`, stamps as `stamp_ns I 8` with a priormap comment
//! line carrying the label scheme.

use std::io::Write;
use std::path::Path;

use super::fields::{self, Column, HeaderMeta};
use super::scalar::{Cursor, HeaderLines, Scalar};
use super::{lzf, ReadOptions};
use crate::cloud::PointCloud;
use crate::error::{FormatError, Location, Result};

/// How the data section of a written PCD file is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PcdEncoding {
    /// One text line per point.
    Ascii,
    /// Raw little-endian records (the default).
    #[default]
    Binary,
    /// Field-major columns compressed with LZF.
    BinaryCompressed,
}

struct Field {
    name: String,
    ty: Scalar,
    count: usize,
}

struct Header {
    fields: Vec<Field>,
    points: usize,
    encoding: PcdEncoding,
    data_offset: usize,
    data_line: usize,
    meta: HeaderMeta,
    /// Bytes in the whole file: no header may make a reader reserve more points than this.
    file_len: usize,
}

impl Header {
    fn record_size(&self) -> usize {
        self.fields.iter().map(|f| f.ty.size() * f.count).sum()
    }
}

fn scalar_of(path: &Path, line: usize, ty: &str, size: &str) -> Result<Scalar> {
    let t = match (ty, size) {
        ("I", "1") => Scalar::I8,
        ("U", "1") => Scalar::U8,
        ("I", "2") => Scalar::I16,
        ("U", "2") => Scalar::U16,
        ("I", "4") => Scalar::I32,
        ("U", "4") => Scalar::U32,
        ("I", "8") => Scalar::I64,
        ("U", "8") => Scalar::U64,
        ("F", "4") => Scalar::F32,
        ("F", "8") => Scalar::F64,
        _ => {
            return Err(FormatError::invalid(
                path,
                Location::Line(line),
                format!("expected TYPE I/U of SIZE 1, 2, 4 or 8, or F of SIZE 4 or 8, found TYPE {ty} SIZE {size}"),
            ))
        }
    };
    Ok(t)
}

fn parse_header(path: &Path, data: &[u8]) -> Result<Header> {
    let mut lines = HeaderLines::new(path, data);
    let (mut names, mut sizes, mut types, mut counts) = (None, None, None, None);
    let (mut width, mut height, mut points): (Option<usize>, Option<usize>, Option<usize>) =
        (None, None, None);
    let mut meta = HeaderMeta::default();
    loop {
        let text = lines.next_line("a PCD header ending in a DATA line")?;
        let line_no = lines.line_no;
        if text.is_empty() {
            continue;
        }
        if let Some(comment) = text.strip_prefix('#') {
            meta.parse_comment(comment.trim());
            if line_no == 1 && !comment.contains("PCD") && !comment.trim().starts_with("priormap") {
                return Err(FormatError::invalid(
                    path,
                    Location::Line(1),
                    "expected a PCD header ('# .PCD' or VERSION)",
                ));
            }
            continue;
        }
        let mut words = text.split_whitespace();
        let key = words.next().unwrap_or_default().to_ascii_uppercase();
        let rest: Vec<&str> = words.collect();
        let number = |what: &str| -> Result<usize> {
            rest.first().and_then(|v| v.parse().ok()).ok_or_else(|| {
                FormatError::invalid(
                    path,
                    Location::Line(line_no),
                    format!("expected a whole number after {what}"),
                )
            })
        };
        match key.as_str() {
            "VERSION" => {}
            "FIELDS" | "COLUMNS" => names = Some(rest.iter().map(|s| s.to_string()).collect::<Vec<_>>()),
            "SIZE" => sizes = Some((line_no, rest.iter().map(|s| s.to_string()).collect::<Vec<_>>())),
            "TYPE" => types = Some((line_no, rest.iter().map(|s| s.to_string()).collect::<Vec<_>>())),
            "COUNT" => {
                let parsed: Option<Vec<usize>> = rest.iter().map(|s| s.parse().ok()).collect();
                counts = Some(parsed.ok_or_else(|| {
                    FormatError::invalid(path, Location::Line(line_no), "expected whole numbers after COUNT")
                })?);
            }
            "WIDTH" => width = Some(number("WIDTH")?),
            "HEIGHT" => height = Some(number("HEIGHT")?),
            "POINTS" => points = Some(number("POINTS")?),
            "VIEWPOINT" => {}
            "DATA" => {
                let encoding = match rest.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => PcdEncoding::Ascii,
                    Some("binary") => PcdEncoding::Binary,
                    Some("binary_compressed") => PcdEncoding::BinaryCompressed,
                    other => {
                        return Err(FormatError::invalid(
                            path,
                            Location::Line(line_no),
                            format!("expected DATA ascii, binary or binary_compressed, found {:?}", other.unwrap_or("")),
                        ))
                    }
                };
                let names = names.ok_or_else(|| FormatError::invalid(path, Location::Line(line_no), "expected a FIELDS line before DATA"))?;
                let (size_line, sizes) = sizes.ok_or_else(|| FormatError::invalid(path, Location::Line(line_no), "expected a SIZE line before DATA"))?;
                let (type_line, types) = types.ok_or_else(|| FormatError::invalid(path, Location::Line(line_no), "expected a TYPE line before DATA"))?;
                let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
                if sizes.len() != names.len() || types.len() != names.len() || counts.len() != names.len() {
                    return Err(FormatError::invalid(
                        path,
                        Location::Line(size_line.max(type_line)),
                        format!(
                            "expected one SIZE, TYPE and COUNT per field ({} fields), found {} sizes, {} types, {} counts",
                            names.len(), sizes.len(), types.len(), counts.len()
                        ),
                    ));
                }
                let mut fields = Vec::with_capacity(names.len());
                for i in 0..names.len() {
                    fields.push(Field {
                        name: names[i].clone(),
                        ty: scalar_of(path, type_line, &types[i].to_ascii_uppercase(), &sizes[i])?,
                        count: counts[i],
                    });
                }
                let points = match (points, width, height) {
                    (Some(p), _, _) => p,
                    (None, Some(w), h) => w.saturating_mul(h.unwrap_or(1)),
                    _ => return Err(FormatError::invalid(path, Location::Line(line_no), "expected POINTS or WIDTH before DATA")),
                };
                if let (Some(w), Some(h)) = (width, height) {
                    if w.saturating_mul(h) != points {
                        return Err(FormatError::invalid(
                            path,
                            Location::Line(line_no),
                            format!("WIDTH {w} × HEIGHT {h} does not equal POINTS {points}"),
                        ));
                    }
                }
                return Ok(Header { fields, points, encoding, data_offset: lines.pos, data_line: line_no + 1, meta, file_len: data.len() });
            }
            other => {
                return Err(FormatError::invalid(
                    path,
                    Location::Line(line_no),
                    format!("expected a PCD header keyword (VERSION, FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA), found {other:?}"),
                ))
            }
        }
    }
}

/// The columns of a header: one per field element, padding dropped.
fn columns_of(header: &Header) -> Vec<(usize, Column)> {
    let mut out = Vec::new();
    let mut offset = 0;
    for f in &header.fields {
        for k in 0..f.count {
            if f.name != "_" {
                let name = if f.count == 1 {
                    f.name.clone()
                } else {
                    format!("{}_{k}", f.name)
                };
                out.push((
                    offset,
                    Column {
                        name,
                        ty: f.ty,
                        values: Vec::with_capacity(header.points.min(header.file_len)),
                    },
                ));
            }
            offset += f.ty.size();
        }
    }
    out
}

/// Reads a PCD file already in memory (`data` is the whole file).
pub fn read(path: &Path, data: &[u8], options: &ReadOptions) -> Result<PointCloud> {
    let header = parse_header(path, data)?;
    let record = header.record_size();
    let mut cols = columns_of(&header);
    let n = header.points;
    let start = header.data_offset;
    match header.encoding {
        PcdEncoding::Binary => {
            let need = n.checked_mul(record).ok_or_else(|| {
                FormatError::invalid(
                    path,
                    Location::Line(header.data_line - 1),
                    "POINTS × record size overflows",
                )
            })?;
            let body = Cursor::new(path, data, start).take(
                need,
                &format!("{n} points of {record} bytes as the header says"),
            )?;
            decode_records(body, record, &mut cols);
            let locate = |i: usize| Location::Byte((start + i * record) as u64);
            fields::assemble(
                path,
                cols.into_iter().map(|(_, c)| c).collect(),
                header.meta,
                &locate,
                options,
            )
        }
        PcdEncoding::BinaryCompressed => {
            let mut cur = Cursor::new(path, data, start);
            let packed_len = cur.u32_le("the compressed size")? as usize;
            let unpacked_len = cur.u32_le("the uncompressed size")? as usize;
            let need = n.saturating_mul(record);
            if unpacked_len != need {
                return Err(FormatError::invalid(
                    path,
                    Location::Byte(start as u64 + 4),
                    format!("expected an uncompressed size of {need} bytes ({n} points of {record} bytes), found {unpacked_len}"),
                ));
            }
            let body_at = cur.pos;
            let packed = cur.take(packed_len, "the compressed data")?;
            let raw = lzf::decompress(packed, unpacked_len).map_err(|e| {
                FormatError::invalid(
                    path,
                    Location::Byte((body_at + e.offset) as u64),
                    format!("invalid LZF data: {}", e.message),
                )
            })?;
            // Field-major: all points of the first field element, then the next.
            let mut field_start = 0;
            let mut col_iter = cols.iter_mut().peekable();
            for f in &header.fields {
                for _ in 0..f.count {
                    let size = f.ty.size();
                    let block = &raw[field_start..field_start + size * n];
                    if f.name != "_" {
                        if let Some((_, col)) = col_iter.next() {
                            decode_block(block, size, col);
                        }
                    }
                    field_start += size * n;
                }
            }
            let locate = |_: usize| Location::Byte(body_at as u64);
            fields::assemble(
                path,
                cols.into_iter().map(|(_, c)| c).collect(),
                header.meta,
                &locate,
                options,
            )
        }
        PcdEncoding::Ascii => read_ascii(path, data, &header, cols, options),
    }
}

fn decode_records(body: &[u8], record: usize, cols: &mut [(usize, Column)]) {
    // Column by column: each inner loop has one type and one stride, so it runs tight.
    for (offset, col) in cols.iter_mut() {
        let (ty, packed) = (col.ty, fields::is_packed_rgb(&col.name));
        let recs = body.chunks_exact(record.max(1));
        if packed {
            col.values
                .extend(recs.map(|rec| ty.read_bits(&rec[*offset..], false) as f64));
        } else {
            ty.read_column(body, record, *offset, false, &mut col.values);
        }
    }
}

fn decode_block(block: &[u8], size: usize, col: &mut Column) {
    if fields::is_packed_rgb(&col.name) {
        let ty = col.ty;
        col.values.extend(
            block
                .chunks_exact(size)
                .map(|b| ty.read_bits(b, false) as f64),
        );
    } else {
        col.ty.read_column(block, size, 0, false, &mut col.values);
    }
}

fn read_ascii(
    path: &Path,
    data: &[u8],
    header: &Header,
    mut cols: Vec<(usize, Column)>,
    options: &ReadOptions,
) -> Result<PointCloud> {
    let text = std::str::from_utf8(&data[header.data_offset..]).map_err(|e| {
        FormatError::invalid(
            path,
            Location::Byte((header.data_offset + e.valid_up_to()) as u64),
            "expected ASCII point data",
        )
    })?;
    // Which token of a line feeds which column (padding tokens feed none).
    let mut token_to_col: Vec<Option<usize>> = Vec::new();
    let mut col = 0;
    for f in &header.fields {
        for _ in 0..f.count {
            token_to_col.push((f.name != "_").then(|| {
                col += 1;
                col - 1
            }));
        }
    }
    let per_line = token_to_col.len();
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    for i in 0..header.points {
        let Some((k, line)) = lines.next() else {
            return Err(FormatError::invalid(
                path,
                Location::Line(header.data_line + text.lines().count()),
                format!(
                    "expected {} point lines as POINTS says, found {i}",
                    header.points
                ),
            ));
        };
        let line_no = header.data_line + k;
        let mut tokens = line.split_whitespace();
        for slot in &token_to_col {
            let Some(tok) = tokens.next() else {
                return Err(FormatError::invalid(
                    path,
                    Location::Line(line_no),
                    format!("expected {per_line} values on the line"),
                ));
            };
            let Some(c) = slot else { continue };
            let column = &mut cols[*c].1;
            let v = if fields::is_packed_rgb(&column.name) && column.ty == Scalar::F32 {
                tok.parse::<f32>().map(|f| f.to_bits() as f64).ok()
            } else {
                tok.parse::<f64>().ok()
            };
            let Some(v) = v else {
                return Err(FormatError::invalid(
                    path,
                    Location::Line(line_no),
                    format!("expected a number for field {}, found {tok:?}", column.name),
                ));
            };
            column.values.push(v);
        }
    }
    let data_line = header.data_line;
    let locate = |i: usize| Location::Line(data_line + i);
    fields::assemble(
        path,
        cols.into_iter().map(|(_, c)| c).collect(),
        header.meta,
        &locate,
        options,
    )
}

/// One column the writer emits: header name, type, and a value per point.
struct OutColumn {
    name: &'static str,
    ty: Scalar,
    /// Write the value's low 32 bits as they are (packed colours).
    bits: bool,
    values: Vec<f64>,
    /// Custom name for extras.
    extra_name: Option<String>,
}

fn out_columns(cloud: &PointCloud) -> Vec<OutColumn> {
    let pos_ty = if fields::needs_double_positions(cloud) {
        Scalar::F64
    } else {
        Scalar::F32
    };
    let n = cloud.len();
    let col = |name, ty, values| OutColumn {
        name,
        ty,
        bits: false,
        values,
        extra_name: None,
    };
    let mut cols: Vec<OutColumn> = (0..3)
        .map(|k| {
            col(
                ["x", "y", "z"][k],
                pos_ty,
                (0..n).map(|i| cloud.point(i)[k]).collect(),
            )
        })
        .collect();
    if let Some(v) = &cloud.intensity {
        cols.push(col(
            "intensity",
            Scalar::F32,
            v.iter().map(|&x| x as f64).collect(),
        ));
    }
    if let Some(v) = &cloud.rgb {
        let packed = v
            .iter()
            .map(|c| ((c[0] as u32) << 16 | (c[1] as u32) << 8 | c[2] as u32) as f64)
            .collect();
        cols.push(OutColumn {
            name: "rgb",
            ty: Scalar::F32,
            bits: true,
            values: packed,
            extra_name: None,
        });
    }
    if let Some(l) = &cloud.labels {
        cols.push(col(
            "label",
            Scalar::U32,
            l.ids.iter().map(|&x| x as f64).collect(),
        ));
    }
    if let Some(v) = &cloud.instance {
        cols.push(col(
            "instance",
            Scalar::U16,
            v.iter().map(|&x| x as f64).collect(),
        ));
    }
    if let Some(v) = &cloud.normal {
        for (k, name) in ["normal_x", "normal_y", "normal_z"].into_iter().enumerate() {
            cols.push(col(
                name,
                Scalar::F32,
                v.iter().map(|x| x[k] as f64).collect(),
            ));
        }
    }
    if let Some(v) = &cloud.stamp_ns {
        let base = fields::stamp_base_ns(cloud);
        cols.push(col(
            "stamp_ns",
            Scalar::I64,
            v.iter().map(|&x| (x - base) as f64).collect(),
        ));
    }
    if let Some(v) = &cloud.ring {
        cols.push(col(
            "ring",
            Scalar::U16,
            v.iter().map(|&x| x as f64).collect(),
        ));
    }
    for e in &cloud.extras {
        cols.push(OutColumn {
            name: "",
            ty: Scalar::F64,
            bits: false,
            values: e.values.clone(),
            extra_name: Some(sanitize(&e.name)),
        });
    }
    cols
}

fn sanitize(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn type_letter(t: Scalar) -> &'static str {
    match t {
        Scalar::F32 | Scalar::F64 => "F",
        Scalar::U8 | Scalar::U16 | Scalar::U32 | Scalar::U64 => "U",
        _ => "I",
    }
}

fn push_value(c: &OutColumn, i: usize, out: &mut Vec<u8>) {
    if c.bits {
        out.extend_from_slice(&(c.values[i] as u32).to_le_bytes());
    } else {
        c.ty.write_le(c.values[i], out);
    }
}

/// Encodes `cloud` as a PCD file.
pub fn write(
    cloud: &PointCloud,
    encoding: PcdEncoding,
    out: &mut impl Write,
) -> std::io::Result<()> {
    let cols = out_columns(cloud);
    let n = cloud.len();
    let names: Vec<String> = cols
        .iter()
        .map(|c| c.extra_name.clone().unwrap_or_else(|| c.name.to_string()))
        .collect();
    let mut head = String::from("# .PCD v0.7 - Point Cloud Data file format\n");
    if let Some(l) = &cloud.labels {
        head += &format!("# priormap label_scheme {}\n", l.scheme.name());
    }
    if cloud.stamp_ns.is_some() {
        head += &format!(
            "# priormap stamp_base_ns {}\n",
            fields::stamp_base_ns(cloud)
        );
    }
    head += "VERSION 0.7\n";
    head += &format!("FIELDS {}\n", names.join(" "));
    head += &format!(
        "SIZE {}\n",
        cols.iter()
            .map(|c| c.ty.size().to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
    head += &format!(
        "TYPE {}\n",
        cols.iter()
            .map(|c| type_letter(c.ty))
            .collect::<Vec<_>>()
            .join(" ")
    );
    head += &format!("COUNT {}\n", vec!["1"; cols.len()].join(" "));
    head += &format!("WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n");
    head += match encoding {
        PcdEncoding::Ascii => "DATA ascii\n",
        PcdEncoding::Binary => "DATA binary\n",
        PcdEncoding::BinaryCompressed => "DATA binary_compressed\n",
    };
    out.write_all(head.as_bytes())?;
    match encoding {
        PcdEncoding::Ascii => {
            let mut line = String::new();
            for i in 0..n {
                line.clear();
                for (k, c) in cols.iter().enumerate() {
                    if k > 0 {
                        line.push(' ');
                    }
                    let v = c.values[i];
                    if c.bits {
                        line += &f32::from_bits(v as u32).to_string();
                    } else if c.ty == Scalar::F32 {
                        line += &(v as f32).to_string();
                    } else {
                        line += &v.to_string();
                    }
                }
                line.push('\n');
                out.write_all(line.as_bytes())?;
            }
        }
        PcdEncoding::Binary => {
            let mut buf = Vec::with_capacity(1 << 20);
            for i in 0..n {
                for c in &cols {
                    push_value(c, i, &mut buf);
                }
                if buf.len() > (1 << 20) {
                    out.write_all(&buf)?;
                    buf.clear();
                }
            }
            out.write_all(&buf)?;
        }
        PcdEncoding::BinaryCompressed => {
            let mut raw = Vec::new();
            for c in &cols {
                for i in 0..n {
                    push_value(c, i, &mut raw);
                }
            }
            let packed = lzf::compress(&raw);
            out.write_all(&(packed.len() as u32).to_le_bytes())?;
            out.write_all(&(raw.len() as u32).to_le_bytes())?;
            out.write_all(&packed)?;
        }
    }
    Ok(())
}
