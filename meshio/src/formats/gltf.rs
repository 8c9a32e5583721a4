//! glTF 2.0 (`.gltf` JSON and `.glb` binary) through the `gltf` crate.
//!
//! Geometry is taken from the default scene (else the first scene, else every root node),
//! with node transforms applied so it is in scene coordinates; every triangle primitive of
//! every mesh instance becomes one part. Buffers may be the GLB binary chunk, `data:` URIs or,
//! when loading from a file path, files relative to the `.gltf`.
//!
//! The crate trusts what it reads in places (an accessor index out of range panics inside its
//! validator, a GLB length field below 12 underflows, accessor readers assume the declared
//! types, strides and ranges), so everything it relies on is checked here first.

use super::Ctx;
use crate::load::MAX_FILE_BYTES;
use ::gltf::accessor::{DataType, Dimensions};
use ::gltf::buffer::Source;
use ::gltf::mesh::Mode;
use ::gltf::{json, Accessor, Document, Node, Semantic};
use std::borrow::Cow;
use std::path::Path;
use uop_geometry::mesh::{Mesh, MeshError};

const FORMAT: &str = "glTF";
const GLB_HEADER_BYTES: usize = 12;
const GLB_CHUNK_HEADER_BYTES: usize = 8;

type Matrix = [[f64; 4]; 4];
const IDENTITY: Matrix = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// Whether `bytes` look like glTF JSON (for sniffing files without a telling extension).
pub(crate) fn looks_like_json(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(4096)];
    head.trim_ascii_start().starts_with(b"{") && head.windows(7).any(|w| w == b"\"asset\"")
}

/// `base_dir` is the directory of the `.gltf` file when loading from a path; `None` when
/// loading from bytes, where external buffers cannot be resolved.
pub(crate) fn parse(name: &str, bytes: &[u8], base_dir: Option<&Path>) -> Result<Mesh, MeshError> {
    let ctx = Ctx::new(name, FORMAT);
    let (json_bytes, blob) = split_container(&ctx, bytes)?;
    let mut root = json::Root::from_slice(&json_bytes)
        .map_err(|e| ctx.parse(format!("invalid glTF JSON: {e}")))?;
    prepare_for_validation(&ctx, &mut root)?;
    let document =
        Document::from_json(root).map_err(|e| ctx.parse(super::condense(&e.to_string())))?;
    let buffers = load_buffers(&ctx, &document, blob, base_dir)?;

    let mut builder = Builder {
        ctx,
        buffers: &buffers,
        mesh: Mesh {
            vertices: Vec::new(),
            triangles: Vec::new(),
            parts: Vec::new(),
        },
    };
    if document.nodes().len() == 0 {
        // Meshes without any node: nothing places them, so take them as they are.
        for mesh in document.meshes() {
            builder.add_mesh(&mesh, &IDENTITY)?;
        }
    } else {
        for (node, world) in instances(&ctx, &document)? {
            if let Some(mesh) = node.mesh() {
                builder.add_mesh(&mesh, &world)?;
            }
        }
    }
    Ok(builder.mesh)
}

/// A document's JSON text and its GLB binary chunk, if any.
type Container<'a> = (Cow<'a, [u8]>, Option<Cow<'a, [u8]>>);

/// Separates a GLB into its JSON and binary chunks; plain JSON passes through.
fn split_container<'a>(ctx: &Ctx, bytes: &'a [u8]) -> Result<Container<'a>, MeshError> {
    if !bytes.starts_with(b"glTF") {
        return Ok((Cow::Borrowed(bytes), None));
    }
    let field = |at: usize| {
        bytes
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let (Some(version), Some(length)) = (field(4), field(8)) else {
        return Err(ctx.truncated(format!(
            "GLB header needs {GLB_HEADER_BYTES} bytes, file has {}",
            bytes.len()
        )));
    };
    if version != 2 {
        return Err(ctx.parse(format!("GLB version {version} is not supported (only 2)")));
    }
    let length = length as usize;
    if length < GLB_HEADER_BYTES + GLB_CHUNK_HEADER_BYTES {
        return Err(ctx.parse(format!("GLB length field {length} is too small")));
    }
    if length > bytes.len() {
        return Err(ctx.truncated(format!(
            "GLB header declares {length} bytes, file has {}",
            bytes.len()
        )));
    }
    let glb = ::gltf::binary::Glb::from_slice(&bytes[..length]).map_err(|e| match e {
        ::gltf::Error::Binary(::gltf::binary::Error::ChunkLength { .. }) => {
            ctx.truncated(e.to_string())
        }
        _ => ctx.parse(e.to_string()),
    })?;
    Ok((glb.json, glb.bin))
}

/// Makes the JSON safe and reasonable to hand to the crate's validator.
fn prepare_for_validation(ctx: &Ctx, root: &mut json::Root) -> Result<(), MeshError> {
    let accessors = root.accessors.len();
    let mut positions = Vec::new();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let key = json::validation::Checked::Valid(Semantic::Positions);
            if let Some(index) = primitive.attributes.get(&key) {
                // The validator indexes the accessor list with this before checking it.
                if index.value() >= accessors {
                    return Err(ctx.parse(format!(
                        "mesh {m} primitive {p}: POSITION accessor {} does not exist ({accessors} accessors)",
                        index.value()
                    )));
                }
                positions.push(index.value());
            }
        }
    }
    // The spec requires POSITION min/max, but they only serve viewers (bounds are computed
    // here from the data), and several exporters omit them: fill in placeholders rather than
    // rejecting such files.
    for i in positions {
        let accessor = &mut root.accessors[i];
        for bound in [&mut accessor.min, &mut accessor.max] {
            bound.get_or_insert_with(|| serde_json::json!([0.0, 0.0, 0.0]));
        }
    }
    Ok(())
}

fn load_buffers<'a>(
    ctx: &Ctx,
    document: &Document,
    mut blob: Option<Cow<'a, [u8]>>,
    base_dir: Option<&Path>,
) -> Result<Vec<Cow<'a, [u8]>>, MeshError> {
    let mut buffers = Vec::with_capacity(document.buffers().len());
    for buffer in document.buffers() {
        let i = buffer.index();
        let data: Cow<[u8]> = match buffer.source() {
            Source::Bin => blob.take().ok_or_else(|| {
                ctx.parse(format!(
                    "buffer {i} refers to a GLB binary chunk the file lacks"
                ))
            })?,
            Source::Uri(uri) if uri.starts_with("data:") => {
                ::gltf::buffer::Data::from_source(Source::Uri(uri), None)
                    .map(|d| Cow::Owned(d.0))
                    .map_err(|e| ctx.parse(format!("buffer {i}: bad data URI: {e}")))?
            }
            Source::Uri(uri) => Cow::Owned(read_external(ctx, i, uri, base_dir)?),
        };
        if data.len() < buffer.length() {
            return Err(ctx.truncated(format!(
                "buffer {i} declares {} bytes, only {} are present",
                buffer.length(),
                data.len()
            )));
        }
        buffers.push(data);
    }
    Ok(buffers)
}

/// Reads a buffer stored in a file next to the `.gltf`. Only relative references are
/// followed (no URI schemes, no absolute paths): a mesh file should not make the loader
/// read arbitrary places.
fn read_external(
    ctx: &Ctx,
    i: usize,
    uri: &str,
    base_dir: Option<&Path>,
) -> Result<Vec<u8>, MeshError> {
    let Some(base_dir) = base_dir else {
        return Err(ctx.parse(format!(
            "buffer {i} refers to external file '{uri}', which cannot be resolved when loading \
             from bytes; load the .gltf from its file path, or use .glb / embedded data: URIs"
        )));
    };
    let relative = percent_decode(uri)
        .ok_or_else(|| ctx.parse(format!("buffer {i}: URI '{uri}' is not valid UTF-8")))?;
    if relative.contains(':') || Path::new(&relative).is_absolute() {
        return Err(ctx.parse(format!(
            "buffer {i}: URI '{uri}' is not a relative file reference (unsupported)"
        )));
    }
    let path = base_dir.join(&relative);
    let io_error = |source| MeshError::Io {
        path: format!("{}: buffer {i} '{}'", ctx.name, path.display()),
        source,
    };
    let size = std::fs::metadata(&path).map_err(io_error)?.len();
    if size > MAX_FILE_BYTES {
        return Err(ctx.too_large(format!(
            "buffer {i} file '{}' has {size} bytes (limit {MAX_FILE_BYTES})",
            path.display()
        )));
    }
    std::fs::read(&path).map_err(io_error)
}

/// Decodes `%XX` escapes (URIs encode spaces and non-ASCII names); `None` if the result is
/// not UTF-8. Malformed escapes are kept literally, as browsers do.
fn percent_decode(uri: &str) -> Option<String> {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes
            .get(i + 1..i + 3)
            .and_then(|h| std::str::from_utf8(h).ok())
            .and_then(|h| u8::from_str_radix(h, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(b)) => {
                out.push(b);
                i += 3;
            }
            (b, _) => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8(out).ok()
}

/// Every node of the chosen scene with its world transform.
fn instances<'d>(ctx: &Ctx, document: &'d Document) -> Result<Vec<(Node<'d>, Matrix)>, MeshError> {
    let roots: Vec<Node> = match document
        .default_scene()
        .or_else(|| document.scenes().next())
    {
        Some(scene) => scene.nodes().collect(),
        None => {
            let mut is_child = vec![false; document.nodes().len()];
            for node in document.nodes() {
                for child in node.children() {
                    is_child[child.index()] = true;
                }
            }
            document.nodes().filter(|n| !is_child[n.index()]).collect()
        }
    };
    // The node hierarchy must be a forest; a node reached twice (a cycle or shared child)
    // would otherwise loop forever or duplicate geometry.
    let mut visited = vec![false; document.nodes().len()];
    let mut stack: Vec<(Node, Matrix)> = roots.into_iter().map(|n| (n, IDENTITY)).collect();
    let mut out = Vec::new();
    while let Some((node, parent)) = stack.pop() {
        if std::mem::replace(&mut visited[node.index()], true) {
            return Err(ctx.parse(format!(
                "node {} is reached twice; the node hierarchy must be a tree",
                node.index()
            )));
        }
        let local = node.transform().matrix().map(|col| col.map(f64::from));
        let world = mul(&parent, &local);
        stack.extend(node.children().map(|c| (c, world)));
        out.push((node, world));
    }
    Ok(out)
}

/// Column-major product `a * b`, as glTF stores matrices.
fn mul(a: &Matrix, b: &Matrix) -> Matrix {
    let mut m = [[0.0; 4]; 4];
    for (c, col) in m.iter_mut().enumerate() {
        for (r, v) in col.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[k][r] * b[c][k]).sum();
        }
    }
    m
}

fn apply(m: &Matrix, p: [f32; 3]) -> [f64; 3] {
    let p = p.map(f64::from);
    let mut out = [0.0; 3];
    for (r, v) in out.iter_mut().enumerate() {
        *v = m[0][r] * p[0] + m[1][r] * p[1] + m[2][r] * p[2] + m[3][r];
    }
    out
}

/// Determinant of the linear part; negative means the transform mirrors.
fn det3(m: &Matrix) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[2][1] * m[1][2])
        - m[1][0] * (m[0][1] * m[2][2] - m[2][1] * m[0][2])
        + m[2][0] * (m[0][1] * m[1][2] - m[1][1] * m[0][2])
}

struct Builder<'c, 'b> {
    ctx: Ctx<'c>,
    buffers: &'b [Cow<'b, [u8]>],
    mesh: Mesh,
}

impl Builder<'_, '_> {
    fn add_mesh(&mut self, mesh: &::gltf::Mesh, world: &Matrix) -> Result<(), MeshError> {
        // A mirroring transform turns the winding inside out; flip it back so outward
        // normals stay outward.
        let mirrored = det3(world) < 0.0;
        for primitive in mesh.primitives() {
            let mode = primitive.mode();
            if !matches!(
                mode,
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
            ) {
                continue; // Points and lines carry no surface.
            }
            let what = format!("mesh {} primitive {}", mesh.index(), primitive.index());
            let position = primitive
                .get(&Semantic::Positions)
                .ok_or_else(|| self.ctx.parse(format!("{what} has no POSITION")))?;
            let count =
                self.check_accessor(&what, &position, &[DataType::F32], Dimensions::Vec3)?;
            if count == 0 {
                continue;
            }
            let base = self.mesh.vertices.len();
            self.ctx
                .check_limits((base + count) as u64, self.mesh.triangles.len() as u64)?;

            let buffers = self.buffers;
            let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| &d[..]));
            let positions = reader
                .read_positions()
                .ok_or_else(|| self.ctx.parse(format!("{what}: POSITION data unreadable")))?;
            self.mesh
                .vertices
                .extend(positions.map(|p| apply(world, p)));
            if self.mesh.vertices.len() != base + count {
                return Err(self
                    .ctx
                    .parse(format!("{what}: POSITION data shorter than declared")));
            }

            let indices: Vec<u32> = match primitive.indices() {
                Some(accessor) => {
                    let n = self.check_accessor(
                        &what,
                        &accessor,
                        &[DataType::U8, DataType::U16, DataType::U32],
                        Dimensions::Scalar,
                    )?;
                    // Every index yields at most one triangle (strips and fans).
                    self.ctx.check_limits(
                        (base + count) as u64,
                        (self.mesh.triangles.len() + n) as u64,
                    )?;
                    if n == 0 {
                        Vec::new()
                    } else {
                        reader
                            .read_indices()
                            .ok_or_else(|| self.ctx.parse(format!("{what}: indices unreadable")))?
                            .into_u32()
                            .collect()
                    }
                }
                None => {
                    self.ctx.check_limits(
                        (base + count) as u64,
                        (self.mesh.triangles.len() + count) as u64,
                    )?;
                    // count <= MAX_VERTICES, so it fits in u32.
                    (0..count as u32).collect()
                }
            };
            if let Some((k, &bad)) = indices
                .iter()
                .enumerate()
                .find(|(_, &i)| i as usize >= count)
            {
                let face = if mode == Mode::Triangles {
                    k / 3
                } else {
                    k.saturating_sub(2)
                };
                return Err(self.ctx.index_out_of_range(face, u64::from(bad), count));
            }

            let start = self.mesh.triangles.len();
            let b = base as u32;
            let mut push = |t: [u32; 3]| {
                let t = if mirrored { [t[0], t[2], t[1]] } else { t };
                self.mesh.triangles.push([t[0] + b, t[1] + b, t[2] + b]);
            };
            match mode {
                Mode::Triangles => {
                    if !indices.len().is_multiple_of(3) {
                        return Err(self.ctx.parse(format!(
                            "{what}: {} triangle indices is not a multiple of 3",
                            indices.len()
                        )));
                    }
                    indices
                        .chunks_exact(3)
                        .for_each(|t| push([t[0], t[1], t[2]]));
                }
                // Odd triangles of a strip swap their first two corners to keep the winding.
                Mode::TriangleStrip => indices.windows(3).enumerate().for_each(|(i, w)| {
                    push(if i % 2 == 0 {
                        [w[0], w[1], w[2]]
                    } else {
                        [w[1], w[0], w[2]]
                    })
                }),
                _ => {
                    if let Some((&hub, rest)) = indices.split_first() {
                        rest.windows(2).for_each(|w| push([hub, w[0], w[1]]));
                    }
                }
            }
            self.mesh.parts.push(start..self.mesh.triangles.len());
        }
        Ok(())
    }

    /// Checks everything the crate's accessor reader assumes (types, stride, byte ranges) and
    /// returns the element count.
    fn check_accessor(
        &self,
        what: &str,
        accessor: &Accessor,
        types: &[DataType],
        dimensions: Dimensions,
    ) -> Result<usize, MeshError> {
        let i = accessor.index();
        let parse = |reason: String| self.ctx.parse(format!("{what}: accessor {i} {reason}"));
        if accessor.sparse().is_some() {
            return Err(parse("is sparse (not supported)".into()));
        }
        if !types.contains(&accessor.data_type()) || accessor.dimensions() != dimensions {
            return Err(parse(format!(
                "has type {:?} {:?}, expected {dimensions:?} of {types:?}",
                accessor.dimensions(),
                accessor.data_type()
            )));
        }
        let view = accessor
            .view()
            .ok_or_else(|| parse("has no buffer view".into()))?;
        let count = accessor.count();
        if count == 0 {
            return Ok(0);
        }
        let element = accessor.size();
        let stride = view.stride().unwrap_or(element);
        if stride < element {
            return Err(parse(format!(
                "has stride {stride} below its element size {element}"
            )));
        }
        let end = (count - 1)
            .checked_mul(stride)
            .and_then(|n| n.checked_add(element))
            .and_then(|n| n.checked_add(accessor.offset()));
        if end.is_none_or(|end| end > view.length()) {
            return Err(parse(format!(
                "({count} elements) reaches past the end of buffer view {}",
                view.index()
            )));
        }
        let data_len = self
            .buffers
            .get(view.buffer().index())
            .map_or(0, |d| d.len());
        let view_end = view.offset().checked_add(view.length());
        if view_end.is_none_or(|end| end > data_len) {
            return Err(self.ctx.truncated(format!(
                "{what}: buffer view {} reaches past the end of buffer {} ({data_len} bytes)",
                view.index(),
                view.buffer().index()
            )));
        }
        Ok(count)
    }
}
