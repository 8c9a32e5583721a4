//! PLY (ASCII, binary little and big endian) through `ply-rs`.
//!
//! Vertices are read from the `vertex` element's `x`/`y`/`z` (any numeric type), faces from the
//! `face` element's `vertex_indices` or `vertex_index` list (any integer type), fan-triangulated.
//! Other elements are skipped without being stored.
//!
//! `ply-rs` trusts its input in two ways this module guards against: its header grammar
//! unwraps the parse of every count (a 20-digit count panics), and it reads exactly as many
//! elements as the header claims (an element without properties and a huge count never ends).

use super::Ctx;
use ply_rs::parser::Parser;
use ply_rs::ply::{
    ElementDef, Encoding, Header, Property, PropertyAccess, PropertyType, ScalarType,
};
use uop_geometry::mesh::{Mesh, MeshError};

const FORMAT: &str = "PLY";
const FACE_LISTS: [&str; 2] = ["vertex_indices", "vertex_index"];

/// Any digit run this long may overflow the `u64` that `ply-rs` unwraps it into.
const MAX_HEADER_DIGITS: usize = 19;

pub(crate) fn parse(name: &str, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let ctx = Ctx::new(name, FORMAT);
    check_header_numbers(&ctx, bytes)?;

    let mut body: &[u8] = bytes;
    let header = Parser::<Skip>::new()
        .read_header(&mut body)
        .map_err(|e| ctx.parse(super::condense(&e.to_string())))?;
    let (vertex_def, face_def) = check_header(&ctx, &header, body.len())?;

    let mut vertices: Option<Vec<Vertex>> = None;
    let mut faces: Option<Vec<Face>> = None;
    for def in header.elements.values() {
        // Elements after the two we need are never read.
        if vertices.is_some() && (faces.is_some() || face_def.is_none()) {
            break;
        }
        if def.name == vertex_def.name && vertices.is_none() {
            vertices = Some(read_element(&ctx, &mut body, def, &header)?);
        } else if face_def.is_some_and(|f| f.name == def.name) && faces.is_none() {
            faces = Some(read_element(&ctx, &mut body, def, &header)?);
        } else {
            read_element::<Skip>(&ctx, &mut body, def, &header)?;
        }
    }

    let vertices: Vec<[f64; 3]> = vertices
        .unwrap_or_default()
        .into_iter()
        .map(|v| v.0)
        .collect();
    let mut triangles = Vec::new();
    let mut polygon = Vec::new();
    for (f, face) in faces.unwrap_or_default().iter().enumerate() {
        polygon.clear();
        if !face.indices_into(&mut polygon) {
            return Err(ctx.parse(format!("face {f}: vertex indices are not integers")));
        }
        ctx.push_polygon(&mut triangles, f, &polygon, vertices.len())?;
    }
    ctx.check_limits(vertices.len() as u64, triangles.len() as u64)?;
    Ok(Mesh::new(vertices, triangles))
}

/// Rejects header numbers `ply-rs` would panic on, before it parses the header.
fn check_header_numbers(ctx: &Ctx, bytes: &[u8]) -> Result<(), MeshError> {
    for line in bytes.split(|&b| b == b'\n') {
        let line = line.trim_ascii();
        if line == b"end_header" {
            break;
        }
        // Counts live on `element` lines, version numbers on the `format` line; comments and
        // obj_info are free text and never parsed as numbers.
        if !(line.starts_with(b"element") || line.starts_with(b"format")) {
            continue;
        }
        let too_long = line
            .split(|b| !b.is_ascii_digit())
            .any(|digits| digits.len() > MAX_HEADER_DIGITS);
        if too_long {
            return Err(ctx.parse(format!(
                "header line '{}' holds an absurdly large number",
                super::condense(&String::from_utf8_lossy(line))
            )));
        }
    }
    Ok(())
}

/// Checks the parsed header before any element is read: required properties present, counts
/// within the mesh limits, and the body at least as large as the counts imply — so a header
/// claiming 10^12 elements is refused without reading or allocating for them.
fn check_header<'h>(
    ctx: &Ctx,
    header: &'h Header,
    body_len: usize,
) -> Result<(&'h ElementDef, Option<&'h ElementDef>), MeshError> {
    let vertex = header
        .elements
        .get("vertex")
        .ok_or_else(|| ctx.parse("no 'vertex' element"))?;
    for axis in ["x", "y", "z"] {
        match vertex.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            Some(PropertyType::List(..)) => {
                return Err(ctx.parse(format!("vertex property '{axis}' is a list")))
            }
            None => return Err(ctx.parse(format!("vertex element has no '{axis}' property"))),
        }
    }
    let face = header.elements.get("face");
    if let Some(face) = face {
        let list = FACE_LISTS.iter().find_map(|n| face.properties.get(*n));
        match list.map(|p| &p.data_type) {
            Some(PropertyType::List(count, item)) if is_integer(count) && is_integer(item) => {}
            Some(_) => {
                return Err(ctx.parse("face vertex_indices must be a list of integers"));
            }
            None if face.count == 0 => {}
            None => return Err(ctx.parse("face element has no vertex_indices list")),
        }
    }
    let mut needed: u128 = 0;
    for def in header.elements.values() {
        if def.count > 0 && def.properties.is_empty() {
            return Err(ctx.parse(format!("element '{}' has no properties", def.name)));
        }
        needed += def.count as u128 * min_element_bytes(def, &header.encoding);
    }
    // The last ASCII line may lack its newline.
    let available = body_len as u128 + u128::from(matches!(header.encoding, Encoding::Ascii));
    if needed > available {
        return Err(ctx.truncated(format!(
            "header declares elements needing at least {needed} bytes, {body_len} bytes follow it"
        )));
    }
    // A face yields at least one triangle, so its count bounds the triangle count from below.
    ctx.check_limits(vertex.count as u64, face.map_or(0, |f| f.count as u64))?;
    Ok((vertex, face))
}

/// Lower bound on one element's encoded size: scalars at their width and lists empty in binary;
/// one digit plus a separator per property in ASCII.
fn min_element_bytes(def: &ElementDef, encoding: &Encoding) -> u128 {
    def.properties
        .values()
        .map(|p| match (encoding, &p.data_type) {
            (Encoding::Ascii, _) => 2,
            (_, PropertyType::Scalar(t)) | (_, PropertyType::List(t, _)) => scalar_bytes(t),
        })
        .sum()
}

fn scalar_bytes(t: &ScalarType) -> u128 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

fn is_integer(t: &ScalarType) -> bool {
    !matches!(t, ScalarType::Float | ScalarType::Double)
}

fn read_element<E: PropertyAccess>(
    ctx: &Ctx,
    body: &mut &[u8],
    def: &ElementDef,
    header: &Header,
) -> Result<Vec<E>, MeshError> {
    Parser::<E>::new()
        .read_payload_for_element(body, def, header)
        .map_err(|e| {
            // Reading `&[u8]` consumes it up to the failure, so an empty rest means the data
            // ran out, whatever message the library chose.
            let what = format!(
                "element '{}' (count {}): {}",
                def.name,
                def.count,
                super::condense(&e.to_string())
            );
            if body.is_empty() {
                ctx.truncated(what)
            } else {
                ctx.parse(what)
            }
        })
}

/// An element this loader does not use; storing nothing keeps skipped data free.
struct Skip;

impl PropertyAccess for Skip {
    fn new() -> Self {
        Skip
    }
}

struct Vertex([f64; 3]);

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex([0.0; 3])
    }

    fn set_property(&mut self, name: String, property: Property) {
        let axis = match name.as_str() {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return,
        };
        let value = match property {
            Property::Char(v) => f64::from(v),
            Property::UChar(v) => f64::from(v),
            Property::Short(v) => f64::from(v),
            Property::UShort(v) => f64::from(v),
            Property::Int(v) => f64::from(v),
            Property::UInt(v) => f64::from(v),
            Property::Float(v) => f64::from(v),
            Property::Double(v) => v,
            // Excluded by `check_header`.
            _ => return,
        };
        self.0[axis] = value;
    }
}

/// The face's index list exactly as decoded; converted while triangulating so no second copy
/// of all faces is held.
struct Face(Option<Property>);

impl Face {
    /// Appends the indices as `i64`; false when the list is not of an integer type.
    fn indices_into(&self, out: &mut Vec<i64>) -> bool {
        match &self.0 {
            Some(Property::ListChar(l)) => out.extend(l.iter().map(|&i| i64::from(i))),
            Some(Property::ListUChar(l)) => out.extend(l.iter().map(|&i| i64::from(i))),
            Some(Property::ListShort(l)) => out.extend(l.iter().map(|&i| i64::from(i))),
            Some(Property::ListUShort(l)) => out.extend(l.iter().map(|&i| i64::from(i))),
            Some(Property::ListInt(l)) => out.extend(l.iter().map(|&i| i64::from(i))),
            Some(Property::ListUInt(l)) => out.extend(l.iter().map(|&i| i64::from(i))),
            None => {}
            Some(_) => return false,
        }
        true
    }
}

impl PropertyAccess for Face {
    fn new() -> Self {
        Face(None)
    }

    fn set_property(&mut self, name: String, property: Property) {
        if FACE_LISTS.contains(&name.as_str()) {
            self.0 = Some(property);
        }
    }
}
