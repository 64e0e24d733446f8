//! PCL's PCD format (v0.7) through `pcd-rs`: ascii, binary and binary_compressed, in and out.
//!
//! Read: `x y z` (any numeric type), optional `normal_x normal_y normal_z`, `rgb`/`rgba` (PCL's
//! packed float or uint32), `label` and `segment`. `VIEWPOINT`'s translation is the sensor origin.
//! Points with a non-finite position (PCL marks missing readings of organised clouds with NaN)
//! are dropped and counted; a non-finite normal is read as "no normal".
//!
//! Written fields: `x y z normal_x normal_y normal_z rgb segment label` (`F F F F F F F I I`),
//! the names and types PCL's `PointXYZRGBNormal` and CloudCompare/Open3D expect. A point without
//! a normal gets `NaN` normals (PCL's own convention); `segment`/`label` are `-1` for none.

use std::io::{Cursor, Write};
use std::path::Path;

use pcd_rs::{
    DataKind, DynReader, DynRecord, DynWriter, Field, PcdMeta, Schema, ValueKind, WriterInit,
};

use super::{Format, Import, Location, ReadError, WriteError, display_colour, id_or_minus_one};
use crate::cloud::Cloud;

/// How a PCD payload is encoded on export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum PcdEncoding {
    /// Text, one point per line.
    Ascii,
    /// Packed little-endian records.
    Binary,
    /// LZF-compressed, one column per field (PCL's `binary_compressed`).
    BinaryCompressed,
}

/// Where the header ends: the number of header lines and the byte offset of the payload.
fn header_extent(bytes: &[u8]) -> Option<(usize, usize)> {
    let mut start = 0;
    let mut line = 0;
    while start < bytes.len() {
        let end = bytes[start..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |p| start + p + 1);
        line += 1;
        let text = String::from_utf8_lossy(&bytes[start..end]);
        if text.trim_start().to_ascii_uppercase().starts_with("DATA") {
            return Some((line, end));
        }
        start = end;
    }
    None
}

fn scalar(field: &Field, index: usize) -> Option<f64> {
    match field {
        Field::I8(v) => v.get(index).map(|&x| f64::from(x)),
        Field::I16(v) => v.get(index).map(|&x| f64::from(x)),
        Field::I32(v) => v.get(index).map(|&x| f64::from(x)),
        Field::I64(v) => v.get(index).map(|&x| x as f64),
        Field::U8(v) => v.get(index).map(|&x| f64::from(x)),
        Field::U16(v) => v.get(index).map(|&x| f64::from(x)),
        Field::U32(v) => v.get(index).map(|&x| f64::from(x)),
        Field::U64(v) => v.get(index).map(|&x| x as f64),
        Field::F32(v) => v.get(index).map(|&x| f64::from(x)),
        Field::F64(v) => v.get(index).copied(),
    }
}

/// PCL packs colour as the bits of a float (`rgb`) or a uint32 (`rgba`): `0x00RRGGBB`.
fn packed_rgb(field: &Field) -> Option<[u8; 3]> {
    let bits = match field {
        Field::F32(v) => v.first()?.to_bits(),
        Field::U32(v) => *v.first()?,
        Field::I32(v) => v.first()?.cast_unsigned(),
        _ => return None,
    };
    Some([(bits >> 16) as u8, (bits >> 8) as u8, bits as u8])
}

fn id_value(field: &Field) -> Option<u32> {
    let v = scalar(field, 0)?;
    (v >= 0.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0).then_some(v as u32)
}

/// The bytes of one binary record, and for every encoding a check that one point's values
/// (the `COUNT`s summed) can be in the file at all: a damaged `COUNT` must not overflow the
/// arithmetic (here or in pcd-rs) nor make pcd-rs expect billions of values per line.
fn record_size(
    path: &Path,
    bytes: &[u8],
    data_start: usize,
    meta: &PcdMeta,
) -> Result<u64, ReadError> {
    let available = (bytes.len() - data_start) as u64;
    let mut size: u64 = 0;
    let mut values: u64 = 0;
    for f in meta.field_defs.iter() {
        size = (f.kind.byte_size() as u64)
            .checked_mul(f.count)
            .and_then(|s| s.checked_add(size))
            .ok_or_else(|| {
                ReadError::malformed(
                    path,
                    Location::Header,
                    format!(
                        "COUNT {} of field `{}` is too large for any file",
                        f.count, f.name
                    ),
                )
            })?;
        values = values.saturating_add(f.count);
    }
    // A point of an ascii payload takes at least a byte per value, a binary one `size` bytes;
    // with no points at all, nothing of a point is read.
    if meta.num_points > 0 && values > available {
        return Err(ReadError::malformed(
            path,
            Location::Header,
            format!(
                "the fields' COUNTs add up to {values} values per point, more than the \
                 {available} bytes after the header hold"
            ),
        ));
    }
    Ok(size)
}

/// The most bytes LZF expands one compressed byte to: a 3-byte back reference copies 264.
const LZF_MAX_EXPANSION: u64 = 88;

/// Checks the payload size the header implies against the file, so that a corrupted `POINTS`
/// or compressed-size word is a clear error rather than a huge allocation or a short read.
fn check_payload(
    path: &Path,
    bytes: &[u8],
    data_start: usize,
    kind: DataKind,
    points: u64,
    record_size: u64,
) -> Result<(), ReadError> {
    let available = (bytes.len() - data_start) as u64;
    let needed = points.checked_mul(record_size);
    match kind {
        DataKind::Ascii => Ok(()),
        DataKind::Binary => match needed {
            Some(n) if n <= available => Ok(()),
            _ => Err(ReadError::malformed(
                path,
                Location::Byte(bytes.len() as u64),
                format!(
                    "truncated binary payload: header declares {points} points of {record_size} \
                     bytes, the file holds {available} bytes after the header"
                ),
            )),
        },
        DataKind::BinaryCompressed => {
            let word = |at: usize| -> Option<u64> {
                let b = bytes.get(at..at + 4)?;
                Some(u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            };
            let (Some(compressed), Some(uncompressed)) = (word(data_start), word(data_start + 4))
            else {
                return Err(ReadError::malformed(
                    path,
                    Location::Byte(bytes.len() as u64),
                    "binary_compressed payload ends before its two size words",
                ));
            };
            if compressed > available.saturating_sub(8) {
                return Err(ReadError::malformed(
                    path,
                    Location::Byte(data_start as u64),
                    format!(
                        "truncated compressed payload: {compressed} bytes declared, {} present",
                        available.saturating_sub(8)
                    ),
                ));
            }
            // pcd-rs allocates the uncompressed size before decompressing: 4 GiB for a
            // damaged size word, however short the file.
            if uncompressed > compressed.saturating_mul(LZF_MAX_EXPANSION) {
                return Err(ReadError::malformed(
                    path,
                    Location::Byte(data_start as u64 + 4),
                    format!(
                        "uncompressed size {uncompressed} is more than {compressed} compressed \
                         bytes can hold"
                    ),
                ));
            }
            if needed != Some(uncompressed) {
                return Err(ReadError::malformed(
                    path,
                    Location::Byte(data_start as u64 + 4),
                    format!(
                        "uncompressed size {uncompressed} does not match {points} points of \
                         {record_size} bytes"
                    ),
                ));
            }
            Ok(())
        }
    }
}

/// Reads a PCD file.
pub fn read(path: &Path) -> Result<Import, ReadError> {
    let bytes = super::read_bytes(path)?;
    parse(path, &bytes)
}

/// Parses PCD bytes; `path` only names the source in errors.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Import, ReadError> {
    let (header_lines, data_start) = header_extent(bytes).ok_or_else(|| {
        ReadError::malformed(path, Location::End, "no DATA line: header is incomplete")
    })?;
    let header_error = |e: pcd_rs::Error| match e {
        pcd_rs::Error::ParseError { line, desc } => {
            ReadError::malformed(path, Location::Line(line), desc)
        }
        other => ReadError::malformed(path, Location::Header, other.to_string()),
    };
    // The header alone first: its sizes are checked against the file before pcd-rs reads (and
    // for binary_compressed, allocates and decompresses) the payload.
    let meta = PcdMeta::from_reader(Cursor::new(bytes)).map_err(header_error)?;
    let record_size = record_size(path, bytes, data_start, &meta)?;
    check_payload(
        path,
        bytes,
        data_start,
        meta.data,
        meta.num_points,
        record_size,
    )?;
    let reader = DynReader::from_bytes(bytes).map_err(|e| match meta.data {
        DataKind::Ascii => header_error(e),
        _ => ReadError::malformed(path, Location::Byte(data_start as u64), e.to_string()),
    })?;

    let names: Vec<String> = meta.field_defs.iter().map(|f| f.name.clone()).collect();
    let find = |n: &str| names.iter().position(|f| f == n);
    let (Some(ix), Some(iy), Some(iz)) = (find("x"), find("y"), find("z")) else {
        return Err(ReadError::malformed(
            path,
            Location::Header,
            format!("FIELDS lacks x, y or z (has {})", names.join(" ")),
        ));
    };
    let normal_ix = match (find("normal_x"), find("normal_y"), find("normal_z")) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let rgb_ix = find("rgb").or_else(|| find("rgba"));
    let label_ix = find("label");
    let segment_ix = find("segment");

    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut colours = Vec::new();
    let mut labels = Vec::new();
    let mut segments = Vec::new();
    let mut dropped = 0;
    let mut count: u64 = 0;
    for (i, record) in reader.enumerate() {
        let location = match meta.data {
            DataKind::Ascii => Location::Line(header_lines + i + 1),
            DataKind::Binary => Location::Byte(data_start as u64 + i as u64 * record_size),
            DataKind::BinaryCompressed => Location::Byte(data_start as u64),
        };
        let DynRecord(fields) = record.map_err(|e| {
            ReadError::malformed(
                path,
                location,
                format!("point {i} of {}: {e}", meta.num_points),
            )
        })?;
        count += 1;
        let get = |k: usize| fields.get(k).and_then(|f| scalar(f, 0));
        let (Some(x), Some(y), Some(z)) = (get(ix), get(iy), get(iz)) else {
            return Err(ReadError::malformed(
                path,
                location,
                format!("point {i}: empty x, y or z"),
            ));
        };
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            dropped += 1;
            continue;
        }
        positions.push([x, y, z]);
        if let Some([a, b, c]) = normal_ix {
            let n = [get(a), get(b), get(c)];
            normals.push(match n {
                [Some(a), Some(b), Some(c)] if a.is_finite() && b.is_finite() && c.is_finite() => {
                    Some([a, b, c])
                }
                _ => None,
            });
        }
        if let Some(k) = rgb_ix {
            colours.push(fields.get(k).and_then(packed_rgb).unwrap_or([0, 0, 0]));
        }
        if let Some(k) = label_ix {
            labels.push(fields.get(k).and_then(id_value));
        }
        if let Some(k) = segment_ix {
            segments.push(fields.get(k).and_then(id_value));
        }
    }
    if count != meta.num_points {
        return Err(ReadError::malformed(
            path,
            Location::End,
            format!("file ends after {count} of {} points", meta.num_points),
        ));
    }
    let vp = meta.viewpoint;
    let mut cloud =
        Cloud::new(positions, [vp.tx, vp.ty, vp.tz]).map_err(|e| ReadError::cloud(path, e))?;
    let attach = |r: Result<(), crate::cloud::CloudError>| r.map_err(|e| ReadError::cloud(path, e));
    if normal_ix.is_some() {
        attach(cloud.set_normals(normals))?;
    }
    if rgb_ix.is_some() {
        attach(cloud.set_colours(colours))?;
    }
    if label_ix.is_some() {
        attach(cloud.set_labels(labels))?;
    }
    if segment_ix.is_some() {
        attach(cloud.set_segments(segments))?;
    }
    Ok(Import {
        cloud,
        format: Format::Pcd,
        dropped,
        fields: names,
    })
}

/// Writes a cloud as PCD with positions, normals, colour, segment and label per point.
pub fn write(path: &Path, cloud: &Cloud, encoding: PcdEncoding) -> Result<(), WriteError> {
    let io_err = |source: std::io::Error| WriteError::Io {
        path: path.to_path_buf(),
        source,
    };
    // What pcd-rs could not encode, told apart from the writing's I/O errors.
    let mut encode = None;
    crate::atomic::write_with(path, |out| {
        write_to(out, cloud, encoding).map_err(|e| match e {
            pcd_rs::Error::IoError(source) => source,
            other => {
                let message = other.to_string();
                encode = Some(message.clone());
                std::io::Error::other(message)
            }
        })
    })
    .map_err(|source| match encode {
        Some(message) => WriteError::Encode {
            path: path.to_path_buf(),
            message,
        },
        None => io_err(source),
    })
}

fn write_to<W: Write + std::io::Seek>(
    out: W,
    cloud: &Cloud,
    encoding: PcdEncoding,
) -> pcd_rs::Result<()> {
    let schema = Schema::from_iter([
        ("x", ValueKind::F32, 1),
        ("y", ValueKind::F32, 1),
        ("z", ValueKind::F32, 1),
        ("normal_x", ValueKind::F32, 1),
        ("normal_y", ValueKind::F32, 1),
        ("normal_z", ValueKind::F32, 1),
        ("rgb", ValueKind::F32, 1),
        ("segment", ValueKind::I32, 1),
        ("label", ValueKind::I32, 1),
    ]);
    // PCD has one VIEWPOINT; a cloud merged from several origins keeps the first.
    let vp = cloud.origins().first().copied().unwrap_or([0.0; 3]);
    let mut writer: DynWriter<_> = WriterInit {
        width: cloud.len() as u64,
        height: 1,
        viewpoint: pcd_rs::ViewPoint {
            tx: vp[0],
            ty: vp[1],
            tz: vp[2],
            ..Default::default()
        },
        data_kind: match encoding {
            PcdEncoding::Ascii => DataKind::Ascii,
            PcdEncoding::Binary => DataKind::Binary,
            PcdEncoding::BinaryCompressed => DataKind::BinaryCompressed,
        },
        schema: Some(schema),
        version: None,
    }
    .build_from_writer(out)?;
    for (i, p) in cloud.positions().iter().enumerate() {
        let n = cloud
            .normals()
            .and_then(|n| n[i])
            .map_or([f32::NAN; 3], |n| n.map(|c| c as f32));
        let [r, g, b] = display_colour(cloud, i);
        let rgb = f32::from_bits((u32::from(r) << 16) | (u32::from(g) << 8) | u32::from(b));
        let segment = id_or_minus_one(cloud.segments().and_then(|s| s[i]));
        let label = id_or_minus_one(cloud.labels().and_then(|l| l[i]));
        writer.push(&DynRecord(vec![
            Field::F32(vec![p[0] as f32]),
            Field::F32(vec![p[1] as f32]),
            Field::F32(vec![p[2] as f32]),
            Field::F32(vec![n[0]]),
            Field::F32(vec![n[1]]),
            Field::F32(vec![n[2]]),
            Field::F32(vec![rgb]),
            Field::I32(vec![segment]),
            Field::I32(vec![label]),
        ]))?;
    }
    writer.finish()
}
