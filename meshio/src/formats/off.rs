//! Object File Format (Geomview OFF), parsed by hand: the format is a dozen lines of grammar
//! and no well-kept crate exists for it.
//!
//! Accepted: an `OFF` header, optionally prefixed by `ST`/`C`/`N` (texture coordinates, colours
//! and normals follow the coordinates on each vertex line and are ignored), `#` comments, the
//! counts either on the header line or on the next one, one vertex per line and one
//! `n i0 i1 ...` polygon per line (trailing face colours ignored). Polygons are
//! fan-triangulated.

use super::Ctx;
use uop_geometry::mesh::{Mesh, MeshError};

const FORMAT: &str = "OFF";

/// Whether `word` is an OFF header keyword this parser understands (`OFF`, `COFF`, `NOFF`,
/// `CNOFF`, `STOFF`, ...). `4OFF`/`nOFF` (other dimensions) are not.
pub(crate) fn is_header_keyword(word: &str) -> bool {
    match word.strip_suffix("OFF") {
        Some(prefix) => {
            let prefix = prefix.strip_prefix("ST").unwrap_or(prefix);
            prefix.chars().all(|c| c == 'C' || c == 'N') && prefix.len() <= 2
        }
        None => false,
    }
}

pub(crate) fn parse(name: &str, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let ctx = Ctx::new(name, FORMAT);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        ctx.parse(format!(
            "not a text file ({e}); binary OFF is not supported"
        ))
    })?;
    // Non-empty lines with comments removed, numbered for error messages.
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());

    let (line_no, header) = lines
        .next()
        .ok_or_else(|| ctx.truncated("file holds no OFF header"))?;
    let mut words = header.split_whitespace();
    let keyword = words.next().unwrap_or("");
    if !is_header_keyword(keyword) {
        return Err(ctx.parse(format!(
            "line {line_no}: expected an OFF header, found '{}'",
            super::condense(keyword)
        )));
    }
    let mut counts: Vec<&str> = words.collect();
    if counts.first() == Some(&"BINARY") {
        return Err(ctx.parse("binary OFF is not supported"));
    }
    if counts.is_empty() {
        let (_, l) = lines
            .next()
            .ok_or_else(|| ctx.truncated("file ends before the vertex and face counts"))?;
        counts = l.split_whitespace().collect();
    }
    let count = |i: usize, what: &str| -> Result<u64, MeshError> {
        let word = counts
            .get(i)
            .ok_or_else(|| ctx.parse(format!("missing {what} count after the header")))?;
        word.parse::<u64>().map_err(|_| {
            ctx.parse(format!(
                "{what} count '{}' is not a number",
                super::condense(word)
            ))
        })
    };
    let nv = count(0, "vertex")?;
    let nf = count(1, "face")?;
    // Each face yields at least one triangle.
    ctx.check_limits(nv, nf)?;
    let nv = nv as usize;
    let nf = nf as usize;

    // The counts are untrusted: reserve no more than the bytes could possibly hold
    // ("0 0 0\n" is the shortest vertex line).
    let mut vertices = Vec::with_capacity(nv.min(bytes.len() / 6));
    for i in 0..nv {
        let (line_no, l) = lines.next().ok_or_else(|| {
            ctx.truncated(format!(
                "header declares {nv} vertices, file ends after {i}"
            ))
        })?;
        let mut v = [0.0f64; 3];
        let mut words = l.split_whitespace();
        for c in &mut v {
            let w = words.next().ok_or_else(|| {
                ctx.parse(format!(
                    "line {line_no}: vertex {i} has fewer than 3 coordinates"
                ))
            })?;
            *c = w.parse().map_err(|_| {
                ctx.parse(format!(
                    "line {line_no}: vertex {i}: '{}' is not a number",
                    super::condense(w)
                ))
            })?;
        }
        vertices.push(v);
    }

    let mut triangles = Vec::with_capacity(nf.min(bytes.len() / 8));
    let mut polygon: Vec<i64> = Vec::new();
    for f in 0..nf {
        let (line_no, l) = lines.next().ok_or_else(|| {
            ctx.truncated(format!("header declares {nf} faces, file ends after {f}"))
        })?;
        let mut words = l.split_whitespace();
        let n: usize = words
            .next()
            .and_then(|w| w.parse().ok())
            .ok_or_else(|| ctx.parse(format!("line {line_no}: face {f} has no vertex count")))?;
        polygon.clear();
        for w in words.by_ref().take(n) {
            polygon.push(w.parse().map_err(|_| {
                ctx.parse(format!(
                    "line {line_no}: face {f}: '{}' is not a vertex index",
                    super::condense(w)
                ))
            })?);
        }
        if polygon.len() < n {
            return Err(ctx.parse(format!(
                "line {line_no}: face {f} declares {n} vertices but lists {}",
                polygon.len()
            )));
        }
        ctx.push_polygon(&mut triangles, f, &polygon, nv)?;
        ctx.check_limits(nv as u64, triangles.len() as u64)?;
    }
    Ok(Mesh::new(vertices, triangles))
}
