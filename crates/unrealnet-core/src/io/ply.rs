//! PLY files (`.ply`), via the `ply-rs-bw` crate.
//!
//! Reads the `vertex` element of ascii, binary_little_endian and
//! binary_big_endian files: `x`, `y`, `z` (any scalar type; float or double in
//! practice) in metres in the file's frame, and an intensity from a property
//! named `intensity` or, failing that, `scalar_intensity` (CloudCompare's
//! name), matched case-insensitively. Other properties and elements (faces,
//! ...) are skipped; elements after `vertex` are not read.

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::open;
use ply_rs_bw::parser::{ParseError, Parser, Reader};
use ply_rs_bw::ply::{Property, PropertyAccess, PropertyAccessResult, PropertyType};
use std::path::Path;

/// The intensity property names looked for, in order of preference.
pub const INTENSITY_NAMES: [&str; 2] = ["intensity", "scalar_intensity"];

/// One vertex as the parser fills it.
#[derive(Debug, Default)]
struct Vertex {
    xyz: [f32; 3],
    /// Indexed like [`INTENSITY_NAMES`].
    intensity: [f32; 2],
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Self::default()
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let slot = match name {
            "x" => &mut self.xyz[0],
            "y" => &mut self.xyz[1],
            "z" => &mut self.xyz[2],
            _ => match INTENSITY_NAMES
                .iter()
                .position(|n| n.eq_ignore_ascii_case(name))
            {
                Some(k) => &mut self.intensity[k],
                None => return PropertyAccessResult::Ignored,
            },
        };
        match property.to_f32_lossy() {
            Some(v) => {
                *slot = v;
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// Where a parser error happened: its line when it knows one.
fn place(e: &ParseError, otherwise: &str) -> String {
    e.line()
        .map_or_else(|| otherwise.to_string(), |l| format!("line {l}"))
}

/// The parser's message on one line, without its own `Line N:` prefix.
fn detail(e: &ParseError) -> String {
    let text = e.to_string();
    let text = match e.line() {
        Some(l) => text
            .strip_prefix(&format!("Line {l}: "))
            .unwrap_or(&text)
            .to_string(),
        None => text,
    };
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Reads the vertices of a PLY file: positions in metres in the file's frame,
/// intensity when a vertex property is named `intensity` or `scalar_intensity`.
pub fn read(path: &Path) -> Result<PointCloud> {
    let mut reader = Reader::new(open(path)?);
    let parser = Parser::<Vertex>::new();
    let header = parser.read_header(&mut reader).map_err(|e| {
        Error::format(
            path,
            place(&e, "header"),
            format!("a PLY header ({})", detail(&e)),
        )
    })?;
    let Some(vertex) = header.elements.get("vertex") else {
        return Err(Error::format(
            path,
            "header",
            "an `element vertex` declaration",
        ));
    };
    for axis in ["x", "y", "z"] {
        match vertex.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            _ => {
                return Err(Error::format(
                    path,
                    "header, element vertex",
                    format!("a scalar property `{axis}` (float or double)"),
                ));
            }
        }
    }
    let has = |name: &str| {
        vertex.properties.iter().any(|(k, p)| {
            k.eq_ignore_ascii_case(name) && matches!(p.data_type, PropertyType::Scalar(_))
        })
    };
    let which = INTENSITY_NAMES.iter().position(|n| has(n));
    for (name, element) in &header.elements {
        let items = parser
            .read_payload_for_element(&mut reader, element, &header)
            .map_err(|e| {
                Error::format(
                    path,
                    place(&e, &format!("element `{name}`")),
                    format!(
                        "{} `{name}` elements as the header declares ({})",
                        element.count,
                        detail(&e)
                    ),
                )
            })?;
        if name == "vertex" {
            return Ok(PointCloud {
                xyz: items.iter().map(|v| v.xyz).collect(),
                intensity: which.map(|k| items.iter().map(|v| v.intensity[k]).collect()),
            });
        }
    }
    Err(Error::format(
        path,
        "header",
        "an `element vertex` declaration",
    ))
}
