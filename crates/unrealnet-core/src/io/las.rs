//! ASPRS LAS and LAZ files (`.las`, `.laz`), via the `las` crate.
//!
//! Coordinates are the file's world coordinates (scale and offset applied), in
//! the file's units and coordinate system (metres for the projected and local
//! systems lidar data use), cast to `f32`: clouds in large georeferenced
//! coordinates lose precision and should be shifted to a local origin first.
//! Intensity is the point's `u16` intensity as `f32` (LAS always has one;
//! files that do not record it store zeros).
//!
//! ## Untrusted files
//!
//! The `las` crate and its LAZ decoder (`laz`) allocate from sizes in the
//! file before checking them against the file (an EVLR's `u64` length, the
//! chunk table's chunk count, each LAZ layer's byte count) and panic on some
//! inconsistent headers (see docs/reliability.md, "LAZ reader"). So before
//! either sees the file, [`read`] checks every size they will allocate from
//! against the file's length, and refuses what does not fit with an
//! [`Error::Format`]:
//!
//! * the header's size, the offset to the point data, each VLR (54-byte
//!   header plus its length) and the first EVLR (60-byte header plus its
//!   `u64` length) lie inside the file; the end of the point records does not
//!   overflow;
//! * LAZ: the `laszip encoded` VLR is there and well formed: a known
//!   compressor, 1-8 items of known types with their fixed sizes and a
//!   version the compressor supports, whose sizes add up to the point record
//!   length (never 0);
//! * LAZ: the chunk table's chunk count is at most what the point data can
//!   hold (each chunk starts with a raw point); layered (LAS 1.4) files must
//!   have a readable chunk table;
//! * LAZ: the points the header announces are covered by the chunk table
//!   (variable-size chunks), and number at most [`LAZ_MAX_POINTS_PER_BYTE`]
//!   per byte of compressed data (a decompression bomb is refused);
//! * LAZ, layered: every chunk the decoder will read, walked as it reads
//!   them, has its layer byte counts inside the file.
//!
//! Points are decoded in batches of at most 2^20 points and 64 MiB. As a last
//! resort a panic inside the dependency is caught and returned as an
//! [`Error::Format`].

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::open;
use std::io::{Read, Seek, SeekFrom};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

/// Points decoded per batch (bounds memory use before the data are seen).
const BATCH: u64 = 1 << 20;

/// Bytes of decoded point records per batch, at most.
const BATCH_BYTES: u64 = 64 << 20;

/// The most points a LAZ file may announce per byte of its compressed point
/// data: 256 points a byte is 1/32 bit a point, where lidar scans compress to
/// 1-10 bytes a point. Larger claims are refused as decompression bombs
/// (they bound the decoded cloud at 4 KiB per byte of file).
pub const LAZ_MAX_POINTS_PER_BYTE: u64 = 256;

/// Reads a LAS or LAZ file: world coordinates as `f32`, intensity as `f32`.
///
/// A file with fewer point records than its header says is an
/// [`Error::Format`] naming the first missing point; so is a file whose
/// sizes do not fit its length (module docs, "Untrusted files").
pub fn read(path: &Path) -> Result<PointCloud> {
    let file_len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    let plan = precheck(path, file_len)?;
    match catch_unwind(AssertUnwindSafe(|| decode(path, file_len, &plan))) {
        Ok(result) => result,
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("no message");
            Err(Error::format(
                path,
                "header, variable length records or point data",
                format!("data the LAS/LAZ decoder can read (it panicked: {msg})"),
            ))
        }
    }
}

/// What the pre-checks learnt that the decode needs.
struct Plan {
    /// Offset to the point data.
    data_start: u64,
    /// Point record length.
    record_len: u64,
    /// `Some` for LAZ.
    laz: Option<LazPlan>,
}

struct LazPlan {
    vlr: ::laz::LazVlr,
    /// Sum of the item sizes (= the record length).
    items_size: u64,
    /// Layers per chunk, for layered (LAS 1.4) compression.
    layers: Option<usize>,
    /// The chunk table as the decoder reads it, when it has one.
    table: Option<::laz::laszip::ChunkTable>,
}

fn decode(path: &Path, file_len: u64, plan: &Plan) -> Result<PointCloud> {
    let mut reader = ::las::Reader::new(open(path)?).map_err(|e| {
        Error::format(
            path,
            "header, variable length records or LAZ chunk table",
            format!("a LAS/LAZ file ({e})"),
        )
    })?;
    let total = reader.header().number_of_points();
    match &plan.laz {
        None => check_size(path, reader.header(), total)?,
        Some(laz) => check_laz_points(path, file_len, plan, laz, total)?,
    }
    let batch_points = BATCH.min((BATCH_BYTES / plan.record_len.max(1)).max(1));
    let cap = usize::try_from(total.min(batch_points)).unwrap_or(0);
    let mut xyz = Vec::with_capacity(cap);
    let mut intensity = Vec::with_capacity(cap);
    let mut batch = ::las::PointDataBuilder::new()
        .for_header(reader.header())
        .build();
    let mut done = 0u64;
    while done < total {
        let want = (total - done).min(batch_points);
        let got = reader.fill_points(want, &mut batch).map_err(|e| {
            Error::format(
                path,
                format!("point {done} or after"),
                format!("{total} point records as the header says ({e})"),
            )
        })?;
        if got < want {
            return Err(Error::format(
                path,
                format!("point {}", done + got),
                format!("{total} point records as the header says"),
            ));
        }
        let (x, y, z) = (batch.x(), batch.y(), batch.z());
        xyz.extend(
            x.zip(y)
                .zip(z)
                .map(|((x, y), z)| [x as f32, y as f32, z as f32]),
        );
        intensity.extend(batch.intensity().map(f32::from));
        done += got;
    }
    Ok(PointCloud {
        xyz,
        intensity: Some(intensity),
    })
}

/// For uncompressed LAS, refuses up front a file too short for the point
/// records its header announces, naming the first missing point.
fn check_size(path: &Path, header: &::las::Header, total: u64) -> Result<()> {
    let format = header.point_format();
    if format.is_compressed {
        return Ok(());
    }
    let Ok(raw) = header.clone().into_raw() else {
        return Ok(());
    };
    let file_len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    let start = u64::from(raw.offset_to_point_data);
    let record = u64::from(format.len());
    let whole = file_len.saturating_sub(start) / record.max(1);
    if whole < total {
        return Err(Error::format(
            path,
            format!("byte {file_len} (end of file, point {whole} of {total})"),
            format!(
                "{total} point records of {record} bytes from byte {start} as the header says, \
                 found {whole}"
            ),
        ));
    }
    Ok(())
}

/// `n` bytes at `at`, or a format error naming `what` when the file ends
/// first. `n` is small (at most a VLR's 64 KiB).
fn bytes_at(
    path: &Path,
    f: &mut impl ReadSeek,
    file_len: u64,
    at: u64,
    n: u64,
    what: &str,
) -> Result<Vec<u8>> {
    let end = at
        .checked_add(n)
        .filter(|&e| e <= file_len)
        .ok_or_else(|| {
            Error::format(
                path,
                format!("byte {at} ({what})"),
                format!("{n} bytes of {what} inside the file of {file_len} bytes"),
            )
        })?;
    f.seek(SeekFrom::Start(at))
        .map_err(|e| Error::io(path, e))?;
    let mut buf = vec![0u8; usize::try_from(end - at).unwrap_or(0)];
    f.read_exact(&mut buf).map_err(|e| Error::io(path, e))?;
    Ok(buf)
}

trait ReadSeek: Read + Seek {}
impl<T: Read + Seek> ReadSeek for T {}

fn le_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn le_u64(b: &[u8], at: usize) -> u64 {
    let mut v = [0u8; 8];
    v.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(v)
}

/// The checks of the module docs that need only the header, the VLRs and
/// the chunk table; the point-count checks follow in [`check_laz_points`].
fn precheck(path: &Path, file_len: u64) -> Result<Plan> {
    let mut f = open(path)?;
    let raw = ::las::raw::Header::read_from(&mut f)
        .map_err(|e| Error::format(path, "header", format!("a LAS/LAZ header ({e})")))?;
    let fmt = |place: String, expected: String| Error::format(path, place, expected);
    let header_size = u64::from(raw.header_size);
    let data_start = u64::from(raw.offset_to_point_data);
    if header_size > file_len || data_start > file_len {
        return Err(fmt(
            "header_size / offset_to_point_data".into(),
            format!(
                "a header of {header_size} bytes and point data from byte {data_start} inside \
                 the file of {file_len} bytes"
            ),
        ));
    }
    let record_len = u64::from(raw.point_data_record_length);
    let points = u64::from(raw.number_of_point_records).max(
        raw.large_file
            .map(|l| l.number_of_point_records)
            .unwrap_or(0),
    );
    if points
        .checked_mul(record_len)
        .and_then(|b| b.checked_add(data_start))
        .is_none()
    {
        return Err(fmt(
            "number_of_point_records".into(),
            format!("point records that end inside 2^64 bytes, got {points} of {record_len} bytes"),
        ));
    }

    // VLRs: a 54-byte header and a u16 length each, all inside the file.
    let mut pos = header_size;
    let mut laszip: Option<Vec<u8>> = None;
    for i in 0..raw.number_of_variable_length_records {
        let what = format!("VLR {i} header");
        let head = bytes_at(path, &mut f, file_len, pos, 54, &what)?;
        let len = u64::from(le_u16(&head, 20));
        let user_id = &head[2..18];
        let user_id = &user_id[..user_id.iter().position(|&b| b == 0).unwrap_or(16)];
        let data = pos + 54;
        if user_id == b"laszip encoded" && le_u16(&head, 18) == 22204 && laszip.is_none() {
            laszip = Some(bytes_at(path, &mut f, file_len, data, len, "the LAZ VLR")?);
        } else if data + len > file_len {
            return Err(fmt(
                format!("byte {pos} (VLR {i})"),
                format!("{len} bytes of VLR data inside the file of {file_len} bytes"),
            ));
        }
        pos = data + len;
    }

    // The first EVLR (the only one the las crate reads): a u64 length.
    if let Some(evlr) = raw.evlr
        && evlr.start_of_first_evlr > 0
        && evlr.number_of_evlrs > 0
    {
        let head = bytes_at(
            path,
            &mut f,
            file_len,
            evlr.start_of_first_evlr,
            60,
            "the first EVLR's header",
        )?;
        let len = le_u64(&head, 20);
        if (evlr.start_of_first_evlr + 60)
            .checked_add(len)
            .is_none_or(|e| e > file_len)
        {
            return Err(fmt(
                format!("byte {} (first EVLR)", evlr.start_of_first_evlr),
                format!("{len} bytes of EVLR data inside the file of {file_len} bytes"),
            ));
        }
    }

    let format = ::las::point::Format::new(raw.point_data_record_format).map_err(|e| {
        fmt(
            "point_data_record_format".into(),
            format!("a LAS point format ({e})"),
        )
    })?;
    if !format.is_compressed {
        return Ok(Plan {
            data_start,
            record_len,
            laz: None,
        });
    }
    let Some(data) = laszip else {
        return Err(fmt(
            "variable length records".into(),
            "the `laszip encoded` VLR (record 22204) of a LAZ file".into(),
        ));
    };
    let (vlr, items_size, layers) = check_laz_vlr(path, &data, record_len)?;
    let pointwise = le_u16(&data, 0) == 1;
    let table = if pointwise {
        // point-wise: one chunk, no table
        None
    } else {
        read_chunk_table(path, &mut f, file_len, data_start, &vlr, items_size)?
    };
    if layers.is_some() && table.is_none() {
        return Err(fmt(
            format!("byte {data_start} (chunk table offset)"),
            "a readable chunk table (layered LAZ)".into(),
        ));
    }
    Ok(Plan {
        data_start,
        record_len,
        laz: Some(LazPlan {
            vlr,
            items_size,
            layers,
            table,
        }),
    })
}

/// Checks the `laszip encoded` VLR's data; gives the parsed VLR, the sum of
/// its item sizes and, for layered compression, the layers per chunk.
fn check_laz_vlr(
    path: &Path,
    data: &[u8],
    record_len: u64,
) -> Result<(::laz::LazVlr, u64, Option<usize>)> {
    let bad = |expected: String| Error::format(path, "the LAZ VLR (laszip encoded)", expected);
    if data.len() < 34 {
        return Err(bad(format!("at least 34 bytes, got {}", data.len())));
    }
    let compressor = le_u16(data, 0);
    let layered = match compressor {
        1 | 2 => false,
        3 => true,
        c => return Err(bad(format!("compressor 1, 2 or 3, got {c}"))),
    };
    let n_items = usize::from(le_u16(data, 32));
    if !(1..=8).contains(&n_items) || data.len() < 34 + 6 * n_items {
        return Err(bad(format!(
            "1 to 8 items of 6 bytes after 34 bytes, got {n_items} in {} bytes",
            data.len()
        )));
    }
    let mut items_size = 0u64;
    let mut layers = 0usize;
    for i in 0..n_items {
        let at = 34 + 6 * i;
        let (kind, size, version) = (le_u16(data, at), le_u16(data, at + 2), le_u16(data, at + 4));
        // (fixed size or None for extra bytes, layers, is a LAS 1.4 item)
        let (fixed, item_layers, v14) = match kind {
            0 => (None, 0, false),
            6 => (Some(20), 0, false),
            7 => (Some(8), 0, false),
            8 => (Some(6), 0, false),
            9 => (Some(29), 0, false),
            10 => (Some(30), 9, true),
            11 => (Some(6), 1, true),
            12 => (Some(8), 2, true),
            13 => (Some(29), 1, true),
            14 => (None, usize::from(size), true),
            k => return Err(bad(format!("item {i}: a known item type, got {k}"))),
        };
        if fixed.is_some_and(|s| s != size) || size == 0 {
            return Err(bad(format!(
                "item {i} (type {kind}): size {}, got {size}",
                fixed.map_or("1 or more".to_string(), |s| s.to_string())
            )));
        }
        let versions = if layered { 3..=4 } else { 1..=2 };
        if v14 != layered || !versions.contains(&version) {
            return Err(bad(format!(
                "item {i} (type {kind}): an item and version {versions:?} of compressor \
                 {compressor}, got version {version}"
            )));
        }
        items_size += u64::from(size);
        layers += item_layers;
    }
    if items_size != record_len {
        return Err(bad(format!(
            "items adding up to the point record length {record_len}, got {items_size} bytes"
        )));
    }
    let vlr = ::laz::LazVlr::from_buffer(data).map_err(|e| bad(format!("a LAZ VLR ({e})")))?;
    Ok((vlr, items_size, layered.then_some(layers)))
}

/// Bounds the chunk table's chunk count by what the point data can hold,
/// then reads it as the decoder will (`None` where the decoder goes on
/// without one).
fn read_chunk_table(
    path: &Path,
    f: &mut impl ReadSeek,
    file_len: u64,
    data_start: u64,
    vlr: &::laz::LazVlr,
    items_size: u64,
) -> Result<Option<::laz::laszip::ChunkTable>> {
    let head = bytes_at(path, f, file_len, data_start, 8, "the chunk table offset")?;
    // the decoder's rule: an offset at or before the point data means "look
    // in the file's last 8 bytes"
    let mut offset = le_u64(&head, 0) as i64;
    if offset <= data_start as i64 && file_len >= 8 {
        offset = le_u64(
            &bytes_at(path, f, file_len, file_len - 8, 8, "the last 8 bytes")?,
            0,
        ) as i64;
    }
    if offset <= data_start as i64 {
        return if vlr.uses_variable_size_chunks() {
            Err(Error::format(
                path,
                format!("byte {data_start} (chunk table offset)"),
                "a chunk table (variable-size chunks)",
            ))
        } else {
            Ok(None)
        };
    }
    let table_start = offset as u64;
    let head = bytes_at(path, f, file_len, table_start, 8, "the chunk table header")?;
    let chunks = u64::from(le_u32(&head, 4));
    let room = table_start.saturating_sub(data_start + 8) / items_size.max(1);
    if chunks > room {
        return Err(Error::format(
            path,
            format!("byte {table_start} (chunk table)"),
            format!(
                "at most {room} chunks (each starts with a raw point of {items_size} bytes in \
                 the {} bytes of point data), got {chunks}",
                table_start.saturating_sub(data_start + 8)
            ),
        ));
    }
    f.seek(SeekFrom::Start(data_start))
        .map_err(|e| Error::io(path, e))?;
    match ::laz::laszip::ChunkTable::read_from(&mut *f, vlr) {
        Ok(t) => Ok(Some(t)),
        Err(e) if vlr.uses_variable_size_chunks() => Err(Error::format(
            path,
            format!("byte {table_start} (chunk table)"),
            format!("a readable chunk table ({e})"),
        )),
        Err(_) => Ok(None),
    }
}

/// The point-count checks of LAZ: the decompression-bomb limit, the chunk
/// table covering every point (variable-size chunks), and, for layered
/// compression, every chunk the decoder will read holding its layers.
fn check_laz_points(
    path: &Path,
    file_len: u64,
    plan: &Plan,
    laz: &LazPlan,
    total: u64,
) -> Result<()> {
    let data = file_len.saturating_sub(plan.data_start);
    let most = data.saturating_mul(LAZ_MAX_POINTS_PER_BYTE);
    if total > most {
        return Err(Error::format(
            path,
            "number_of_point_records",
            format!(
                "at most {most} points ({LAZ_MAX_POINTS_PER_BYTE} per byte of the {data} bytes \
                 of compressed data), got {total}"
            ),
        ));
    }
    let variable = laz.vlr.uses_variable_size_chunks();
    // points in chunk `i` as the decoder counts them; `None`: past the table
    let chunk_points = |i: usize| -> Option<u64> {
        if variable {
            let t = laz.table.as_ref()?;
            (i < t.len()).then(|| t[i].point_count)
        } else {
            Some(u64::from(laz.vlr.chunk_size()))
        }
    };
    if variable && laz.table.is_some() {
        let mut left = total;
        let mut i = 0;
        while left > 0 {
            match chunk_points(i) {
                None => {
                    return Err(Error::format(
                        path,
                        "chunk table",
                        format!(
                            "chunks covering the {total} points of the header, got {} chunks \
                             covering {}",
                            i,
                            total - left
                        ),
                    ));
                }
                Some(0) => break,
                Some(n) => left -= n.min(left),
            }
            i += 1;
        }
    }
    let Some(layers) = laz.layers else {
        return Ok(());
    };
    // walk the layered chunks as the decoder reads them: raw first point,
    // u32 point count, a u32 byte count per layer, the layers
    let mut f = open(path)?;
    let mut pos = plan.data_start + 8;
    let mut left = total;
    let mut i = 0usize;
    let sizes_len = 4 + 4 * layers as u64;
    while left > 0 {
        let at = pos + laz.items_size;
        let sizes = bytes_at(
            path,
            &mut f,
            file_len,
            at,
            sizes_len,
            &format!("chunk {i}'s point count and layer sizes"),
        )?;
        let body: u64 = (0..layers)
            .map(|l| u64::from(le_u32(&sizes, 4 + 4 * l)))
            .sum();
        let body_start = at + sizes_len;
        if body > file_len - body_start {
            return Err(Error::format(
                path,
                format!("byte {at} (chunk {i} layer sizes)"),
                format!(
                    "layers inside the file ({} bytes left), got {body} bytes",
                    file_len - body_start
                ),
            ));
        }
        match chunk_points(i) {
            None | Some(0) => break,
            Some(n) => left -= n.min(left),
        }
        pos = body_start + body;
        i += 1;
    }
    Ok(())
}
