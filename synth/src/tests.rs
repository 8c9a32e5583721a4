use super::primitives::{hemisphere_profile, lathe_volume};
use super::shapes::{bottle_profile, bowl_profile, mug_profile};
use super::*;
use rand::SeedableRng;
use std::f64::consts::PI;

/// Closed + outward + positive volume per part, with a readable failure.
fn assert_closed(mesh: &Mesh, what: &str) -> Vec<PartStats> {
    match check_closed(mesh) {
        Ok(stats) => stats,
        Err(e) => panic!("{what}: {e}"),
    }
}

fn total_volume(mesh: &Mesh) -> f64 {
    assert_closed(mesh, "volume").iter().map(|s| s.volume).sum()
}

fn rel_err(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn extents(mesh: &Mesh) -> [f64; 3] {
    let (lo, hi) = mesh.bounds().unwrap();
    [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]
}

#[test]
fn every_kind_is_closed_for_five_seeds() {
    for kind in ShapeKind::ALL {
        for seed in 0..5u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mesh = generate_kind(kind, &mut rng);
            let stats = assert_closed(&mesh, &format!("{kind} seed {seed}"));
            let expected_euler = if kind == ShapeKind::Torus { 0 } else { 2 };
            for s in &stats {
                assert_eq!(s.euler, expected_euler, "{kind} seed {seed}: genus");
            }
            let parts = mesh.parts.len();
            let ok = match kind {
                ShapeKind::Mug => parts == 2,
                ShapeKind::Bottle => parts == 1 || parts == 2,
                ShapeKind::Table => parts == 5,
                ShapeKind::Chair => parts == 6 || parts == 8,
                _ => parts == 1,
            };
            assert!(ok, "{kind} seed {seed}: {parts} parts");
        }
    }
}

#[test]
fn exact_primitives_are_closed() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let meshes = [
        ("box", box_mesh(0.1, 0.2, 0.3)),
        ("prism3", prism(3, 0.05, 0.1)),
        ("prism64", prism(64, 0.05, 0.1)),
        ("cone3", cone(3, 0.05, 0.1)),
        ("cone64", cone(64, 0.05, 0.1)),
        ("sphere", uv_sphere(0.05, 3, 2)),
        ("hemisphere1", hemisphere(0.05, 3, 1)),
        ("hemisphere", hemisphere(0.05, 32, 8)),
        ("torus", torus(0.05, 0.01, 3, 3)),
        ("l_block", l_block(0.1, 0.05, 0.08, 0.03, 0.02)),
        (
            "superquadric",
            superquadric(0.03, 0.04, 0.05, 0.2, 2.0, 16, 8),
        ),
        ("bowl", bowl(&BowlParams::default())),
        (
            "flat bowl",
            bowl(&BowlParams {
                foot_height: 0.0,
                ..BowlParams::default()
            }),
        ),
        ("mug", mug(&MugParams::default())),
        ("bottle", bottle(&BottleParams::default())),
        (
            "punted bottle",
            bottle(&BottleParams {
                punt_depth: 0.01,
                punt_radius: 0.02,
                base_chamfer: 0.0,
                cap_height: 0.0,
                ..BottleParams::default()
            }),
        ),
        ("table", table(0.2, 0.1, 0.01, 0.12, 0.01)),
        ("chair", chair(&ChairParams::default())),
        (
            "chair posts",
            chair(&ChairParams {
                back_posts: true,
                ..ChairParams::default()
            }),
        ),
        ("polytope", convex_polytope(&mut rng, 4)),
        ("polytope", convex_polytope(&mut rng, 200)),
    ];
    for (name, m) in &meshes {
        assert_closed(m, name);
    }
}

#[test]
fn box_volume_and_bounds_are_exact() {
    let m = box_mesh(0.1, 0.2, 0.3);
    assert_eq!((m.vertices.len(), m.triangles.len()), (8, 12));
    assert!(rel_err(total_volume(&m), 0.1 * 0.2 * 0.3) < 1e-12);
    assert_eq!(m.bounds(), Some(([-0.05, -0.1, -0.15], [0.05, 0.1, 0.15])));
}

#[test]
fn prism_volume_is_exact() {
    for n in [3, 4, 5, 7, 12, 64] {
        let (r, h) = (0.04, 0.07);
        let m = prism(n, r, h);
        let area = 0.5 * n as f64 * r * r * (2.0 * PI / n as f64).sin();
        assert!(rel_err(total_volume(&m), area * h) < 1e-12, "n = {n}");
        assert_eq!(m.vertices[0], [r, 0.0, -h / 2.0], "vertex 0 at angle 0");
        let (lo, hi) = m.bounds().unwrap();
        assert_eq!((lo[2], hi[2]), (-h / 2.0, h / 2.0));
    }
}

#[test]
fn cone_volume_is_exact() {
    for n in [3, 4, 48] {
        let (r, h) = (0.05, 0.09);
        let m = cone(n, r, h);
        let area = 0.5 * n as f64 * r * r * (2.0 * PI / n as f64).sin();
        assert!(rel_err(total_volume(&m), area * h / 3.0) < 1e-12, "n = {n}");
        let (lo, hi) = m.bounds().unwrap();
        assert_eq!((lo[2], hi[2]), (-h / 2.0, h / 2.0));
        assert_eq!(m.vertices[n], [0.0, 0.0, h / 2.0], "apex");
    }
}

#[test]
fn sphere_volume_converges() {
    let r = 0.05;
    let exact = 4.0 / 3.0 * PI * r * r * r;
    let coarse = rel_err(total_volume(&uv_sphere(r, 32, 16)), exact);
    let fine = rel_err(total_volume(&uv_sphere(r, 64, 32)), exact);
    assert!(fine < 0.01, "fine sphere off by {fine}");
    assert!(fine < coarse / 3.0, "no convergence: {coarse} -> {fine}");
    let m = uv_sphere(r, 64, 32);
    let (lo, hi) = m.bounds().unwrap();
    assert_eq!((lo[2], hi[2]), (-r, r));
    assert!(m
        .vertices
        .iter()
        .all(|v| (uop_geometry::mesh::norm(*v) - r).abs() < 1e-15));
}

#[test]
fn hemisphere_sits_on_its_flat_face() {
    let r = 0.04;
    let m = hemisphere(r, 48, 12);
    let (lo, hi) = m.bounds().unwrap();
    assert_eq!((lo[2], hi[2]), (0.0, r));
    let exact = lathe_volume(&hemisphere_profile(r, 12), 48);
    assert!(rel_err(total_volume(&m), exact) < 1e-9);
    assert!(rel_err(exact, 2.0 / 3.0 * PI * r * r * r) < 0.02);
    // The flat face: every triangle with all vertices on z = 0 faces down.
    let flat: Vec<_> = m
        .triangles
        .iter()
        .filter(|t| t.iter().all(|&i| m.vertices[i as usize][2] == 0.0))
        .collect();
    assert_eq!(flat.len(), 48);
    for t in flat {
        let [a, b, c] = m.tri(t);
        let n =
            uop_geometry::mesh::cross(uop_geometry::mesh::sub(b, a), uop_geometry::mesh::sub(c, a));
        assert!(n[2] < 0.0);
    }
}

#[test]
fn revolved_vessels_match_pappus() {
    let bowl_p = BowlParams::default();
    let mug_p = MugParams::default();
    let bottle_p = BottleParams {
        punt_depth: 0.008,
        punt_radius: 0.02,
        ..BottleParams::default()
    };
    let cases = [
        (
            "bowl",
            bowl(&bowl_p),
            lathe_volume(&bowl_profile(&bowl_p), bowl_p.n_seg),
        ),
        (
            "mug",
            mug(&mug_p),
            lathe_volume(&mug_profile(&mug_p), mug_p.n_seg),
        ),
        (
            "bottle",
            bottle(&bottle_p),
            lathe_volume(&bottle_profile(&bottle_p), bottle_p.n_seg),
        ),
    ];
    for (name, m, exact) in cases {
        let first = assert_closed(&m, name)[0].volume;
        assert!(rel_err(first, exact) < 1e-9, "{name}: {first} vs {exact}");
    }
    // The mug is hollow: far less material than a solid cylinder of its size.
    let solid = PI * mug_p.radius.powi(2) * mug_p.height;
    let body = lathe_volume(&mug_profile(&mug_p), 4096);
    assert!(body < 0.4 * solid);
}

#[test]
fn torus_and_superquadric_volumes() {
    let (big, small) = (0.05, 0.015);
    let v = total_volume(&torus(big, small, 96, 48));
    assert!(rel_err(v, 2.0 * PI * PI * big * small * small) < 0.01);
    let (a, b, c) = (0.03, 0.04, 0.05);
    let v = total_volume(&superquadric(a, b, c, 1.0, 1.0, 96, 48));
    assert!(rel_err(v, 4.0 / 3.0 * PI * a * b * c) < 0.01);
    // Exponents near zero approach the bounding box.
    let v = total_volume(&superquadric(a, b, c, 0.05, 0.05, 64, 32));
    assert!(v > 0.8 * 8.0 * a * b * c && v < 8.0 * a * b * c);
}

#[test]
fn l_block_volume_and_bounds() {
    let (sx, sy, sz, ax, az) = (0.1, 0.05, 0.08, 0.03, 0.02);
    let m = l_block(sx, sy, sz, ax, az);
    let area = sx * az + ax * (sz - az);
    assert!(rel_err(total_volume(&m), area * sy) < 1e-12);
    assert_eq!(
        m.bounds(),
        Some((
            [-sx / 2.0, -sy / 2.0, -sz / 2.0],
            [sx / 2.0, sy / 2.0, sz / 2.0]
        ))
    );
}

#[test]
fn table_has_legs_at_the_corners() {
    let (tx, ty, t, h, w) = (0.2, 0.12, 0.01, 0.15, 0.012);
    let m = table(tx, ty, t, h, w);
    assert_eq!(m.parts.len(), 5);
    assert_eq!(
        m.bounds(),
        Some(([-tx / 2.0, -ty / 2.0, 0.0], [tx / 2.0, ty / 2.0, h]))
    );
    let stats = assert_closed(&m, "table");
    assert!(rel_err(stats[0].volume, tx * ty * t) < 1e-12);
    for s in &stats[1..] {
        assert!(rel_err(s.volume, w * w * (h - t)) < 1e-12);
    }
    // Every leg touches the floor at a corner.
    for r in &m.parts[1..] {
        let used: Vec<[f64; 3]> = m.triangles[r.clone()]
            .iter()
            .flatten()
            .map(|&i| m.vertices[i as usize])
            .collect();
        let min_z = used.iter().map(|v| v[2]).fold(f64::INFINITY, f64::min);
        assert_eq!(min_z, 0.0);
        assert!(used
            .iter()
            .any(|v| v[0].abs() == tx / 2.0 && v[1].abs() == ty / 2.0));
    }
}

#[test]
fn convex_hull_of_a_cube_with_inner_points() {
    let mut pts = Vec::new();
    for i in 0..8 {
        pts.push([(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64]);
    }
    pts.extend([
        [0.5, 0.5, 0.5],
        [0.2, 0.7, 0.3],
        [0.5, 0.5, 1.0],
        [0.0, 0.5, 0.5],
    ]);
    let m = convex_hull(&pts).expect("hull");
    assert_eq!((m.vertices.len(), m.triangles.len()), (8, 12));
    assert!(rel_err(total_volume(&m), 1.0) < 1e-12);
    assert!(convex_hull(&[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]).is_none());
}

#[test]
fn random_polytopes_contain_their_points_and_fit_their_box() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for n in [4, 6, 10, 40, 100] {
        for on_surface in [false, true] {
            let size = [0.05, 0.1, 0.03];
            let m = convex_polytope_fit(&mut rng, n, size, on_surface);
            assert_closed(&m, "polytope");
            let e = extents(&m);
            for k in 0..3 {
                assert!(rel_err(e[k], size[k]) < 1e-12);
            }
            if on_surface {
                assert_eq!(
                    m.vertices.len(),
                    n,
                    "points on a sphere are all hull vertices"
                );
            }
            // Convexity: every vertex is behind every face plane.
            for t in &m.triangles {
                let [a, b, c] = m.tri(t);
                let nrm = uop_geometry::mesh::cross(
                    uop_geometry::mesh::sub(b, a),
                    uop_geometry::mesh::sub(c, a),
                );
                for v in &m.vertices {
                    assert!(uop_geometry::mesh::dot(nrm, uop_geometry::mesh::sub(*v, a)) <= 1e-15);
                }
            }
        }
    }
}

#[test]
fn generate_is_deterministic() {
    for i in [0, 1, 14, 15, 149, 1_000_003] {
        let a = generate(42, i);
        let b = generate(42, i);
        assert_eq!(a, b);
        assert_eq!(a.name, format!("{i:06}_{}", a.kind.name()));
    }
    for i in 0..30 {
        assert_ne!(generate(42, i).mesh, generate(42, i + 1).mesh, "index {i}");
        assert_ne!(
            generate(42, i).mesh,
            generate(43, i).mesh,
            "seed, index {i}"
        );
    }
    // A fixed rng gives a fixed object regardless of what ran before.
    let mut r1 = ChaCha8Rng::seed_from_u64(5);
    let mut r2 = ChaCha8Rng::seed_from_u64(5);
    assert_eq!(
        generate_kind(ShapeKind::Mug, &mut r1),
        generate_kind(ShapeKind::Mug, &mut r2)
    );
}

#[test]
fn stream_has_every_kind_realistic_sizes_and_valid_meshes() {
    for seed in [0u64, 7] {
        let mut seen = std::collections::BTreeMap::new();
        for i in 0..150 {
            let obj = generate(seed, i);
            *seen.entry(obj.kind).or_insert(0) += 1;
            assert_closed(&obj.mesh, &obj.name);
            let e = extents(&obj.mesh);
            let max = e.iter().cloned().fold(0.0, f64::max);
            let min = e.iter().cloned().fold(f64::INFINITY, f64::min);
            assert!((0.02..=0.5).contains(&max), "{}: extent {e:?}", obj.name);
            assert!(min >= 0.005, "{}: extent {e:?}", obj.name);
            assert!(obj.params.is_object() && !obj.params.as_object().unwrap().is_empty());
            // Validation must not drop a single triangle, or the parts would open up.
            let validated = obj.mesh.clone().validate(&obj.name).expect("valid");
            assert_eq!(validated, obj.mesh, "{}", obj.name);
        }
        assert_eq!(seen.len(), ShapeKind::ALL.len(), "seed {seed}: {seen:?}");
        // Blocks of 15 are permutations, so each kind appears exactly 10 times.
        assert!(seen.values().all(|&c| c == 10), "{seen:?}");
    }
}

#[test]
fn kind_names_match_serde() {
    let mut names = std::collections::BTreeSet::new();
    for kind in ShapeKind::ALL {
        let json = serde_json::to_value(kind).unwrap();
        assert_eq!(json, serde_json::Value::String(kind.name().into()));
        let back: ShapeKind = serde_json::from_value(json).unwrap();
        assert_eq!(back, kind);
        assert_eq!(ShapeKind::from_name(kind.name()), Some(kind));
        names.insert(kind.name());
    }
    assert_eq!(names.len(), 15);
}

/// Minimal OBJ reader: `v`, `f` (1-based, triangles) and `o` lines.
pub(crate) fn parse_obj(text: &str) -> Mesh {
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut starts = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.map(|x| x.parse().unwrap()).collect();
                vertices.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let c: Vec<u32> = it.map(|x| x.parse::<u32>().unwrap() - 1).collect();
                assert_eq!(c.len(), 3);
                triangles.push([c[0], c[1], c[2]]);
            }
            Some("o") => starts.push(triangles.len()),
            _ => {}
        }
    }
    starts.push(triangles.len());
    let parts = starts.windows(2).map(|w| w[0]..w[1]).collect();
    Mesh {
        vertices,
        triangles,
        parts,
    }
}

#[test]
fn obj_round_trips() {
    for i in 0..30 {
        let obj = generate(9, i);
        let mut buf = Vec::new();
        write_obj(&obj.mesh, &mut buf).unwrap();
        let back = parse_obj(std::str::from_utf8(&buf).unwrap());
        assert_eq!(back.vertices.len(), obj.mesh.vertices.len());
        assert_eq!(back.triangles, obj.mesh.triangles);
        assert_eq!(back.parts, obj.mesh.parts);
        // Shortest round-trip formatting: bit-identical coordinates.
        assert_eq!(back.vertices, obj.mesh.vertices, "{}", obj.name);
    }
}

#[test]
fn dataset_is_written_in_index_order_and_reproducibly() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    let paths = write_dataset(&a, 20, 5).unwrap();
    write_dataset(&b, 20, 5).unwrap();
    assert_eq!(paths.len(), 20);
    let mut sorted = paths.clone();
    sorted.sort();
    assert_eq!(sorted, paths, "names sort in index order");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("synth.json")).unwrap()).unwrap();
    let objects = manifest["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 20);
    for (i, (p, o)) in paths.iter().zip(objects).enumerate() {
        let obj = generate(5, i as u64);
        assert_eq!(o["name"], obj.name.as_str());
        assert_eq!(o["kind"], obj.kind.name());
        assert_eq!(o["params"], obj.params);
        assert_eq!(
            p.file_name().unwrap().to_str().unwrap(),
            format!("{}.obj", obj.name)
        );
        let text = std::fs::read_to_string(p).unwrap();
        assert_eq!(parse_obj(&text), obj.mesh);
        let twin = std::fs::read(b.join(p.file_name().unwrap())).unwrap();
        assert_eq!(twin, text.as_bytes());
    }
    assert_eq!(
        std::fs::read(a.join("synth.json")).unwrap(),
        std::fs::read(b.join("synth.json")).unwrap()
    );
    // Nothing but the objects and the manifest: no temporary files left behind.
    assert_eq!(std::fs::read_dir(&a).unwrap().count(), 21);
}

#[test]
fn checker_rejects_broken_surfaces() {
    let good = box_mesh(0.1, 0.1, 0.1);
    assert!(check_closed(&good).is_ok());

    let mut flipped_one = good.clone();
    flipped_one.triangles[3].swap(0, 1);
    assert!(check_closed(&flipped_one).is_err());

    let mut inside_out = good.clone();
    for t in &mut inside_out.triangles {
        t.swap(0, 1);
    }
    let err = check_closed(&inside_out).unwrap_err();
    assert!(
        matches!(
            err,
            NotClosed::Part {
                defect: PartDefect::Volume(_),
                ..
            }
        ),
        "{err}"
    );

    let mut open = good.clone();
    open.triangles.pop();
    open.parts[0] = 0..11;
    assert!(check_closed(&open).is_err());

    // Same surface, but one corner split into two coincident vertices.
    let mut split = good.clone();
    split.vertices.push(split.vertices[7]);
    let t = split.triangles.iter().position(|t| t.contains(&7)).unwrap();
    for i in split.triangles[t].iter_mut().filter(|i| **i == 7) {
        *i = 8;
    }
    assert!(check_closed(&split).is_err());

    // Two tetrahedra sharing one vertex inside a single part: closed edges, pinched vertex.
    let mut pinch = cone(3, 0.05, 0.05);
    let other = translate_mesh(&cone(3, 0.05, 0.05), [0.0, 0.0, 0.1]);
    pinch.append(&other);
    // Glue the second cone's base centre onto the first cone's apex and merge the parts.
    let apex = 3u32;
    let base_centre = 4 + 5;
    pinch.vertices[base_centre] = pinch.vertices[apex as usize];
    for t in &mut pinch.triangles {
        for i in t.iter_mut() {
            if *i as usize == base_centre {
                *i = apex;
            }
        }
    }
    pinch.parts.truncate(1);
    pinch.parts[0] = 0..pinch.triangles.len();
    let err = check_closed(&pinch).unwrap_err();
    assert!(
        matches!(
            err,
            NotClosed::Part {
                defect: PartDefect::Pinch(_),
                ..
            }
        ),
        "{err}"
    );

    // Separately, as two parts, both cones are fine.
    let mut two = cone(3, 0.05, 0.05);
    two.append(&other);
    assert_eq!(check_closed(&two).unwrap().len(), 2);
}

fn translate_mesh(m: &Mesh, d: [f64; 3]) -> Mesh {
    let mut m = m.clone();
    for v in &mut m.vertices {
        for k in 0..3 {
            v[k] += d[k];
        }
    }
    m
}

/// SHA-256 of `data`, hex.
pub(crate) fn sha256_hex(data: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(data))
}

/// The default dataset (`uop synth`, `uop farm local`) byte for byte: these hashes were taken
/// from `write_dataset` before the category generators were added, so any change to the kind
/// schedule, a kind's sampling or the OBJ/manifest format shows up here.
#[test]
fn default_dataset_bytes_are_pinned() {
    let dir = tempfile::tempdir().unwrap();
    let s0 = dir.path().join("s0");
    let s7 = dir.path().join("s7");
    write_dataset(&s0, 15, 0).unwrap();
    write_dataset(&s7, 15, 7).unwrap();
    let pinned = [
        (
            "s0/000000_table.obj",
            "25291527cb428697a5c430c14aff72e8514c678d0f0432a59aa285c12ea31106",
        ),
        (
            "s0/000001_bowl.obj",
            "5bc129e78c6d1a4ab28818fe4097ea7bae6b85c8911415a877787a4d8edc2dc2",
        ),
        (
            "s0/000002_cone.obj",
            "b24ee8ae05cec0f6437aa70d79e1a02622ab94163b77e4a9bbca6d20358d73a2",
        ),
        (
            "s0/000003_prism.obj",
            "c3b113f241e9757f2cf3d58c4c6beb16526df8107269bca079f6f9b49eb78932",
        ),
        (
            "s0/000004_mug.obj",
            "16f4599b2d078cb393dc0f02c3a0f6b40080e6e89b6f7f5b39236874be22b183",
        ),
        (
            "s0/000005_box.obj",
            "9946820fb5145cee1463d13099e7f7dfc6c25259f7b2746eb9b2d9a58edc5007",
        ),
        (
            "s0/000006_cylinder.obj",
            "1ef8ca06fdfde48150340cefe33251679e3183aa8cd1b7a28cb959d3bea6bb0c",
        ),
        (
            "s0/000007_torus.obj",
            "3981147528760d777ec816f88c654c99db19b52ea90df78e780a881ef6e2d38e",
        ),
        (
            "s0/000008_chair.obj",
            "7c0d8a5fb9913ce9248d770a7a2a3fe4bf7ee04c61d9f3b6f32165036b2aff90",
        ),
        (
            "s0/000009_hemisphere.obj",
            "5dc9fd19fff6297e254f91e27a88f95d258db4440b4e2588204862065da81a85",
        ),
        (
            "s0/000010_l_block.obj",
            "6e01a498e37150391aaeb04b9b1c971eafcf23957d3b8c06aa5ed6b34113f325",
        ),
        (
            "s0/000011_sphere.obj",
            "cd5e1490bb8580cf92e40081d7e8d8f321f329073f0d8c1e55f234ae002af755",
        ),
        (
            "s0/000012_superquadric.obj",
            "53c4a57cffd915a3802c0ee8c61fcc8cb8bf308ce1dc572fcd0c3c2a6c9f7533",
        ),
        (
            "s0/000013_convex_polytope.obj",
            "a8363af5d1ba65bd04fbfee41922b68df11d7fe52189a2c56bc9a526b9678b8c",
        ),
        (
            "s0/000014_bottle.obj",
            "05765718a4e964c5f994304b1a03c77519fd837584b3c09447894ed9b2579d2b",
        ),
        (
            "s0/synth.json",
            "0e95d0208768a9291c84e00b4fdf780cebdd7ef87aa2e578fae4e0e3f15ac9e6",
        ),
        (
            "s7/000003_bowl.obj",
            "5ba98fb31167c782ae0202853cc67580e3fa0d8f99ddc013f80be20957924e91",
        ),
        (
            "s7/synth.json",
            "42af27f3791dbebbea9d44baef7ea9920b7952991cc9620332748b689da4f2ce",
        ),
    ];
    for (file, hash) in pinned {
        let bytes = std::fs::read(dir.path().join(file)).unwrap();
        assert_eq!(sha256_hex(&bytes), hash, "{file} changed");
    }
}
