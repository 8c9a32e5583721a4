//! Wavefront OBJ through `tobj`. Every `o`/`g` object becomes one part.

use super::Ctx;
use uop_geometry::mesh::{Mesh, MeshError};

const FORMAT: &str = "OBJ";

pub(crate) fn parse(name: &str, bytes: &[u8]) -> Result<Mesh, MeshError> {
    let ctx = Ctx::new(name, FORMAT);
    // Geometry statements are ASCII, but comments and object names are often in a legacy 8-bit
    // encoding; tobj aborts on the first line that is not UTF-8, so decode lossily instead.
    let text = String::from_utf8_lossy(bytes);
    check_faces(&ctx, &text)?;

    let options = tobj::LoadOptions {
        triangulate: true,
        // Positions keep their own index stream: single_index would duplicate every position
        // that is used with different normals/texcoords and break the shared topology.
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    // Materials are irrelevant to geometry; refusing to open them also keeps the loader from
    // touching files the caller did not name.
    let (models, _materials) = tobj::load_obj_buf(&mut text.as_bytes(), &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| ctx.parse(e.to_string()))?;

    let mut mesh = Mesh {
        vertices: Vec::new(),
        triangles: Vec::new(),
        parts: Vec::new(),
    };
    for model in &models {
        let m = &model.mesh;
        if m.indices.is_empty() {
            continue;
        }
        let base = mesh.vertices.len();
        ctx.check_limits(
            (base + m.positions.len() / 3) as u64,
            (mesh.triangles.len() + m.indices.len() / 3) as u64,
        )?;
        // tobj's `use_f64` feature keeps the file's full precision.
        mesh.vertices
            .extend(m.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        let count = mesh.vertices.len() - base;
        let start = mesh.triangles.len();
        for t in m.indices.chunks_exact(3) {
            // tobj bounds-checks its own output, but a defensive check is free and keeps
            // a library bug from turning into a wrong mesh.
            if let Some(&bad) = t.iter().find(|&&i| i as usize >= count) {
                return Err(ctx.parse(format!(
                    "object '{}' has internal index {bad} beyond its {count} positions",
                    model.name
                )));
            }
            // base + index < MAX_VERTICES (checked above), so the sum fits in u32.
            let b = base as u32;
            mesh.triangles.push([t[0] + b, t[1] + b, t[2] + b]);
        }
        mesh.parts.push(start..mesh.triangles.len());
    }
    // tobj renumbers positions in order of first use; report a bad coordinate by its place in
    // the file instead, which is what a user can look up.
    if mesh.vertices.iter().flatten().any(|c| !c.is_finite()) {
        if let Some(err) = non_finite_in_file(name, &text) {
            return Err(err);
        }
    }
    Ok(mesh)
}

/// The first `v` statement (0-based among `v` statements) with a non-finite coordinate.
fn non_finite_in_file(name: &str, text: &str) -> Option<MeshError> {
    let mut vertex = 0;
    for line in text.lines() {
        let mut words = line.split_whitespace();
        if words.next() != Some("v") {
            continue;
        }
        let mut value = [0.0f64; 3];
        for c in &mut value {
            *c = words.next().and_then(|w| w.parse().ok()).unwrap_or(0.0);
        }
        if value.iter().any(|c| !c.is_finite()) {
            return Some(MeshError::NonFinite {
                path: name.to_string(),
                vertex,
                value,
            });
        }
        vertex += 1;
    }
    None
}

/// Checks every vertex reference of every face before tobj sees it.
///
/// tobj reports a bad position index without saying which face, and for texture/normal
/// references it multiplies the index before bounds-checking, which overflows (a panic in
/// debug builds) for relative indices pointing before the first element. One cheap pass
/// gives a precise error and leaves tobj only indices that are known to be in range.
fn check_faces(ctx: &Ctx, text: &str) -> Result<(), MeshError> {
    // Absolute indices may refer to elements declared later, so compare against the totals.
    let (mut total_v, mut total_vt, mut total_vn) = (0usize, 0usize, 0usize);
    for line in text.lines() {
        match line.split_whitespace().next() {
            Some("v") => total_v += 1,
            Some("vt") => total_vt += 1,
            Some("vn") => total_vn += 1,
            _ => {}
        }
    }

    let (mut seen_v, mut seen_vt, mut seen_vn) = (0usize, 0usize, 0usize);
    let mut face = 0usize;
    for line in text.lines() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => seen_v += 1,
            Some("vt") => seen_vt += 1,
            Some("vn") => seen_vn += 1,
            Some("f") => {
                for spec in words {
                    let mut parts = spec.split('/');
                    let kinds = [
                        ("vertex", seen_v, total_v),
                        ("texture coordinate", seen_vt, total_vt),
                        ("normal", seen_vn, total_vn),
                    ];
                    for (kind, seen, total) in kinds {
                        let Some(part) = parts.next() else { break };
                        if part.is_empty() {
                            continue; // `v//vn`: component absent.
                        }
                        let resolved = resolve(ctx, face, spec, part, seen)?;
                        // tobj ignores texcoord/normal references when the file has none.
                        if kind != "vertex" && total == 0 {
                            continue;
                        }
                        if resolved >= total as u64 {
                            return Err(if kind == "vertex" {
                                ctx.index_out_of_range(face, resolved, total)
                            } else {
                                ctx.parse(format!(
                                    "face {face} references {kind} {resolved}, but the file has {total}"
                                ))
                            });
                        }
                    }
                    if parts.next().is_some() {
                        return Err(ctx.parse(format!(
                            "face {face}: vertex reference '{spec}' has more than three components"
                        )));
                    }
                }
                face += 1;
            }
            _ => {}
        }
    }
    Ok(())
}

/// Turns one OBJ index (1-based, or negative = relative to the elements declared so far)
/// into a 0-based index.
fn resolve(ctx: &Ctx, face: usize, spec: &str, part: &str, seen: usize) -> Result<u64, MeshError> {
    let value: i64 = part.parse().map_err(|_| {
        ctx.parse(format!(
            "face {face}: cannot read vertex reference '{spec}'"
        ))
    })?;
    match value {
        0 => Err(ctx.parse(format!(
            "face {face}: index 0 in '{spec}' is invalid (OBJ indices start at 1)"
        ))),
        v if v > 0 => Ok(v as u64 - 1),
        v => {
            let back = v.unsigned_abs();
            if back > seen as u64 {
                Err(ctx.parse(format!(
                    "face {face}: relative index {v} in '{spec}' reaches before the first element"
                )))
            } else {
                Ok(seen as u64 - back)
            }
        }
    }
}
