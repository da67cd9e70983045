//! PCL's Point Cloud Data format (`.pcd`), v0.7 and older headers.
//!
//! Header keys: `VERSION`, `FIELDS` (`COLUMNS` in old files), `SIZE`, `TYPE`,
//! `COUNT` (default 1 each), `WIDTH`, `HEIGHT` (default 1), `VIEWPOINT`,
//! `POINTS` (default `WIDTH * HEIGHT`) and `DATA` (`ascii`, `binary` or
//! `binary_compressed`), which ends the header. `FIELDS`, `SIZE`, `TYPE`,
//! `WIDTH` and `DATA` are required.
//!
//! Fields `x`, `y`, `z` (required) and `intensity` (optional) may be of any
//! type (`F` 4/8, `I`/`U` 1/2/4/8) with `COUNT 1`; all other fields, of any
//! `COUNT`, are skipped. Binary data are little-endian, point-major; in
//! `binary_compressed` a `u32` compressed size and a `u32` uncompressed size
//! follow the header, then LZF data that decompress to the fields stored one
//! after another (all x, then all y, ...).
//!
//! Coordinates are metres in the cloud's own frame; the `VIEWPOINT` (sensor
//! pose) is checked but not applied, as PCL does. NaN points of organised
//! clouds are kept.

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::read_bytes;
use std::path::Path;

/// How the point data follow the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// One point per text line.
    Ascii,
    /// Packed little-endian records, point after point.
    Binary,
    /// LZF-compressed, field after field.
    BinaryCompressed,
}

/// One `FIELDS` entry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Field name, e.g. `x`.
    pub name: String,
    /// Bytes per value (`SIZE`).
    pub size: usize,
    /// `F` float, `I` signed, `U` unsigned (`TYPE`).
    pub kind: char,
    /// Values per point (`COUNT`).
    pub count: usize,
    /// Byte offset within a binary point record.
    pub offset: usize,
    /// Index of the first value in an ascii line.
    pub column: usize,
}

/// A parsed PCD header.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// The fields in file order.
    pub fields: Vec<Field>,
    /// `WIDTH` (points per row of an organised cloud).
    pub width: usize,
    /// `HEIGHT` (rows; 1 for unorganised clouds).
    pub height: usize,
    /// `POINTS`.
    pub points: usize,
    /// Sensor pose `tx ty tz qw qx qy qz` (metres, unit quaternion).
    pub viewpoint: [f64; 7],
    /// `DATA`.
    pub encoding: Encoding,
    /// Byte offset of the first data byte.
    pub data_offset: usize,
    /// 1-based line number of the first data line (for ascii).
    pub data_line: usize,
}

impl Header {
    /// Bytes per binary point record.
    pub fn point_bytes(&self) -> usize {
        self.fields.iter().map(|f| f.size * f.count).sum()
    }

    /// Values per ascii line.
    pub fn values_per_line(&self) -> usize {
        self.fields.iter().map(|f| f.count).sum()
    }

    fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// Reads a PCD file: positions in metres in the cloud's frame, intensity when
/// there is an `intensity` field.
pub fn read(path: &Path) -> Result<PointCloud> {
    let bytes = read_bytes(path)?;
    let header = parse_header(path, &bytes)?;
    let err = |place: String, expected: String| Error::format(path, place, expected);
    let [Some(fx), Some(fy), Some(fz)] = ["x", "y", "z"].map(|name| header.field(name)) else {
        return Err(err(
            "header key FIELDS".into(),
            "fields named x, y and z".into(),
        ));
    };
    let fi = header.field("intensity");
    for f in [Some(fx), Some(fy), Some(fz), fi].into_iter().flatten() {
        if f.count != 1 {
            return Err(err(
                "header key COUNT".into(),
                format!("COUNT 1 for field `{}`, found {}", f.name, f.count),
            ));
        }
    }
    let used = [fx, fy, fz];
    match header.encoding {
        Encoding::Ascii => read_ascii(path, &bytes, &header, used, fi),
        Encoding::Binary => {
            let data = &bytes[header.data_offset..];
            let need = header.points * header.point_bytes();
            if data.len() < need {
                return Err(err(
                    format!(
                        "byte {} (point {} of {})",
                        bytes.len(),
                        data.len() / header.point_bytes().max(1),
                        header.points
                    ),
                    format!(
                        "{need} bytes of binary data after the header (POINTS {} x {} bytes), \
                         found {}",
                        header.points,
                        header.point_bytes(),
                        data.len()
                    ),
                ));
            }
            Ok(gather(data, &header, used, fi, header.point_bytes(), |f| {
                f.offset
            }))
        }
        Encoding::BinaryCompressed => {
            let data = decompress(path, &bytes, &header)?;
            let n = header.points;
            Ok(gather(&data, &header, used, fi, 0, |f| n * f.offset))
        }
    }
}

/// Parses the header of `bytes`, up to and including the `DATA` line.
pub fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
    let raw = scan_header(path, bytes)?;
    let encoding = raw.encoding()?;
    let (fields, point_bytes) = raw.fields()?;
    let (width, height, points) = raw.point_counts(point_bytes)?;
    let viewpoint = raw.viewpoint()?;
    Ok(Header {
        fields,
        width,
        height,
        points,
        viewpoint,
        encoding,
        data_offset: raw.data_offset,
        data_line: raw.data.line + 1,
    })
}

/// One `KEY value...` line of a header.
struct KeyLine {
    /// The key, upper-cased.
    key: String,
    /// The words after the key.
    values: Vec<String>,
    /// 1-based line number.
    line: usize,
}

/// A header split into its key lines, before any value is interpreted.
struct RawHeader<'a> {
    /// The file, for errors.
    path: &'a Path,
    /// The key lines before `DATA`, in file order.
    keys: Vec<KeyLine>,
    /// The `DATA` line.
    data: KeyLine,
    /// Byte offset just after the `DATA` line.
    data_offset: usize,
}

/// Splits the header of `bytes` into key lines, skipping blank and `#`
/// comment lines, up to and including the `DATA` line.
fn scan_header<'a>(path: &'a Path, bytes: &[u8]) -> Result<RawHeader<'a>> {
    let mut keys = Vec::new();
    let mut start = 0;
    let mut line_no = 0;
    while start < bytes.len() {
        line_no += 1;
        let end = bytes[start..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |p| start + p);
        let text = std::str::from_utf8(&bytes[start..end])
            .map_err(|_| Error::format(path, format!("line {line_no}"), "a text header line"))?;
        start = (end + 1).min(bytes.len());
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let mut words = text.split_whitespace().map(str::to_string);
        let key = words.next().unwrap_or_default().to_ascii_uppercase();
        let entry = KeyLine {
            key,
            values: words.collect(),
            line: line_no,
        };
        if entry.key == "DATA" {
            return Ok(RawHeader {
                path,
                keys,
                data: entry,
                data_offset: start,
            });
        }
        keys.push(entry);
    }
    Err(Error::format(
        path,
        "header key DATA",
        "a `DATA ascii|binary|binary_compressed` line ending the header",
    ))
}

impl RawHeader<'_> {
    /// The last line of `key`.
    fn get(&self, key: &str) -> Option<&KeyLine> {
        self.keys.iter().rev().find(|e| e.key == key)
    }

    /// A malformed value of `key` on `line`.
    fn err(&self, key: &str, line: usize, expected: String) -> Error {
        Error::format(
            self.path,
            format!("header key {key} (line {line})"),
            expected,
        )
    }

    /// A required `key` that is not there.
    fn missing(&self, key: &str, what: &str) -> Error {
        Error::format(
            self.path,
            format!("header key {key}"),
            format!("a {key} line giving {what}"),
        )
    }

    /// The required per-field list `key`, with one value for each of `n` fields.
    fn list(&self, key: &str, what: &str, n: usize) -> Result<&KeyLine> {
        let entry = self.get(key).ok_or_else(|| self.missing(key, what))?;
        if entry.values.len() != n {
            return Err(self.err(
                key,
                entry.line,
                format!("{n} values, one per field, found {}", entry.values.len()),
            ));
        }
        Ok(entry)
    }

    /// `v`, a value of `key` on `line`, as a non-negative integer.
    fn number(&self, key: &str, line: usize, v: &str) -> Result<usize> {
        v.parse()
            .map_err(|_| self.err(key, line, format!("a non-negative integer, found `{v}`")))
    }

    /// The optional one-integer key `key`.
    fn single(&self, key: &str) -> Result<Option<usize>> {
        match self.get(key) {
            None => Ok(None),
            Some(e) if e.values.len() == 1 => self.number(key, e.line, &e.values[0]).map(Some),
            Some(e) => Err(self.err(
                key,
                e.line,
                format!("one integer, found {}", e.values.len()),
            )),
        }
    }

    /// `DATA`: how the point data are stored.
    fn encoding(&self) -> Result<Encoding> {
        match self
            .data
            .values
            .first()
            .map(|s| s.to_ascii_lowercase())
            .as_deref()
        {
            Some("ascii") => Ok(Encoding::Ascii),
            Some("binary") => Ok(Encoding::Binary),
            Some("binary_compressed") => Ok(Encoding::BinaryCompressed),
            other => Err(self.err(
                "DATA",
                self.data.line,
                format!(
                    "ascii, binary or binary_compressed, found {:?}",
                    other.unwrap_or("")
                ),
            )),
        }
    }

    /// `FIELDS` (or `COLUMNS`), `SIZE`, `TYPE` and `COUNT`: the fields with
    /// their record offsets and ascii columns, and the bytes per point.
    fn fields(&self) -> Result<(Vec<Field>, usize)> {
        let names = &self
            .get("FIELDS")
            .or_else(|| self.get("COLUMNS"))
            .ok_or_else(|| self.missing("FIELDS", "the field names"))?
            .values;
        let n = names.len();
        let sizes = self.list("SIZE", "the bytes per value of each field", n)?;
        let types = self.list("TYPE", "the type (F, I or U) of each field", n)?;
        let counts = match self.get("COUNT") {
            Some(_) => Some(self.list("COUNT", "the values per point of each field", n)?),
            None => None,
        };
        let mut fields = Vec::with_capacity(n);
        let (mut offset, mut column) = (0, 0);
        for (i, name) in names.iter().enumerate() {
            let (size, kind) = self.field_type(name, sizes, types, i)?;
            let count = match counts {
                Some(c) => self.number("COUNT", c.line, &c.values[i])?,
                None => 1,
            };
            fields.push(Field {
                name: name.clone(),
                size,
                kind,
                count,
                offset,
                column,
            });
            let next = size
                .checked_mul(count)
                .and_then(|b| Some((offset.checked_add(b)?, column.checked_add(count)?)));
            let Some(next) = next else {
                let line = counts.map_or(sizes.line, |c| c.line);
                return Err(self.err(
                    "COUNT",
                    line,
                    format!("a reasonable COUNT for field `{name}`"),
                ));
            };
            (offset, column) = next;
        }
        Ok((fields, offset))
    }

    /// The `SIZE` and `TYPE` of field `i` (`name`), checked against each other.
    fn field_type(
        &self,
        name: &str,
        sizes: &KeyLine,
        types: &KeyLine,
        i: usize,
    ) -> Result<(usize, char)> {
        let size = self.number("SIZE", sizes.line, &sizes.values[i])?;
        let kind = types.values[i].to_ascii_uppercase();
        let ok = match kind.as_str() {
            "F" => size == 4 || size == 8,
            "I" | "U" => matches!(size, 1 | 2 | 4 | 8),
            _ => false,
        };
        if !ok {
            return Err(self.err(
                "TYPE",
                types.line,
                format!(
                    "F with SIZE 4 or 8, or I/U with SIZE 1, 2, 4 or 8 for field `{name}`, \
                     found TYPE {} SIZE {size}",
                    types.values[i]
                ),
            ));
        }
        Ok((size, kind.chars().next().unwrap_or('F')))
    }

    /// `WIDTH`, `HEIGHT` and `POINTS`, consistent with each other and with
    /// data of `point_bytes` per point that fit in memory.
    fn point_counts(&self, point_bytes: usize) -> Result<(usize, usize, usize)> {
        let width = self
            .single("WIDTH")?
            .ok_or_else(|| self.missing("WIDTH", "the number of points per row"))?;
        let height = self.single("HEIGHT")?.unwrap_or(1);
        let points = self
            .single("POINTS")?
            .unwrap_or(width.saturating_mul(height));
        let points_line = self.get("POINTS").map_or(self.data.line, |e| e.line);
        if width.checked_mul(height) != Some(points) {
            return Err(self.err(
                "POINTS",
                points_line,
                format!("WIDTH x HEIGHT = {width} x {height} points, found POINTS {points}"),
            ));
        }
        if points.checked_mul(point_bytes).is_none() {
            return Err(self.err(
                "POINTS",
                points_line,
                format!("a point count whose data fit in memory, found {points}"),
            ));
        }
        Ok((width, height, points))
    }

    /// `VIEWPOINT`, identity when absent.
    fn viewpoint(&self) -> Result<[f64; 7]> {
        let mut viewpoint = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        if let Some(e) = self.get("VIEWPOINT") {
            let v = &e.values;
            let parsed: Vec<f64> = v.iter().filter_map(|s| s.parse().ok()).collect();
            if v.len() != 7 || parsed.len() != 7 {
                return Err(self.err(
                    "VIEWPOINT",
                    e.line,
                    format!("7 numbers tx ty tz qw qx qy qz, found {v:?}"),
                ));
            }
            viewpoint.copy_from_slice(&parsed);
        }
        Ok(viewpoint)
    }
}

/// Decodes one value of type `kind`/`size` at `b[..size]`, little-endian.
fn value(b: &[u8], kind: char, size: usize) -> f64 {
    let mut w = [0u8; 8];
    w[..size].copy_from_slice(&b[..size]);
    match (kind, size) {
        ('F', 4) => f64::from(f32::from_le_bytes([w[0], w[1], w[2], w[3]])),
        ('F', _) => f64::from_le_bytes(w),
        ('I', 1) => f64::from(w[0] as i8),
        ('I', 2) => f64::from(i16::from_le_bytes([w[0], w[1]])),
        ('I', 4) => f64::from(i32::from_le_bytes([w[0], w[1], w[2], w[3]])),
        ('I', _) => i64::from_le_bytes(w) as f64,
        _ => u64::from_le_bytes(w) as f64, // U: zero-extended
    }
}

/// Picks x, y, z and intensity out of binary data holding `header.points`
/// points; the value of field `f` for point `i` starts at
/// `base(f) + i * stride`, with `stride` 0 meaning the field's own width.
fn gather(
    data: &[u8],
    header: &Header,
    [fx, fy, fz]: [&Field; 3],
    fi: Option<&Field>,
    stride: usize,
    base: impl Fn(&Field) -> usize,
) -> PointCloud {
    let at = |f: &Field, i: usize| {
        let step = if stride == 0 {
            f.size * f.count
        } else {
            stride
        };
        value(&data[base(f) + i * step..], f.kind, f.size)
    };
    let n = header.points;
    let xyz = (0..n)
        .map(|i| [at(fx, i) as f32, at(fy, i) as f32, at(fz, i) as f32])
        .collect();
    let intensity = fi.map(|f| (0..n).map(|i| at(f, i) as f32).collect());
    PointCloud { xyz, intensity }
}

/// The LZF payload of a binary_compressed file, decompressed and checked.
fn decompress(path: &Path, bytes: &[u8], header: &Header) -> Result<Vec<u8>> {
    let at = header.data_offset;
    let need = header.points * header.point_bytes();
    if header.points == 0 {
        return Ok(Vec::new());
    }
    let word = |k: usize| -> Option<usize> {
        let b = bytes.get(at + 4 * k..at + 4 * k + 4)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let (Some(compressed), Some(uncompressed)) = (word(0), word(1)) else {
        return Err(Error::format(
            path,
            format!("byte {at} (after DATA)"),
            format!(
                "a u32 compressed size and a u32 uncompressed size, found {} bytes",
                bytes.len() - at
            ),
        ));
    };
    if uncompressed != need {
        return Err(Error::format(
            path,
            format!("byte {} (uncompressed size)", at + 4),
            format!(
                "{need} bytes (POINTS {} x {} bytes per point), found {uncompressed}",
                header.points,
                header.point_bytes()
            ),
        ));
    }
    let start = at + 8;
    let Some(payload) = bytes.get(start..start + compressed) else {
        return Err(Error::format(
            path,
            format!("byte {} (end of file)", bytes.len()),
            format!(
                "{compressed} bytes of LZF data from byte {start} as the compressed size says, \
                 found {}",
                bytes.len() - start
            ),
        ));
    };
    match lzf::decompress(payload, uncompressed) {
        Ok(out) if out.len() == uncompressed => Ok(out),
        Ok(out) => Err(Error::format(
            path,
            format!("byte {start} (LZF data)"),
            format!(
                "LZF data decompressing to {uncompressed} bytes, got {}",
                out.len()
            ),
        )),
        Err(e) => Err(Error::format(
            path,
            format!("byte {start} (LZF data)"),
            format!("valid LZF data decompressing to {uncompressed} bytes ({e})"),
        )),
    }
}

/// Reads ascii point lines after the header.
fn read_ascii(
    path: &Path,
    bytes: &[u8],
    header: &Header,
    [fx, fy, fz]: [&Field; 3],
    fi: Option<&Field>,
) -> Result<PointCloud> {
    let text = std::str::from_utf8(&bytes[header.data_offset..]).map_err(|e| {
        Error::format(
            path,
            format!("byte {}", header.data_offset + e.valid_up_to()),
            "ascii point data",
        )
    })?;
    let n = header.points;
    let per_line = header.values_per_line();
    let mut xyz = Vec::with_capacity(n.min(1 << 20));
    let mut intensity = fi.map(|_| Vec::with_capacity(n.min(1 << 20)));
    let mut line_no = header.data_line - 1;
    let mut values: Vec<&str> = Vec::with_capacity(per_line);
    for line in text.lines() {
        line_no += 1;
        values.clear();
        values.extend(line.split_whitespace());
        if values.is_empty() {
            continue;
        }
        if xyz.len() == n {
            return Err(Error::format(
                path,
                format!("line {line_no}"),
                format!("the end of the data after POINTS {n} points, found more lines"),
            ));
        }
        if values.len() != per_line {
            return Err(Error::format(
                path,
                format!("line {line_no} (point {})", xyz.len()),
                format!(
                    "{per_line} values as FIELDS/COUNT declare, found {}",
                    values.len()
                ),
            ));
        }
        let get = |f: &Field| -> Result<f32> {
            let s = values[f.column];
            s.parse::<f64>().map(|v| v as f32).map_err(|_| {
                Error::format(
                    path,
                    format!("line {line_no} (point {}, field {})", xyz.len(), f.name),
                    format!("a number, found `{s}`"),
                )
            })
        };
        let p = [get(fx)?, get(fy)?, get(fz)?];
        if let (Some(f), Some(out)) = (fi, intensity.as_mut()) {
            out.push(get(f)?);
        }
        xyz.push(p);
    }
    if xyz.len() != n {
        return Err(Error::format(
            path,
            format!("line {} (end of file)", line_no + 1),
            format!("POINTS {n} point lines, found {}", xyz.len()),
        ));
    }
    Ok(PointCloud { xyz, intensity })
}
