//! Scalar types shared by the record-based formats (PCD, PLY) and a bounds-checked byte cursor.

use std::path::Path;

use crate::error::{FormatError, Location, Result};

/// A numeric type of one value in a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// Signed 8 bits.
    I8,
    /// Unsigned 8 bits.
    U8,
    /// Signed 16 bits.
    I16,
    /// Unsigned 16 bits.
    U16,
    /// Signed 32 bits.
    I32,
    /// Unsigned 32 bits.
    U32,
    /// Signed 64 bits.
    I64,
    /// Unsigned 64 bits.
    U64,
    /// IEEE 754 single.
    F32,
    /// IEEE 754 double.
    F64,
}

impl Scalar {
    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::I64 | Scalar::U64 | Scalar::F64 => 8,
        }
    }

    /// True for the floating-point types.
    pub fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Decodes one value from the start of `b` (at least `size()` bytes).
    #[inline]
    pub fn read(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:literal) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big_endian {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => get!(i16, 2),
            Scalar::U16 => get!(u16, 2),
            Scalar::I32 => get!(i32, 4),
            Scalar::U32 => get!(u32, 4),
            Scalar::I64 => get!(i64, 8),
            Scalar::U64 => get!(u64, 8),
            Scalar::F32 => get!(f32, 4),
            Scalar::F64 => get!(f64, 8),
        }
    }

    /// Decodes the value at `offset` of every `stride`-byte record of `records` onto `out`
    /// (a whole column at once: one loop per type, with nothing to decide per value).
    pub fn read_column(
        self,
        records: &[u8],
        stride: usize,
        offset: usize,
        big_endian: bool,
        out: &mut Vec<f64>,
    ) {
        let recs = records.chunks_exact(stride.max(1));
        out.reserve(recs.len());
        macro_rules! column {
            ($t:ty, $n:literal) => {{
                let value = |rec: &[u8]| {
                    let mut a = [0u8; $n];
                    a.copy_from_slice(&rec[offset..offset + $n]);
                    a
                };
                if big_endian {
                    out.extend(recs.map(|rec| <$t>::from_be_bytes(value(rec)) as f64));
                } else {
                    out.extend(recs.map(|rec| <$t>::from_le_bytes(value(rec)) as f64));
                }
            }};
        }
        match self {
            Scalar::I8 => out.extend(recs.map(|rec| rec[offset] as i8 as f64)),
            Scalar::U8 => out.extend(recs.map(|rec| rec[offset] as f64)),
            Scalar::I16 => column!(i16, 2),
            Scalar::U16 => column!(u16, 2),
            Scalar::I32 => column!(i32, 4),
            Scalar::U32 => column!(u32, 4),
            Scalar::I64 => column!(i64, 8),
            Scalar::U64 => column!(u64, 8),
            Scalar::F32 => column!(f32, 4),
            Scalar::F64 => column!(f64, 8),
        }
    }

    /// Decodes one value as raw bits (for packed colours), zero-extended.
    #[inline]
    pub fn read_bits(self, b: &[u8], big_endian: bool) -> u64 {
        let n = self.size();
        let mut a = [0u8; 8];
        if big_endian {
            for (i, &v) in b[..n].iter().rev().enumerate() {
                a[i] = v;
            }
        } else {
            a[..n].copy_from_slice(&b[..n]);
        }
        u64::from_le_bytes(a)
    }

    /// Encodes `v` (rounded and saturated for integer types) little-endian onto `out`.
    #[inline]
    pub fn write_le(self, v: f64, out: &mut Vec<u8>) {
        match self {
            Scalar::I8 => out.push(v.round() as i8 as u8),
            Scalar::U8 => out.push(v.round() as u8),
            Scalar::I16 => out.extend_from_slice(&(v.round() as i16).to_le_bytes()),
            Scalar::U16 => out.extend_from_slice(&(v.round() as u16).to_le_bytes()),
            Scalar::I32 => out.extend_from_slice(&(v.round() as i32).to_le_bytes()),
            Scalar::U32 => out.extend_from_slice(&(v.round() as u32).to_le_bytes()),
            Scalar::I64 => out.extend_from_slice(&(v.round() as i64).to_le_bytes()),
            Scalar::U64 => out.extend_from_slice(&(v.round() as u64).to_le_bytes()),
            Scalar::F32 => out.extend_from_slice(&(v as f32).to_le_bytes()),
            Scalar::F64 => out.extend_from_slice(&v.to_le_bytes()),
        }
    }
}

/// A cursor over a file's bytes that names the file and offset in every error.
pub struct Cursor<'a> {
    /// The file, for errors.
    pub path: &'a Path,
    /// All of the file's bytes.
    pub data: &'a [u8],
    /// The current offset.
    pub pos: usize,
}

impl<'a> Cursor<'a> {
    /// A cursor at `pos` in `data`.
    pub fn new(path: &'a Path, data: &'a [u8], pos: usize) -> Self {
        Cursor { path, data, pos }
    }

    /// Bytes left after the cursor.
    pub fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    /// The next `n` bytes; the error says what they were to hold.
    pub fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if self.remaining() < n {
            return Err(FormatError::invalid(
                self.path,
                Location::Byte(self.pos as u64),
                format!(
                    "expected {what} ({n} bytes), but the file ends after {} bytes",
                    self.remaining()
                ),
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// A little-endian u32.
    pub fn u32_le(&mut self, what: &str) -> Result<u32> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
}

/// Reads a text header line by line, counting lines, for PCD and PLY.
pub struct HeaderLines<'a> {
    path: &'a Path,
    data: &'a [u8],
    /// Offset of the next line (after the header: where the data starts).
    pub pos: usize,
    /// Number of the line last returned, 1-based.
    pub line_no: usize,
}

impl<'a> HeaderLines<'a> {
    /// Lines of `data` from its start.
    pub fn new(path: &'a Path, data: &'a [u8]) -> Self {
        HeaderLines {
            path,
            data,
            pos: 0,
            line_no: 0,
        }
    }

    /// The next line, trimmed; at the end of the file, an error saying `expected`.
    pub fn next_line(&mut self, expected: &str) -> Result<&'a str> {
        self.line_no += 1;
        if self.pos >= self.data.len() {
            return Err(FormatError::invalid(
                self.path,
                Location::Line(self.line_no),
                format!("expected {expected}, but the file ended"),
            ));
        }
        let end = self.data[self.pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(self.data.len(), |e| self.pos + e);
        let raw = &self.data[self.pos..end];
        self.pos = (end + 1).min(self.data.len());
        std::str::from_utf8(raw).map(str::trim).map_err(|_| {
            FormatError::invalid(
                self.path,
                Location::Line(self.line_no),
                "expected a text header line (not UTF-8)",
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_round_trips() {
        for (t, v) in [
            (Scalar::I8, -5.0),
            (Scalar::U8, 200.0),
            (Scalar::I16, -300.0),
            (Scalar::U16, 60000.0),
            (Scalar::I32, -70000.0),
            (Scalar::U32, 4e9),
            (Scalar::I64, -1.5e15),
            (Scalar::U64, 1.7e18),
            (Scalar::F32, 0.25),
            (Scalar::F64, 1.0 / 3.0),
        ] {
            let mut out = Vec::new();
            t.write_le(v, &mut out);
            assert_eq!(out.len(), t.size());
            assert_eq!(t.read(&out, false), v, "{t:?}");
            let be: Vec<u8> = out.iter().rev().copied().collect();
            assert_eq!(t.read(&be, true), v, "{t:?} big-endian");
        }
    }

    #[test]
    fn a_column_reads_as_its_values_one_by_one() {
        // Records of a padding byte, then the value, then two more bytes, in both byte orders.
        for t in [
            Scalar::I8,
            Scalar::U8,
            Scalar::I16,
            Scalar::U16,
            Scalar::I32,
            Scalar::U32,
            Scalar::I64,
            Scalar::U64,
            Scalar::F32,
            Scalar::F64,
        ] {
            let stride = t.size() + 3;
            let records: Vec<u8> = (0..5 * stride).map(|b| (b * 37 % 251) as u8).collect();
            for big_endian in [false, true] {
                let mut column = vec![-1.0];
                t.read_column(&records, stride, 1, big_endian, &mut column);
                let one_by_one: Vec<f64> = records
                    .chunks_exact(stride)
                    .map(|rec| t.read(&rec[1..], big_endian))
                    .collect();
                assert_eq!(column[0], -1.0, "appended");
                // Bit for bit (a NaN from random bytes compares unequal).
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&column[1..]), bits(&one_by_one), "{t:?} {big_endian}");
            }
        }
    }

    #[test]
    fn short_reads_name_the_offset() {
        let p = Path::new("x.bin");
        let mut c = Cursor::new(p, &[1, 2, 3], 1);
        let e = c.take(4, "a header").unwrap_err().to_string();
        assert!(
            e.contains("x.bin") && e.contains("byte 1") && e.contains("a header"),
            "{e}"
        );
    }
}
