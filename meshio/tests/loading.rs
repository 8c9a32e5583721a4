//! Mesh loading: every format against hand-built fixtures and against the shared real meshes,
//! and bad inputs of every kind ending in the right typed error, never a panic.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use uop_geometry::mesh::{Mesh, MeshError};
use uop_meshio::{load_mesh_bytes, load_mesh_file, MeshFormat};

// ---------------------------------------------------------------------------------------------
// Helpers

/// `../shared` next to the workspace, or `None` (with the agreed message) when absent.
fn shared() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared");
    if dir.is_dir() {
        Some(dir)
    } else {
        println!("skipping: ../shared not present");
        None
    }
}

/// Bounds of the vertices the triangles use (exporters may drop unreferenced vertices).
fn used_bounds(mesh: &Mesh) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for t in &mesh.triangles {
        for &i in t {
            let v = mesh.vertices[i as usize];
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
    }
    (lo, hi)
}

/// Signed volume; positive when the triangles wind outward.
fn signed_volume(mesh: &Mesh) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
            let cross = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            (a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2]) / 6.0
        })
        .sum()
}

fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tolerance {tol})");
}

/// Asserts a load failed, that the message names the file, and returns the error.
fn expect_err(name: &str, bytes: &[u8]) -> MeshError {
    match load_mesh_bytes(name, bytes) {
        Ok(m) => panic!(
            "{name}: expected an error, got a mesh with {} triangles",
            m.triangles.len()
        ),
        Err(e) => {
            assert!(
                e.to_string().contains(name),
                "{name}: message lacks the name: {e}"
            );
            assert_eq!(e.path(), name);
            e
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The reference box, [0,1] x [0,2] x [0,3]: 8 corners, 6 quads / 12 triangles wound outward.

const BOX_MIN: [f64; 3] = [0.0, 0.0, 0.0];
const BOX_MAX: [f64; 3] = [1.0, 2.0, 3.0];
const BOX_AREA: f64 = 22.0;
const BOX_VOLUME: f64 = 6.0;

fn box_corners() -> Vec<[f32; 3]> {
    (0..8)
        .map(|i| {
            [
                (i & 1) as f32 * 1.0,
                ((i >> 1) & 1) as f32 * 2.0,
                ((i >> 2) & 1) as f32 * 3.0,
            ]
        })
        .collect()
}

/// Quads, counter-clockwise seen from outside.
const BOX_QUADS: [[u32; 4]; 6] = [
    [0, 2, 3, 1], // z = 0
    [4, 5, 7, 6], // z = 3
    [0, 1, 5, 4], // y = 0
    [2, 6, 7, 3], // y = 2
    [0, 4, 6, 2], // x = 0
    [1, 3, 7, 5], // x = 1
];

fn box_triangles() -> Vec<[u32; 3]> {
    BOX_QUADS
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect()
}

fn assert_is_box(name: &str, mesh: &Mesh, vertices: Option<usize>) {
    assert_eq!(mesh.triangles.len(), 12, "{name}: triangle count");
    if let Some(n) = vertices {
        assert_eq!(mesh.vertices.len(), n, "{name}: vertex count");
    }
    let (lo, hi) = mesh.bounds().expect("vertices");
    for k in 0..3 {
        assert_close(lo[k], BOX_MIN[k], 1e-6, name);
        assert_close(hi[k], BOX_MAX[k], 1e-6, name);
    }
    assert_close(mesh.area(), BOX_AREA, 1e-6, &format!("{name}: area"));
    assert_close(
        signed_volume(mesh),
        BOX_VOLUME,
        1e-6,
        &format!("{name}: volume"),
    );
}

fn box_obj() -> String {
    let mut s = String::from("# box\no box\n");
    for v in box_corners() {
        s += &format!("v {} {} {}\n", v[0], v[1], v[2]);
    }
    for q in BOX_QUADS {
        s += &format!("f {} {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[3] + 1);
    }
    s
}

fn ply_header(format: &str, vertex_type: &str, list: &str, faces: usize) -> String {
    format!(
        "ply\nformat {format} 1.0\ncomment hand-made box\nelement vertex 8\n\
         property {vertex_type} x\nproperty {vertex_type} y\nproperty {vertex_type} z\n\
         element face {faces}\nproperty {list}\nend_header\n"
    )
}

fn box_ply_ascii() -> Vec<u8> {
    let mut s = ply_header("ascii", "float", "list uchar int vertex_indices", 6);
    for v in box_corners() {
        s += &format!("{} {} {}\n", v[0], v[1], v[2]);
    }
    for q in BOX_QUADS {
        s += &format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]);
    }
    s.into_bytes()
}

/// Binary PLY with triangles; `big` selects big-endian, which also uses doubles and a
/// `vertex_index` list of `uint` to cover the other property types.
fn box_ply_binary(big: bool) -> Vec<u8> {
    let mut out = if big {
        ply_header(
            "binary_big_endian",
            "double",
            "list uchar uint vertex_index",
            12,
        )
    } else {
        ply_header(
            "binary_little_endian",
            "float",
            "list uchar int vertex_indices",
            12,
        )
    }
    .into_bytes();
    for v in box_corners() {
        for c in v {
            if big {
                out.extend_from_slice(&f64::from(c).to_be_bytes());
            } else {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    for t in box_triangles() {
        out.push(3);
        for i in t {
            if big {
                out.extend_from_slice(&i.to_be_bytes());
            } else {
                out.extend_from_slice(&(i as i32).to_le_bytes());
            }
        }
    }
    out
}

fn box_stl_binary(header: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; 80];
    out[..header.len()].copy_from_slice(header);
    let tris = box_triangles();
    out.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    let corners = box_corners();
    for t in tris {
        out.extend_from_slice(&[0u8; 12]); // normal: readers recompute it
        for i in t {
            for c in corners[i as usize] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

fn stl_solid(name: &str, tris: &[[u32; 3]]) -> String {
    let corners = box_corners();
    let mut s = format!("solid {name}\n");
    for t in tris {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for &i in t {
            let v = corners[i as usize];
            s += &format!("      vertex {} {} {}\n", v[0], v[1], v[2]);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + &format!("endsolid {name}\n")
}

fn box_stl_ascii() -> Vec<u8> {
    stl_solid("box", &box_triangles()).into_bytes()
}

/// OFF with a comment, counts on their own line and quads.
fn box_off() -> Vec<u8> {
    let mut s = String::from("OFF\n# a box\n8 6 0\n");
    for v in box_corners() {
        s += &format!("{} {} {}\n", v[0], v[1], v[2]);
    }
    for q in BOX_QUADS {
        s += &format!("4 {} {} {} {}\n", q[0], q[1], q[2], q[3]);
    }
    s.into_bytes()
}

/// COFF: counts on the header line, RGBA after each vertex and an RGB after each face.
fn box_coff() -> Vec<u8> {
    let mut s = String::from("COFF 8 12 18\n");
    for v in box_corners() {
        s += &format!("{} {} {} 255 0 0 255\n", v[0], v[1], v[2]);
    }
    for t in box_triangles() {
        s += &format!("3 {} {} {}  0.5 0.5 0.5 # face\n", t[0], t[1], t[2]);
    }
    s.into_bytes()
}

/// The box's binary buffer: 8 f32 positions then 36 u16 indices.
fn box_bin() -> Vec<u8> {
    let mut bin = Vec::new();
    for v in box_corners() {
        for c in v {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    for t in box_triangles() {
        for i in t {
            bin.extend_from_slice(&(i as u16).to_le_bytes());
        }
    }
    bin
}

/// glTF JSON for the box; `nodes` is the JSON of the node list (node 0 is the scene root)
/// and `buffer` the JSON of the single buffer.
fn box_gltf_json(nodes: &str, buffer: &str) -> String {
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
"nodes":{nodes},
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1,"mode":4}}]}}],
"accessors":[
 {{"bufferView":0,"componentType":5126,"count":8,"type":"VEC3","min":[0,0,0],"max":[1,2,3]}},
 {{"bufferView":1,"componentType":5123,"count":36,"type":"SCALAR"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":96}},
 {{"buffer":0,"byteOffset":96,"byteLength":72}}],
"buffers":[{buffer}]}}"#
    )
}

fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while !b.len().is_multiple_of(4) {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + 8 + b.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b);
    out
}

fn box_glb() -> Vec<u8> {
    glb(
        &box_gltf_json(r#"[{"mesh":0}]"#, r#"{"byteLength":168}"#),
        &box_bin(),
    )
}

fn base64(data: &[u8]) -> String {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in data.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn box_gltf_data_uri() -> Vec<u8> {
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64(&box_bin())
    );
    box_gltf_json(
        r#"[{"mesh":0}]"#,
        &format!(r#"{{"byteLength":168,"uri":"{uri}"}}"#),
    )
    .into_bytes()
}

/// Every hand-made fixture: (file name, bytes, expected vertex count).
fn fixtures() -> Vec<(&'static str, Vec<u8>, Option<usize>)> {
    vec![
        ("box.obj", box_obj().into_bytes(), Some(8)),
        ("box.ascii.ply", box_ply_ascii(), Some(8)),
        ("box.le.ply", box_ply_binary(false), Some(8)),
        ("box.be.ply", box_ply_binary(true), Some(8)),
        // stl_io welds the 36 facet corners into 8 vertices.
        ("box.bin.stl", box_stl_binary(b"hand-made box"), Some(8)),
        ("box.ascii.stl", box_stl_ascii(), Some(8)),
        ("box.off", box_off(), Some(8)),
        ("box.coff.off", box_coff(), Some(8)),
        ("box.glb", box_glb(), Some(8)),
        ("box.gltf", box_gltf_data_uri(), Some(8)),
    ]
}

// ---------------------------------------------------------------------------------------------
// Good inputs

#[test]
fn every_format_loads_the_box() {
    for (name, bytes, vertices) in fixtures() {
        let mesh = load_mesh_bytes(name, &bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_is_box(name, &mesh, vertices);
        assert_eq!(mesh.parts, vec![0..12], "{name}: one part");
    }
}

#[test]
fn content_sniffing_without_extension() {
    let expected = [
        MeshFormat::Obj,
        MeshFormat::Ply,
        MeshFormat::Ply,
        MeshFormat::Ply,
        MeshFormat::Stl,
        MeshFormat::Stl,
        MeshFormat::Off,
        MeshFormat::Off,
        MeshFormat::Gltf,
        MeshFormat::Gltf,
    ];
    for ((name, bytes, vertices), format) in fixtures().into_iter().zip(expected) {
        assert_eq!(MeshFormat::sniff(&bytes), Some(format), "{name}");
        let unnamed = format!("{name}-without-extension");
        let mesh = load_mesh_bytes(&unnamed, &bytes).unwrap_or_else(|e| panic!("{e}"));
        assert_is_box(&unnamed, &mesh, vertices);
        // An unrelated extension also falls back to the content.
        let mesh =
            load_mesh_bytes(&format!("{name}.bak"), &bytes).unwrap_or_else(|e| panic!("{e}"));
        assert_is_box(name, &mesh, vertices);
    }
}

#[test]
fn extension_is_case_insensitive() {
    assert_eq!(MeshFormat::from_extension("STL"), Some(MeshFormat::Stl));
    assert_eq!(MeshFormat::from_extension("Glb"), Some(MeshFormat::Gltf));
    assert_eq!(MeshFormat::from_extension("dae"), None);
    let mesh = load_mesh_bytes("BOX.OFF", &box_off()).unwrap();
    assert_is_box("BOX.OFF", &mesh, Some(8));
}

#[test]
fn binary_stl_whose_header_starts_with_solid() {
    let bytes = box_stl_binary(b"solid box exported by a CAD tool");
    let mesh = load_mesh_bytes("cad.stl", &bytes).unwrap();
    assert_is_box("cad.stl", &mesh, Some(8));
}

#[test]
fn ascii_stl_with_several_solids_has_several_parts() {
    let tris = box_triangles();
    let text = stl_solid("bottom", &tris[..6]) + &stl_solid("top", &tris[6..]);
    let mesh = load_mesh_bytes("two.stl", text.as_bytes()).unwrap();
    assert_eq!(mesh.parts, vec![0..6, 6..12]);
    assert_close(mesh.area(), BOX_AREA, 1e-6, "area");
    // A bare `solid` line (no name) is accepted too.
    let bare = stl_solid("x", &tris).replacen("solid x\n", "solid\n", 1);
    assert_is_box(
        "bare.stl",
        &load_mesh_bytes("bare.stl", bare.as_bytes()).unwrap(),
        None,
    );
}

#[test]
fn obj_objects_become_parts_and_share_vertices() {
    let mut s = String::new();
    for v in box_corners() {
        s += &format!("v {} {} {}\nvt 0 0\nvn 0 0 1\n", v[0], v[1], v[2]);
    }
    for (i, q) in BOX_QUADS.iter().enumerate() {
        if i % 2 == 0 {
            s += &format!("o side{i}\n");
        }
        // Texture/normal indices differ per use: positions must still be shared.
        let [a, b, c, d] = q.map(|v| v + 1);
        s += &format!("f {a}/{i}/1 {b}/1/{a} {c}//1 {d}/2/2\n", i = i + 1);
    }
    let mesh = load_mesh_bytes("parts.obj", s.as_bytes()).unwrap();
    assert_eq!(mesh.parts, vec![0..4, 4..8, 8..12]);
    // Each object holds two quads, whose corners are shared within the object.
    assert!(
        mesh.vertices.len() <= 3 * 8,
        "{} vertices",
        mesh.vertices.len()
    );
    assert_close(mesh.area(), BOX_AREA, 1e-9, "area");
    assert_close(signed_volume(&mesh), BOX_VOLUME, 1e-9, "volume");
    // Negative (relative) indices.
    let rel =
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -2 -3\nf -4 -3 -1\nf -4 -1 -2\nf -3 -2 -1\n";
    let tet = load_mesh_bytes("tet.obj", rel.as_bytes()).unwrap();
    assert_eq!(tet.triangles.len(), 4);
    assert_close(signed_volume(&tet), 1.0 / 6.0, 1e-12, "tet volume");
}

#[test]
fn gltf_node_transforms_are_applied() {
    // Parent translated by (10, 0, 0), child scaled 2x along x: x spans [10, 12].
    let nodes = r#"[{"translation":[10,0,0],"children":[1]},{"scale":[2,1,1],"mesh":0}]"#;
    let bytes = glb(&box_gltf_json(nodes, r#"{"byteLength":168}"#), &box_bin());
    let mesh = load_mesh_bytes("moved.glb", &bytes).unwrap();
    let (lo, hi) = mesh.bounds().unwrap();
    assert_eq!((lo, hi), ([10.0, 0.0, 0.0], [12.0, 2.0, 3.0]));
    assert_close(signed_volume(&mesh), 2.0 * BOX_VOLUME, 1e-9, "volume");

    // A mirroring transform keeps the winding outward.
    let nodes = r#"[{"scale":[-1,1,1],"mesh":0}]"#;
    let bytes = glb(&box_gltf_json(nodes, r#"{"byteLength":168}"#), &box_bin());
    let mesh = load_mesh_bytes("mirrored.glb", &bytes).unwrap();
    assert_eq!(mesh.bounds().unwrap(), ([-1.0, 0.0, 0.0], [0.0, 2.0, 3.0]));
    assert_close(signed_volume(&mesh), BOX_VOLUME, 1e-9, "mirrored volume");

    // The same mesh instanced by two nodes gives two parts.
    let nodes = r#"[{"children":[1,2]},{"mesh":0},{"mesh":0,"translation":[0,0,5]}]"#;
    let bytes = glb(&box_gltf_json(nodes, r#"{"byteLength":168}"#), &box_bin());
    let mesh = load_mesh_bytes("twice.glb", &bytes).unwrap();
    assert_eq!(mesh.parts.len(), 2);
    assert_eq!(mesh.bounds().unwrap().1, [1.0, 2.0, 8.0]);
}

#[test]
fn gltf_external_buffer_from_path_but_not_from_bytes() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("box data.bin"), box_bin()).unwrap();
    let json = box_gltf_json(
        r#"[{"mesh":0}]"#,
        r#"{"byteLength":168,"uri":"box%20data.bin"}"#,
    );
    let path = dir.path().join("box.gltf");
    std::fs::write(&path, &json).unwrap();
    let mesh = load_mesh_file(&path).unwrap();
    assert_is_box("box.gltf", &mesh, Some(8));

    let err = expect_err("box.gltf", json.as_bytes());
    assert!(matches!(err, MeshError::Parse { .. }), "{err}");
    assert!(err.to_string().contains("external file"), "{err}");

    // A missing external file is an I/O error naming both files.
    std::fs::remove_file(dir.path().join("box data.bin")).unwrap();
    let err = load_mesh_file(&path).unwrap_err();
    assert!(matches!(err, MeshError::Io { .. }), "{err}");
    assert!(err.to_string().contains("box.gltf") && err.to_string().contains("box data.bin"));
}

#[test]
fn load_mesh_file_reads_files_and_reports_missing_ones() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("box.ply");
    std::fs::write(&path, box_ply_binary(false)).unwrap();
    assert_is_box("box.ply", &load_mesh_file(&path).unwrap(), Some(8));
    let missing = dir.path().join("missing.obj");
    let err = load_mesh_file(&missing).unwrap_err();
    assert!(matches!(err, MeshError::Io { .. }));
    assert!(err.to_string().contains("missing.obj"));
}

// ---------------------------------------------------------------------------------------------
// Bad inputs

use uop_proto::MESH_EXTENSIONS as EXTENSIONS;

#[test]
fn empty_files() {
    for ext in EXTENSIONS {
        let name = format!("empty.{ext}");
        let err = expect_err(&name, b"");
        assert!(matches!(err, MeshError::NoFaces { .. }), "{name}: {err}");
    }
    let err = expect_err("empty", b"");
    assert!(matches!(err, MeshError::UnsupportedFormat { .. }), "{err}");
}

#[test]
fn garbage_bytes_never_panic() {
    for seed in 0..8u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let len = rng.gen_range(1..4096);
        let mut bytes = vec![0u8; len];
        rng.fill(&mut bytes[..]);
        for ext in EXTENSIONS {
            let name = format!("garbage{seed}.{ext}");
            let err = expect_err(&name, &bytes);
            assert!(
                matches!(
                    err,
                    MeshError::Parse { .. }
                        | MeshError::Truncated { .. }
                        | MeshError::NoFaces { .. }
                ),
                "{name}: {err}"
            );
        }
        let err = expect_err(&format!("garbage{seed}"), &bytes);
        assert!(matches!(err, MeshError::UnsupportedFormat { .. }), "{err}");
    }
}

#[test]
fn files_of_zeros() {
    for len in [1, 12, 20, 83, 84, 134, 1000] {
        let bytes = vec![0u8; len];
        for ext in EXTENSIONS {
            let name = format!("zeros{len}.{ext}");
            let err = expect_err(&name, &bytes);
            let expected = match ext {
                // An empty model list.
                "obj" => matches!(err, MeshError::NoFaces { .. }),
                // 84 bytes and more: a valid header declaring zero triangles.
                "stl" if len >= 84 => matches!(err, MeshError::NoFaces { .. }),
                "stl" => matches!(err, MeshError::Truncated { .. }),
                _ => matches!(err, MeshError::Parse { .. }),
            };
            assert!(expected, "{name}: {err}");
        }
    }
}

#[test]
fn truncations_and_mutations_never_panic() {
    for (name, bytes, _) in fixtures() {
        for cut in 0..bytes.len() {
            // Any outcome but a panic; a cut ASCII file may still be a valid smaller mesh.
            if let Err(e) = load_mesh_bytes(name, &bytes[..cut]) {
                assert!(e.to_string().contains(name), "{e}");
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..300 {
            let mut mutated = bytes.clone();
            for _ in 0..rng.gen_range(1..4) {
                let at = rng.gen_range(0..mutated.len());
                mutated[at] = rng.gen();
            }
            if let Ok(mesh) = load_mesh_bytes(name, &mutated) {
                assert!(!mesh.triangles.is_empty());
            }
        }
    }
}

#[test]
fn truncated_binary_stl() {
    let bytes = box_stl_binary(b"box");
    let cut = &bytes[..84 + 50 * 5 + 17];
    let err = expect_err("cut.stl", cut);
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
    let err = expect_err("header-only.stl", &bytes[..50]);
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
}

#[test]
fn binary_stl_with_huge_claimed_count() {
    let mut bytes = box_stl_binary(b"box");
    bytes[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
    let err = expect_err("huge.stl", &bytes);
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
}

#[test]
fn obj_face_index_out_of_range() {
    let text = box_obj() + "f 1 2 9\n";
    let err = expect_err("bad-index.obj", text.as_bytes());
    assert!(
        matches!(
            err,
            MeshError::IndexOutOfRange {
                face: 6,
                index: 8,
                vertices: 8,
                ..
            }
        ),
        "{err}"
    );
    for bad in ["f 0 1 2\n", "f -9 1 2\n", "f 1/-7 2/1 3/1\n", "f 1 2 x\n"] {
        let text = format!("{}vt 0 0\n{bad}", box_obj());
        let err = expect_err("bad-ref.obj", text.as_bytes());
        assert!(matches!(err, MeshError::Parse { .. }), "{bad}: {err}");
    }
}

#[test]
fn obj_with_nan_vertex() {
    let text = box_obj().replacen("v 1 0 0", "v nan 0 0", 1);
    let err = expect_err("nan.obj", text.as_bytes());
    assert!(
        matches!(err, MeshError::NonFinite { vertex: 1, .. }),
        "{err}"
    );
}

#[test]
fn obj_without_faces() {
    let text: String = box_obj()
        .lines()
        .filter(|l| !l.starts_with('f'))
        .map(|l| l.to_string() + "\n")
        .collect();
    let err = expect_err("points.obj", text.as_bytes());
    assert!(matches!(err, MeshError::NoFaces { .. }), "{err}");
}

#[test]
fn all_vertices_coincide() {
    let err = expect_err("point.obj", b"v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n");
    assert!(matches!(err, MeshError::ZeroExtent { .. }), "{err}");
    let err = expect_err("point.off", b"OFF\n3 1 0\n1 1 1\n1 1 1\n1 1 1\n3 0 1 2\n");
    assert!(matches!(err, MeshError::ZeroExtent { .. }), "{err}");
}

#[test]
fn truncated_binary_ply() {
    let bytes = box_ply_binary(false);
    let body = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    // Mid-vertex (the header's size check) and mid-face (found while reading).
    for cut in [body + 40, bytes.len() - 3] {
        let err = expect_err("cut.ply", &bytes[..cut]);
        assert!(
            matches!(err, MeshError::Truncated { .. }),
            "cut at {cut}: {err}"
        );
    }
    // Big-endian too.
    let bytes = box_ply_binary(true);
    let err = expect_err("cut-be.ply", &bytes[..bytes.len() - 1]);
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
}

#[test]
fn ply_with_absurd_counts() {
    let text = String::from_utf8(box_ply_ascii()).unwrap();
    let huge = text.replace("element face 6", "element face 1000000000000");
    let err = expect_err("huge.ply", huge.as_bytes());
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
    // Too long to be a u64 at all: ply-rs would panic parsing it.
    let overflow = text.replace("element face 6", "element face 99999999999999999999999");
    let err = expect_err("overflow.ply", overflow.as_bytes());
    assert!(matches!(err, MeshError::Parse { .. }), "{err}");
    // Over the vertex limit, with the data to back it up... is never needed: refused early.
    let mut bin = box_ply_binary(false);
    let at = bin
        .windows(16)
        .position(|w| w == b"element vertex 8")
        .unwrap();
    bin.splice(at..at + 16, b"element vertex 4294967296".iter().copied());
    let err = expect_err("huge-bin.ply", &bin);
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
    // An element without properties cannot make the reader spin.
    let empty = text.replace("end_header", "element nothing 1000000000\nend_header");
    let err = expect_err("spin.ply", empty.as_bytes());
    assert!(matches!(err, MeshError::Parse { .. }), "{err}");
}

#[test]
fn ply_face_index_out_of_range() {
    let text = String::from_utf8(box_ply_ascii())
        .unwrap()
        .replace("4 1 3 7 5", "4 1 3 7 8");
    let err = expect_err("bad.ply", text.as_bytes());
    assert!(
        matches!(
            err,
            MeshError::IndexOutOfRange {
                face: 5,
                index: 8,
                vertices: 8,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn off_with_too_few_vertices() {
    // The header promises 8 vertices, the file ends after 5.
    let text = "OFF\n8 12 0\n0 0 0\n1 0 0\n0 2 0\n1 2 0\n0 0 3\n";
    let err = expect_err("short.off", text.as_bytes());
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
    // Faces referring past the declared vertices.
    let text = "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 7\n";
    let err = expect_err("bad.off", text.as_bytes());
    assert!(
        matches!(
            err,
            MeshError::IndexOutOfRange {
                face: 0,
                index: 7,
                vertices: 4,
                ..
            }
        ),
        "{err}"
    );
    let err = expect_err(
        "neg.off",
        b"OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 -1 2\n",
    );
    assert!(matches!(err, MeshError::Parse { .. }), "{err}");
    let err = expect_err("huge.off", b"OFF\n99999999999 1 0\n0 0 0\n");
    assert!(matches!(err, MeshError::TooLarge { .. }), "{err}");
}

#[test]
fn malformed_gltf() {
    let json = box_gltf_json(r#"[{"mesh":0}]"#, r#"{"byteLength":168}"#);
    let cases: Vec<(&str, Vec<u8>)> = vec![
        // POSITION pointing at a missing accessor (panics inside the crate's validator).
        (
            "no-accessor.glb",
            glb(
                &json.replace(r#""POSITION":0"#, r#""POSITION":9"#),
                &box_bin(),
            ),
        ),
        // Index accessor reading past its view.
        (
            "long-view.glb",
            glb(
                &json.replace(r#""count":36"#, r#""count":3600"#),
                &box_bin(),
            ),
        ),
        // Wrong accessor type for POSITION.
        (
            "vec2.glb",
            glb(
                &json.replacen(r#""type":"VEC3""#, r#""type":"VEC2""#, 1),
                &box_bin(),
            ),
        ),
        // A node that is its own child.
        (
            "cycle.glb",
            glb(
                &json.replace(r#"[{"mesh":0}]"#, r#"[{"mesh":0,"children":[0]}]"#),
                &box_bin(),
            ),
        ),
        ("not-json.gltf", b"{\"asset\": oops".to_vec()),
    ];
    for (name, bytes) in cases {
        let err = expect_err(name, &bytes);
        assert!(matches!(err, MeshError::Parse { .. }), "{name}: {err}");
    }

    // Zero-count accessors (the crate's reader underflows on them) leave nothing to load.
    let zero = glb(&json.replace(r#""count":36"#, r#""count":0"#), &box_bin());
    let err = expect_err("zero.glb", &zero);
    assert!(matches!(err, MeshError::NoFaces { .. }), "{err}");

    let good = box_glb();
    let mut tiny_length = good.clone();
    tiny_length[8..12].copy_from_slice(&4u32.to_le_bytes());
    let err = expect_err("tiny.glb", &tiny_length);
    assert!(matches!(err, MeshError::Parse { .. }), "{err}");
    let err = expect_err("cut.glb", &good[..good.len() - 10]);
    assert!(matches!(err, MeshError::Truncated { .. }), "{err}");
    // Index out of range.
    let mut bad_index = good.clone();
    let at = bad_index.len() - 2;
    bad_index[at..].copy_from_slice(&200u16.to_le_bytes());
    let err = expect_err("index.glb", &bad_index);
    assert!(
        matches!(
            err,
            MeshError::IndexOutOfRange {
                face: 11,
                index: 200,
                vertices: 8,
                ..
            }
        ),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------------
// Real meshes from ../shared

#[test]
fn converted_files_match_their_obj_twins() {
    let Some(shared) = shared() else { return };
    let meshes = shared.join("meshes");
    let sources = std::fs::read_to_string(meshes.join("converted/SOURCES.tsv")).unwrap();
    let mut checked = 0;
    for line in sources.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let cols: Vec<&str> = line.split('\t').collect();
        let (file, format, origin, scale) = (cols[0], cols[1], cols[2], cols[3]);
        let scale: f64 = scale.parse().unwrap();
        let converted = load_mesh_file(&meshes.join(file)).unwrap_or_else(|e| panic!("{e}"));
        let mut twin = load_mesh_file(&meshes.join(origin)).unwrap_or_else(|e| panic!("{e}"));
        for v in &mut twin.vertices {
            *v = v.map(|c| c * scale);
        }

        let (lo, hi) = used_bounds(&converted);
        let (tlo, thi) = used_bounds(&twin);
        let extent = (0..3).map(|k| thi[k] - tlo[k]).fold(0.0, f64::max);
        for k in 0..3 {
            assert_close(
                lo[k],
                tlo[k],
                1e-5 * extent,
                &format!("{file} ({format}) min[{k}]"),
            );
            assert_close(
                hi[k],
                thi[k],
                1e-5 * extent,
                &format!("{file} ({format}) max[{k}]"),
            );
        }
        let area = twin.area();
        assert_close(converted.area(), area, 1e-4 * area, &format!("{file} area"));
        // Every one of these formats stores the same triangles trimesh was given.
        assert_eq!(
            converted.triangles.len(),
            twin.triangles.len(),
            "{file} triangles"
        );
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} rows in SOURCES.tsv");
}

#[test]
fn obj_of_nan_vertices_is_rejected() {
    let Some(shared) = shared() else { return };
    let path = shared.join("meshes/pybullet_data/random_urdfs/168/168.obj");
    let err = load_mesh_file(&path).unwrap_err();
    assert!(matches!(err, MeshError::NonFinite { .. }), "{err}");
    assert!(err.to_string().contains("168.obj"), "{err}");
}

#[test]
fn multi_object_objs_load_as_several_parts() {
    let Some(shared) = shared() else { return };
    for rel in [
        "objects/mug_col.obj",
        "random_urdfs/000/000.obj",
        "random_urdfs/008/008.obj",
    ] {
        let path = shared.join("meshes/pybullet_data").join(rel);
        let objects = std::fs::read_to_string(&path)
            .unwrap()
            .lines()
            .filter(|l| l.starts_with("o "))
            .count();
        assert!(objects > 1, "{rel}");
        let mesh = load_mesh_file(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(mesh.parts.len(), objects, "{rel}");
        assert_eq!(mesh.parts.last().unwrap().end, mesh.triangles.len());
    }
}

#[test]
fn binary_stls_from_pybullet_load() {
    let Some(shared) = shared() else { return };
    for name in ["l_finger.stl", "l_finger_tip.stl", "pod_lowres.stl"] {
        let path = shared.join("meshes/pybullet_data/stl").join(name);
        let bytes = std::fs::read(&path).unwrap();
        let mesh = load_mesh_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let declared = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize;
        // Degenerate facets are dropped by validation, nothing else.
        assert!(mesh.triangles.len() <= declared && mesh.triangles.len() > declared * 9 / 10);
        // Welding shares corners between facets.
        assert!(mesh.vertices.len() < 3 * declared, "{name}");
    }
}

/// Long robustness run over the fixtures and the shared files: `cargo test -- --ignored`.
#[test]
#[ignore = "slow; run on demand"]
fn heavy_fuzz() {
    let mut inputs: Vec<(String, Vec<u8>)> = fixtures()
        .into_iter()
        .map(|(n, b, _)| (n.to_string(), b))
        .collect();
    if let Some(shared) = shared() {
        for entry in std::fs::read_dir(shared.join("meshes/converted")).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e != "tsv") {
                let name = path.file_name().unwrap().to_string_lossy().into_owned();
                inputs.push((name, std::fs::read(&path).unwrap()));
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for (name, bytes) in &inputs {
        for _ in 0..200 {
            let cut = rng.gen_range(0..bytes.len());
            let _ = load_mesh_bytes(name, &bytes[..cut]);
        }
        for _ in 0..3000 {
            let mut mutated = bytes.clone();
            for _ in 0..rng.gen_range(1..6) {
                let at = rng.gen_range(0..mutated.len());
                mutated[at] = match rng.gen_range(0..4) {
                    0 => rng.gen(),
                    1 => b"0123456789-."[rng.gen_range(0..12)],
                    2 => 0xff,
                    _ => b' ',
                };
            }
            if let Err(e) = load_mesh_bytes(name, &mutated) {
                assert!(e.to_string().contains(name.as_str()), "{e}");
            }
        }
    }
}
