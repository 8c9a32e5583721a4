//! Writing meshes and whole datasets to disk.

use super::generate;
use serde_json::json;
use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use uop_geometry::mesh::Mesh;

/// Writes `mesh` as Wavefront OBJ: all `v` lines first (shared), then each part as
/// `o part_N` followed by its 1-based `f` lines.
///
/// Coordinates use Rust's shortest round-trip formatting, so parsing the file back yields
/// bit-identical vertices.
pub fn write_obj(mesh: &Mesh, w: &mut impl Write) -> io::Result<()> {
    writeln!(
        w,
        "# uop-labeler synth: {} vertices, {} triangles, {} parts",
        mesh.vertices.len(),
        mesh.triangles.len(),
        mesh.parts.len()
    )?;
    for v in &mesh.vertices {
        writeln!(w, "v {} {} {}", v[0], v[1], v[2])?;
    }
    for (i, r) in mesh.parts.iter().enumerate() {
        writeln!(w, "o part_{i}")?;
        for t in &mesh.triangles[r.clone()] {
            writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
        }
    }
    Ok(())
}

/// Writes objects `0..count` of the stream for `seed` into `dir` (created if missing) as
/// `NAME.obj`, plus `synth.json` listing each object's name, file, kind and params.
///
/// Names are `{index}_{kind}` with the index zero-padded to at least 6 digits (more when
/// `count` needs them), so sorting the names sorts by index. Each file is written under a
/// temporary name and renamed into place, so a concurrent reader never sees a partial file
/// and concurrent writers of the same dataset (identical bytes) cannot corrupt it.
/// Returns the `.obj` paths in index order.
pub fn write_dataset(dir: &Path, count: u64, seed: u64) -> io::Result<Vec<PathBuf>> {
    fs::create_dir_all(dir)?;
    let width = count.saturating_sub(1).to_string().len().max(6);
    let mut paths = Vec::with_capacity(count as usize);
    let mut objects = Vec::with_capacity(count as usize);
    for index in 0..count {
        let mut obj = generate(seed, index);
        obj.name = format!("{index:0width$}_{}", obj.kind.name());
        let file = format!("{}.obj", obj.name);
        let path = dir.join(&file);
        write_atomically(&path, |w| write_obj(&obj.mesh, w))?;
        objects.push(json!({
            "name": obj.name,
            "index": index,
            "file": file,
            "kind": obj.kind,
            "params": obj.params,
            "vertices": obj.mesh.vertices.len(),
            "triangles": obj.mesh.triangles.len(),
            "parts": obj.mesh.parts.len(),
        }));
        paths.push(path);
    }
    let manifest = json!({
        "generator": "uop-labeler synth",
        "format_version": 1,
        "seed": seed,
        "count": count,
        "units": "m",
        "objects": objects,
    });
    write_atomically(&dir.join("synth.json"), |w| {
        serde_json::to_writer_pretty(&mut *w, &manifest)?;
        writeln!(w)
    })?;
    Ok(paths)
}

pub(crate) fn write_atomically(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<fs::File>) -> io::Result<()>,
) -> io::Result<()> {
    // Unique per process and call, so parallel writers never share a temporary file.
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let file_name = path
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"))?;
    let tmp = path.with_file_name(format!(
        ".{file_name}.{}.{}.tmp",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut w = BufWriter::new(fs::File::create(&tmp)?);
        body(&mut w)?;
        w.into_inner().map_err(|e| e.into_error())?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}
