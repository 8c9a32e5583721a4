//! STL, ASCII and binary, through `stl_io`. Each ASCII `solid` becomes one part.
//!
//! `stl_io` decides ASCII vs binary by a `solid ` prefix alone, which misreads the many binary
//! files whose free-form 80-byte header starts with "solid". The decision is made here instead,
//! by the binary size rule (84 + 50 * n bytes) first.

use super::Ctx;
use std::io::{Cursor, Read, Seek, SeekFrom};
use uop_geometry::mesh::{Mesh, MeshError};

const FORMAT: &str = "STL";
const HEADER_BYTES: usize = 80;
const PRELUDE_BYTES: usize = HEADER_BYTES + 4;
const TRIANGLE_BYTES: u64 = 50;

/// The triangle count a binary header declares, if the file size matches it exactly.
pub(crate) fn exact_binary_count(bytes: &[u8]) -> Option<u32> {
    let n = declared_count(bytes)?;
    (PRELUDE_BYTES as u64 + TRIANGLE_BYTES * u64::from(n) == bytes.len() as u64).then_some(n)
}

fn declared_count(bytes: &[u8]) -> Option<u32> {
    let raw = bytes.get(HEADER_BYTES..PRELUDE_BYTES)?;
    Some(u32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]))
}

/// ASCII unless the size says binary; a "solid" header followed by NUL bytes is a binary file
/// (truncated or padded) whose exporter put "solid" in the header.
pub(crate) fn looks_ascii(bytes: &[u8]) -> bool {
    if exact_binary_count(bytes).is_some() {
        return false;
    }
    let head = &bytes[..bytes.len().min(1024)];
    bytes.starts_with(b"solid") && !head.contains(&0)
}

pub(crate) fn parse(name: &str, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let ctx = Ctx::new(name, FORMAT);
    if looks_ascii(bytes) {
        parse_ascii(&ctx, bytes)
    } else {
        parse_binary(&ctx, bytes)
    }
}

fn parse_binary(ctx: &Ctx, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let n = declared_count(bytes).ok_or_else(|| {
        ctx.truncated(format!(
            "binary STL needs a {PRELUDE_BYTES}-byte header, file has {} bytes",
            bytes.len()
        ))
    })?;
    // Check the claim against the data before anything is read or allocated for it.
    let needed = PRELUDE_BYTES as u64 + TRIANGLE_BYTES * u64::from(n);
    if needed > bytes.len() as u64 {
        let whole = (bytes.len() - PRELUDE_BYTES) as u64 / TRIANGLE_BYTES;
        return Err(ctx.truncated(format!(
            "header declares {n} triangles ({needed} bytes), file has {} bytes ({whole} whole triangles)",
            bytes.len()
        )));
    }
    ctx.check_limits(3 * u64::from(n), u64::from(n))?;
    // Trailing bytes after the declared triangles are ignored, as most readers do.
    let mut source = BlankHeader {
        inner: Cursor::new(&bytes[..needed as usize]),
    };
    let indexed = stl_io::read_stl(&mut source).map_err(|e| ctx.parse(e.to_string()))?;
    to_mesh(ctx, &[indexed])
}

fn parse_ascii(ctx: &Ctx, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let mut solids = Vec::new();
    for chunk in split_solids(bytes) {
        // stl_io wants "solid " with a space; a bare "solid" line is common and harmless.
        let first_line_end = chunk
            .iter()
            .position(|&b| b == b'\n')
            .unwrap_or(chunk.len());
        let patched;
        let chunk = if chunk.starts_with(b"solid ") {
            chunk
        } else {
            patched = [
                b"solid \n".as_slice(),
                chunk.get(first_line_end + 1..).unwrap_or(&[]),
            ]
            .concat();
            &patched[..]
        };
        let indexed = stl_io::read_stl(&mut Cursor::new(chunk)).map_err(|e| {
            if e.kind() == std::io::ErrorKind::UnexpectedEof {
                ctx.truncated(e.to_string())
            } else {
                ctx.parse(super::condense(&e.to_string()))
            }
        })?;
        solids.push(indexed);
    }
    to_mesh(ctx, &solids)
}

/// Splits an ASCII file at each line whose first word is `solid`; files that concatenate
/// several solids are common and `stl_io` stops at the first `endsolid`.
fn split_solids(bytes: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new();
    let mut line_start = 0;
    while line_start < bytes.len() {
        let line_end = bytes[line_start..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |p| line_start + p);
        let line = bytes[line_start..line_end].trim_ascii_start();
        let is_solid =
            line.starts_with(b"solid") && line.get(5).is_none_or(|b| b.is_ascii_whitespace());
        if is_solid {
            starts.push(line_start);
        }
        line_start = line_end + 1;
    }
    let mut chunks = Vec::with_capacity(starts.len());
    for (i, &s) in starts.iter().enumerate() {
        let e = starts.get(i + 1).copied().unwrap_or(bytes.len());
        chunks.push(bytes[s..e].trim_ascii_start());
    }
    chunks
}

fn to_mesh(ctx: &Ctx, solids: &[stl_io::IndexedMesh]) -> Result<Mesh, MeshError> {
    let mut mesh = Mesh {
        vertices: Vec::new(),
        triangles: Vec::new(),
        parts: Vec::new(),
    };
    for solid in solids {
        ctx.check_limits(
            (mesh.vertices.len() + solid.vertices.len()) as u64,
            (mesh.triangles.len() + solid.faces.len()) as u64,
        )?;
        // Below MAX_VERTICES (checked above), so vertex indices fit in u32.
        let base = mesh.vertices.len() as u32;
        mesh.vertices.extend(
            solid
                .vertices
                .iter()
                .map(|v| [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]),
        );
        let start = mesh.triangles.len();
        mesh.triangles.extend(solid.faces.iter().map(|f| {
            [
                base + f.vertices[0] as u32,
                base + f.vertices[1] as u32,
                base + f.vertices[2] as u32,
            ]
        }));
        mesh.parts.push(start..mesh.triangles.len());
    }
    Ok(mesh)
}

/// Presents a binary STL with its free-form header zeroed, so `stl_io`'s "solid " probe can
/// never mistake it for ASCII. The header carries no geometry.
struct BlankHeader<'a> {
    inner: Cursor<&'a [u8]>,
}

impl Read for BlankHeader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let pos = self.inner.position();
        let n = self.inner.read(buf)?;
        if pos < HEADER_BYTES as u64 {
            let blank = (HEADER_BYTES - pos as usize).min(n);
            buf[..blank].fill(0);
        }
        Ok(n)
    }
}

impl Seek for BlankHeader<'_> {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(to)
    }
}
