//! Stanford PLY through `ply-rs-bw`: ascii and binary (either endianness) in, ascii or binary
//! little endian out.
//!
//! Read from the `vertex` element: `x y z` (float or double), optional `nx ny nz`, `red green
//! blue` (uchar), `segment` and `label` (any integer type; negative means none). Other elements
//! (faces) are read past and ignored. PLY has no sensor origin; the cloud's origin is (0, 0, 0).
//!
//! Written vertex properties: `float x y z`, `float nx ny nz` (only for a cloud with normals),
//! `uchar red green blue`, `int segment`, `int label` — what MeshLab, CloudCompare (scalar
//! fields `segment`, `label`) and Open3D read. In a cloud with normals, a point without one
//! gets `0 0 0` (MeshLab and CloudCompare mishandle NaN normals); ids are `-1` for none.

use std::io::{BufReader, Cursor, Write};
use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    Addable, DefaultElement, ElementDef, Encoding, Header, PropertyAccess, PropertyAccessResult,
    PropertyDef, PropertyType, ScalarType,
};
use ply_rs_bw::writer::Writer;

use super::{Format, Import, Location, ReadError, WriteError, display_colour, id_or_minus_one};
use crate::cloud::Cloud;

/// How a PLY payload is encoded on export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum PlyEncoding {
    /// Text, one vertex per line.
    Ascii,
    /// Packed little-endian records (what most tools write).
    BinaryLittleEndian,
}

/// One vertex as read or written: every field a tool may give, with what was present.
#[derive(Debug, Default, Clone, Copy)]
struct Vertex {
    pos: [f64; 3],
    normal: [f64; 3],
    rgb: [u8; 3],
    segment: i64,
    label: i64,
}

impl Vertex {
    fn set(&mut self, name: &str, value: f64) -> PropertyAccessResult {
        match name {
            "x" => self.pos[0] = value,
            "y" => self.pos[1] = value,
            "z" => self.pos[2] = value,
            "nx" => self.normal[0] = value,
            "ny" => self.normal[1] = value,
            "nz" => self.normal[2] = value,
            "segment" => self.segment = value as i64,
            "label" => self.label = value as i64,
            _ => return PropertyAccessResult::Ignored,
        }
        PropertyAccessResult::Set
    }

    fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "x" => self.pos[0],
            "y" => self.pos[1],
            "z" => self.pos[2],
            "nx" => self.normal[0],
            "ny" => self.normal[1],
            "nz" => self.normal[2],
            _ => return None,
        })
    }

    fn get_id(&self, name: &str) -> Option<i32> {
        match name {
            "segment" => i32::try_from(self.segment).ok(),
            "label" => i32::try_from(self.label).ok(),
            _ => None,
        }
    }

    fn colour(&self, name: &str) -> Option<usize> {
        ["red", "green", "blue"].iter().position(|&c| c == name)
    }
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex {
            segment: -1,
            label: -1,
            ..Vertex::default()
        }
    }
    fn set_char(&mut self, name: &str, value: i8) -> PropertyAccessResult {
        self.set(name, f64::from(value))
    }
    fn set_uchar(&mut self, name: &str, value: u8) -> PropertyAccessResult {
        match self.colour(name) {
            Some(k) => {
                self.rgb[k] = value;
                PropertyAccessResult::Set
            }
            None => self.set(name, f64::from(value)),
        }
    }
    fn set_short(&mut self, name: &str, value: i16) -> PropertyAccessResult {
        self.set(name, f64::from(value))
    }
    fn set_ushort(&mut self, name: &str, value: u16) -> PropertyAccessResult {
        self.set(name, f64::from(value))
    }
    fn set_int(&mut self, name: &str, value: i32) -> PropertyAccessResult {
        self.set(name, f64::from(value))
    }
    fn set_uint(&mut self, name: &str, value: u32) -> PropertyAccessResult {
        self.set(name, f64::from(value))
    }
    fn set_float(&mut self, name: &str, value: f32) -> PropertyAccessResult {
        self.set(name, f64::from(value))
    }
    fn set_double(&mut self, name: &str, value: f64) -> PropertyAccessResult {
        self.set(name, value)
    }
    fn get_uchar(&self, name: &str) -> Option<u8> {
        self.colour(name).map(|k| self.rgb[k])
    }
    fn get_int(&self, name: &str) -> Option<i32> {
        self.get_id(name)
    }
    fn get_float(&self, name: &str) -> Option<f32> {
        self.get(name).map(|v| v as f32)
    }
    fn get_double(&self, name: &str) -> Option<f64> {
        self.get(name)
    }
}

/// The byte offset where the payload starts (just after `end_header\n`).
fn payload_offset(bytes: &[u8]) -> Option<usize> {
    let marker = b"end_header";
    let at = bytes.windows(marker.len()).position(|w| w == marker)?;
    let nl = bytes[at..].iter().position(|&b| b == b'\n')?;
    Some(at + nl + 1)
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// The fewest bytes one binary record of `def` takes: its scalars, and the length word of
/// each list (a list may be empty).
fn min_record_size(def: &ElementDef) -> u64 {
    def.properties
        .values()
        .map(|p| match &p.data_type {
            PropertyType::Scalar(t) | PropertyType::List(t, _) => scalar_size(t),
        })
        .sum()
}

/// Checks the record counts of a binary header against the bytes after it, up to and including
/// the `vertex` element (the only elements read), before any record is read: a damaged count
/// must be a clear error, not a loop over billions of records or an allocation for them. An
/// element without properties takes no bytes at all, so any count of it would be read "for
/// free" forever; it is refused.
fn check_binary_sizes(
    path: &Path,
    header: &Header,
    payload_start: u64,
    file_len: u64,
) -> Result<(), ReadError> {
    let available = file_len.saturating_sub(payload_start);
    let mut needed: u64 = 0;
    for (name, def) in &header.elements {
        let size = min_record_size(def);
        let count = def.count as u64;
        if size == 0 && count > 0 {
            return Err(ReadError::malformed(
                path,
                Location::Header,
                format!("element `{name}` declares {count} records but has no properties"),
            ));
        }
        needed = count
            .checked_mul(size)
            .and_then(|n| n.checked_add(needed))
            .filter(|&n| n <= available)
            .ok_or_else(|| {
                ReadError::malformed(
                    path,
                    Location::Byte(file_len),
                    format!(
                        "truncated binary payload: the header declares {count} `{name}` records \
                         of at least {size} bytes, the file holds {available} bytes after the \
                         header"
                    ),
                )
            })?;
        if name == "vertex" {
            break;
        }
    }
    Ok(())
}

/// Reads a PLY file.
pub fn read(path: &Path) -> Result<Import, ReadError> {
    let bytes = super::read_bytes(path)?;
    parse(path, &bytes)
}

/// Parses PLY bytes; `path` only names the source in errors.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Import, ReadError> {
    let mut reader = Reader::new(BufReader::new(Cursor::new(bytes)));
    let parser = Parser::<Vertex>::new();
    let header = parser.read_header(&mut reader).map_err(|e| {
        let location = e.line().map_or(Location::Header, Location::Line);
        ReadError::malformed(path, location, e.to_string())
    })?;
    let header_lines = reader.line();
    let Some(vertex_def) = header.elements.get("vertex") else {
        return Err(ReadError::malformed(
            path,
            Location::Header,
            "no `vertex` element",
        ));
    };
    let names: Vec<String> = vertex_def.properties.keys().cloned().collect();
    for axis in ["x", "y", "z"] {
        if !names.iter().any(|n| n == axis) {
            return Err(ReadError::malformed(
                path,
                Location::Header,
                format!("vertex element lacks `{axis}` (has {})", names.join(" ")),
            ));
        }
    }
    // Binary errors come back as a record count; turn it into a byte offset when every vertex
    // has the same size (no list properties), which is the case for point clouds.
    let record_size: Option<u64> = vertex_def
        .properties
        .values()
        .map(|p| match &p.data_type {
            PropertyType::Scalar(t) => Some(scalar_size(t)),
            PropertyType::List(..) => None,
        })
        .sum();
    let payload_start = payload_offset(bytes).unwrap_or(bytes.len()) as u64;
    let locate = |e: &ply_rs_bw::parser::ParseError| -> Location {
        match (header.encoding, e.line(), record_size) {
            (Encoding::Ascii, Some(line), _) => Location::Line(line),
            (_, Some(line), Some(size)) => {
                let record = line.saturating_sub(header_lines + 1) as u64;
                Location::Byte(payload_start + record * size)
            }
            _ => Location::End,
        }
    };

    if header.encoding != Encoding::Ascii {
        check_binary_sizes(path, &header, payload_start, bytes.len() as u64)?;
    }

    let mut vertices = None;
    for (name, def) in &header.elements {
        if name == "vertex" {
            let v = parser
                .read_payload_for_element(&mut reader, def, &header)
                .map_err(|e| ReadError::malformed(path, locate(&e), e.to_string()))?;
            vertices = Some(v);
            break;
        }
        Parser::<DefaultElement>::new()
            .read_payload_for_element(&mut reader, def, &header)
            .map_err(|e| {
                ReadError::malformed(path, Location::End, format!("element `{name}`: {e}"))
            })?;
    }
    let vertices = vertices.unwrap_or_default();
    if vertices.len() != vertex_def.count {
        return Err(ReadError::malformed(
            path,
            Location::End,
            format!(
                "file ends after {} of {} vertices",
                vertices.len(),
                vertex_def.count
            ),
        ));
    }
    let has = |n: &str| names.iter().any(|f| f == n);
    let has_normals = has("nx") && has("ny") && has("nz");
    let has_rgb = has("red") && has("green") && has("blue");
    let mut dropped = 0;
    let kept: Vec<&Vertex> = vertices
        .iter()
        .filter(|v| {
            let ok = v.pos.iter().all(|c| c.is_finite());
            dropped += usize::from(!ok);
            ok
        })
        .collect();
    let to_id = |v: i64| u32::try_from(v).ok();
    let mut cloud = Cloud::new(kept.iter().map(|v| v.pos).collect(), [0.0; 3])
        .map_err(|e| ReadError::cloud(path, e))?;
    let attach = |r: Result<(), crate::cloud::CloudError>| r.map_err(|e| ReadError::cloud(path, e));
    if has_normals {
        attach(
            cloud.set_normals(
                kept.iter()
                    .map(|v| {
                        let n = v.normal;
                        let len2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
                        // Exporters write 0 0 0 (or NaN) for "no normal".
                        (len2.is_finite() && len2 > 0.0).then_some(n)
                    })
                    .collect(),
            ),
        )?;
    }
    if has_rgb {
        attach(cloud.set_colours(kept.iter().map(|v| v.rgb).collect()))?;
    }
    if has("segment") {
        attach(cloud.set_segments(kept.iter().map(|v| to_id(v.segment)).collect()))?;
    }
    if has("label") {
        attach(cloud.set_labels(kept.iter().map(|v| to_id(v.label)).collect()))?;
    }
    Ok(Import {
        cloud,
        format: Format::Ply,
        dropped,
        fields: names,
    })
}

/// The vertex element written: `nx ny nz` only `with_normals` (a cloud without any would
/// otherwise get zero vectors a viewer takes for normals).
fn vertex_element(count: usize, with_normals: bool) -> ElementDef {
    let mut def = ElementDef::new("vertex".to_string());
    let mut add = |name: &str, t: ScalarType| {
        def.properties
            .add(PropertyDef::new(name.to_string(), PropertyType::Scalar(t)));
    };
    for n in ["x", "y", "z"] {
        add(n, ScalarType::Float);
    }
    if with_normals {
        for n in ["nx", "ny", "nz"] {
            add(n, ScalarType::Float);
        }
    }
    for n in ["red", "green", "blue"] {
        add(n, ScalarType::UChar);
    }
    add("segment", ScalarType::Int);
    add("label", ScalarType::Int);
    def.count = count;
    def
}

/// Writes a cloud as PLY with positions, normals (when the cloud has them; `0 0 0` for a point
/// without one), colour, segment and label per vertex.
pub fn write(path: &Path, cloud: &Cloud, encoding: PlyEncoding) -> Result<(), WriteError> {
    let io_err = |source: std::io::Error| WriteError::Io {
        path: path.to_path_buf(),
        source,
    };
    crate::atomic::write_with(path, |out| write_to(out, cloud, encoding)).map_err(io_err)
}

/// Writes a cloud as PLY to any writer.
pub fn write_to<W: Write>(
    out: &mut W,
    cloud: &Cloud,
    encoding: PlyEncoding,
) -> std::io::Result<()> {
    let mut header = Header::new();
    header.encoding = match encoding {
        PlyEncoding::Ascii => Encoding::Ascii,
        PlyEncoding::BinaryLittleEndian => Encoding::BinaryLittleEndian,
    };
    header
        .comments
        .push("tiltscan-learn: segment and label are -1 for none".to_string());
    let def = vertex_element(cloud.len(), cloud.normals().is_some());
    header.elements.add(def.clone());
    let writer = Writer::<Vertex>::new();
    writer.write_header(out, &header)?;
    for (i, &pos) in cloud.positions().iter().enumerate() {
        let v = Vertex {
            pos,
            normal: cloud.normals().and_then(|n| n[i]).unwrap_or([0.0; 3]),
            rgb: display_colour(cloud, i),
            segment: i64::from(id_or_minus_one(cloud.segments().and_then(|s| s[i]))),
            label: i64::from(id_or_minus_one(cloud.labels().and_then(|l| l[i]))),
        };
        match encoding {
            PlyEncoding::Ascii => writer.write_ascii_element(out, &v, &def)?,
            PlyEncoding::BinaryLittleEndian => writer.write_little_endian_element(out, &v, &def)?,
        };
    }
    Ok(())
}
