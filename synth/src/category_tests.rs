//! Tests of the category generators and the Table III split writer.

use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// A 2-D point.
type P2 = [f64; 2];

/// Convex hull (Andrew's monotone chain), counter-clockwise, collinear points dropped.
fn hull_2d(mut pts: Vec<P2>) -> Vec<P2> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let turn = |o: P2, a: P2, b: P2| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut lower: Vec<P2> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && turn(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<P2> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && turn(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Signed distance from `c` to the boundary of the counter-clockwise convex polygon `poly`:
/// positive inside.
fn inside_distance(poly: &[P2], c: P2) -> f64 {
    let mut d = f64::INFINITY;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let l = (e[0] * e[0] + e[1] * e[1]).sqrt();
        d = d.min((e[0] * (c[1] - a[1]) - e[1] * (c[0] - a[0])) / l);
    }
    d
}

/// Centroid of a polygon's area.
fn area_centroid(poly: &[P2]) -> P2 {
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..poly.len() {
        let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
        let k = p[0] * q[1] - q[0] * p[1];
        a += k;
        cx += (p[0] + q[0]) * k;
        cy += (p[1] + q[1]) * k;
    }
    [cx / (3.0 * a), cy / (3.0 * a)]
}

/// The support polygon of the upright pose: the 2-D hull of every vertex within 1e-6 of the
/// table (z = 0).
fn support(mesh: &Mesh) -> Vec<P2> {
    hull_2d(
        mesh.vertices
            .iter()
            .filter(|v| v[2] <= 1e-6)
            .map(|v| [v[0], v[1]])
            .collect(),
    )
}

/// Centre of mass at uniform density by the project's own mass properties (what the labeler
/// uses): overlapping closed parts are voxelised as a union, so overlaps count once.
fn centre_of_mass(mesh: &Mesh) -> [f64; 3] {
    let props = uop_geometry::mass_properties(mesh, 1.0, (&[], &[]), 64).expect("has volume");
    assert_ne!(
        props.source,
        uop_geometry::MassSource::Hull,
        "every shell is closed, so no hull fallback"
    );
    [props.com.x, props.com.y, props.com.z]
}

/// `(max horizontal extent, height)` of the bounding box.
fn footprint_and_height(mesh: &Mesh) -> (f64, f64, [f64; 3], [f64; 3]) {
    let (lo, hi) = mesh.bounds().unwrap();
    ((hi[0] - lo[0]).max(hi[1] - lo[1]), hi[2] - lo[2], lo, hi)
}

/// Realistic bounding boxes, metres: (max horizontal extent, height) ranges per category.
/// The five reused kinds keep the default dataset's tabletop scale (a 10-30 cm table, an
/// 8-18 cm chair seat); the new categories are life-size.
fn size_range(c: Category) -> ([f64; 2], [f64; 2]) {
    match c {
        Category::Bed => ([1.8, 2.5], [0.6, 1.8]),
        Category::Bench => ([0.8, 2.2], [0.35, 1.1]),
        Category::Bottle => ([0.04, 0.12], [0.1, 0.35]),
        Category::Bowl => ([0.07, 0.3], [0.015, 0.12]),
        Category::Bus => ([7.5, 14.0], [2.5, 4.8]),
        Category::Cabinet => ([0.35, 1.35], [0.45, 2.1]),
        Category::Camera => ([0.08, 0.25], [0.05, 0.16]),
        Category::Cap => ([0.15, 0.35], [0.06, 0.22]),
        Category::Car => ([3.4, 6.0], [1.2, 2.5]),
        Category::Chair => ([0.07, 0.22], [0.1, 0.45]),
        Category::Jar => ([0.06, 0.2], [0.07, 0.36]),
        Category::Laptop => ([0.28, 0.5], [0.12, 0.32]),
        Category::Mug => ([0.08, 0.17], [0.07, 0.12]),
        Category::Printer => ([0.33, 0.7], [0.12, 0.5]),
        Category::Table => ([0.09, 0.32], [0.03, 0.3]),
        Category::Basket => ([0.18, 0.6], [0.05, 0.55]),
        Category::Helicopter => ([7.0, 30.0], [2.0, 8.0]),
        Category::Lamp => ([0.12, 0.7], [0.28, 1.9]),
        Category::Pot => ([0.1, 0.5], [0.035, 0.35]),
        Category::Skateboard => ([0.55, 1.25], [0.07, 0.15]),
        Category::Sofa => ([1.0, 2.8], [0.65, 1.05]),
        Category::Tower => ([6.0, 45.0], [9.0, 170.0]),
    }
}

/// The least spread of height / max horizontal extent (largest over smallest) that 50
/// objects of the category must show: proportions vary, not just the scale.
fn min_proportion_spread(c: Category) -> f64 {
    match c {
        Category::Chair | Category::Mug => 1.25,
        Category::Bowl | Category::Bus | Category::Car => 1.3,
        Category::Camera | Category::Laptop => 1.4,
        Category::Bed | Category::Helicopter => 1.5,
        Category::Jar | Category::Printer | Category::Sofa => 1.6,
        Category::Table | Category::Skateboard => 1.8,
        Category::Bench | Category::Bottle | Category::Cap | Category::Pot => 2.0,
        Category::Cabinet | Category::Basket | Category::Lamp | Category::Tower => 3.0,
    }
}

#[test]
fn every_category_is_closed_grounded_centred_and_life_sized() {
    for c in Category::ALL {
        let (foot_range, height_range) = size_range(c);
        for i in 0..30 {
            let (m, params) = category_object(11, c, i);
            let what = format!("{c} {i} {params}");
            let stats = match check_closed(&m) {
                Ok(s) => s,
                Err(e) => panic!("{what}: {e}"),
            };
            assert!(stats.iter().all(|s| s.volume > 0.0), "{what}");
            // Validation must keep every triangle, or a part would open up downstream.
            assert_eq!(m.clone().validate(&what).expect("valid"), m, "{what}");
            let (foot, height, lo, hi) = footprint_and_height(&m);
            assert!(lo[2].abs() <= 1e-9, "{what}: lowest z {}", lo[2]);
            let extent = foot.max(height);
            if c.shape_kind().is_none() {
                // New categories are settled with their bounding box centred on the axis.
                for k in 0..2 {
                    let centre = (lo[k] + hi[k]) / 2.0;
                    assert!(centre.abs() <= 1e-9 * extent, "{what}: centre {centre}");
                }
            } else {
                // The reused kinds are centred by their body (a mug's handle sticks out):
                // there the support region's centroid is on the axis.
                let centroid = area_centroid(&support(&m));
                assert!(
                    centroid[0].hypot(centroid[1]) <= 1e-6 * extent,
                    "{what}: support centroid {centroid:?}"
                );
            }
            assert!(
                (foot_range[0]..=foot_range[1]).contains(&foot),
                "{what}: footprint {foot} outside {foot_range:?}"
            );
            assert!(
                (height_range[0]..=height_range[1]).contains(&height),
                "{what}: height {height} outside {height_range:?}"
            );
        }
    }
}

/// The natural upright pose is a stable resting pose with a margin: the centre of mass
/// projects inside the support polygon (the hull of the vertices within 1e-6 of z = 0) by at
/// least 2% of the object's largest horizontal extent, and the table may tilt at least 4°
/// (atan of that distance over the centre of mass's height) before it tips.
#[test]
fn upright_pose_is_stable() {
    for c in Category::ALL {
        for i in 0..25 {
            let (m, params) = category_object(12, c, i);
            let poly = support(&m);
            assert!(
                poly.len() >= 3,
                "{c} {i}: stands on {} points {params}",
                poly.len()
            );
            let com = centre_of_mass(&m);
            let d = inside_distance(&poly, [com[0], com[1]]);
            let (foot, _, _, _) = footprint_and_height(&m);
            let tilt = d.atan2(com[2]).to_degrees();
            assert!(
                d >= 0.02 * foot && tilt >= 4.0,
                "{c} {i}: centre of mass {com:?} only {d} m ({tilt:.1}°) inside the support {params}"
            );
        }
    }
}

#[test]
fn categories_vary_in_style_and_proportion() {
    for c in Category::ALL {
        let mut styles: BTreeMap<String, usize> = BTreeMap::new();
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for i in 0..50 {
            let (m, params) = category_object(13, c, i);
            if let Some(s) = params.get("style").and_then(|s| s.as_str()) {
                *styles.entry(s.to_string()).or_default() += 1;
            }
            let (foot, height, _, _) = footprint_and_height(&m);
            lo = lo.min(height / foot);
            hi = hi.max(height / foot);
        }
        if c.shape_kind().is_none() {
            assert!(styles.len() >= 2, "{c}: styles {styles:?}");
            assert!(
                styles.values().all(|&n| n <= 40),
                "{c}: one style dominates {styles:?}"
            );
        }
        let spread = hi / lo;
        assert!(
            spread >= min_proportion_spread(c),
            "{c}: height/width only spans {lo:.3}..{hi:.3}"
        );
    }
}

#[test]
fn reused_categories_are_the_default_kinds() {
    for c in Category::ALL {
        let Some(kind) = c.shape_kind() else { continue };
        assert_eq!(kind.name(), c.name());
        for s in 0..3u64 {
            let (m, params) = sample_category(c, &mut ChaCha8Rng::seed_from_u64(s));
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            assert_eq!(m, generate_kind(kind, &mut rng), "{c} seed {s}");
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            assert_eq!(params, catalog::sample(kind, &mut rng).1);
        }
    }
}

#[test]
fn category_names_groups_and_serde() {
    assert_eq!(Category::ALL.len(), 22);
    let seen: BTreeSet<_> = Category::SEEN.into_iter().collect();
    let unseen: BTreeSet<_> = Category::UNSEEN.into_iter().collect();
    assert_eq!((seen.len(), unseen.len()), (15, 7));
    assert!(seen.is_disjoint(&unseen));
    let all: BTreeSet<_> = Category::ALL.into_iter().collect();
    assert_eq!(all, seen.union(&unseen).copied().collect());
    for c in Category::ALL {
        let json = serde_json::to_value(c).unwrap();
        assert_eq!(json, serde_json::Value::String(c.name().into()));
        assert_eq!(serde_json::from_value::<Category>(json).unwrap(), c);
        assert_eq!(Category::from_name(c.name()), Some(c));
        let group = if seen.contains(&c) {
            Group::Seen
        } else {
            Group::Unseen
        };
        assert_eq!(c.group(), group);
        assert_eq!(
            serde_json::to_value(group).unwrap(),
            group.to_string().as_str()
        );
    }
    assert_eq!(Category::from_name("sofa"), Some(Category::Sofa));
    assert_eq!(Category::from_name("Sofa"), None);
    let reused: Vec<_> = Category::ALL
        .into_iter()
        .filter(|c| c.shape_kind().is_some())
        .collect();
    assert_eq!(
        reused,
        [
            Category::Bottle,
            Category::Bowl,
            Category::Chair,
            Category::Mug,
            Category::Table
        ]
    );
    assert!(table_iii_counts()
        .iter()
        .all(|c| (c.train, c.eval) == (TRAIN_PER_CATEGORY, EVAL_PER_CATEGORY)));
    assert_eq!((TRAIN_PER_CATEGORY, EVAL_PER_CATEGORY), (40, 10));
}

/// Every file under `dir`, relative path → bytes.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p
                    .strip_prefix(dir)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/");
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn split_is_written_reproducibly_with_its_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    let split = write_category_split(&a, 2, 1, 5).unwrap();
    write_category_split(&b, 2, 1, 5).unwrap();
    write_category_split(&c, 2, 1, 6).unwrap();
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    // 22 categories × 3 objects, plus the manifest; no temporary files left behind.
    assert_eq!(fa.len(), 22 * 3 + 1);
    assert_eq!(fa, fb, "same seed, same bytes");
    for (name, bytes) in &fa {
        assert_ne!(
            Some(bytes),
            fc.get(name),
            "{name}: another seed gives other objects"
        );
    }

    let manifest: serde_json::Value = serde_json::from_slice(&fa[SPLIT_MANIFEST]).unwrap();
    assert_eq!(manifest["seed"], 5);
    let listed = manifest["objects"].as_array().unwrap();
    assert_eq!(listed.len(), 66);
    assert_eq!(split.objects.len(), 66);
    for (o, entry) in split.objects.iter().zip(listed) {
        let name = o.category.name();
        assert_eq!(o.file, format!("{name}/{name}_{:03}.obj", o.index));
        assert_eq!(entry["file"], o.file.as_str());
        assert_eq!(entry["category"], name);
        assert_eq!(entry["group"], o.category.group().to_string().as_str());
        let expected = if o.index < 2 { "train" } else { "eval" };
        assert_eq!(entry["split"], expected);
        assert_eq!(serde_json::to_value(o.split).unwrap(), expected);
        assert_eq!(entry["params"], o.params);
        let (mesh, params) = category_object(5, o.category, o.index as u64);
        assert_eq!(params, o.params);
        let text = std::str::from_utf8(&fa[&o.file]).unwrap();
        assert_eq!(super::tests::parse_obj(text), mesh, "{}", o.file);
    }
    let groups: BTreeSet<_> = listed
        .iter()
        .map(|e| e["group"].as_str().unwrap())
        .collect();
    assert_eq!(groups, ["seen", "unseen"].into_iter().collect());
}

#[test]
fn a_category_does_not_depend_on_the_others_or_on_the_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let count = |category, train, eval| CategoryCount {
        category,
        train,
        eval,
    };
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    write_split(
        &a,
        &[count(Category::Bed, 2, 1), count(Category::Chair, 1, 1)],
        9,
    )
    .unwrap();
    // Other counts for chair, a category added in front, bed's split moved by one.
    write_split(
        &b,
        &[
            count(Category::Tower, 1, 0),
            count(Category::Chair, 4, 0),
            count(Category::Bed, 1, 3),
        ],
        9,
    )
    .unwrap();
    let (fa, fb) = (files(&a), files(&b));
    for name in [
        "bed/bed_000.obj",
        "bed/bed_001.obj",
        "bed/bed_002.obj",
        "chair/chair_000.obj",
        "chair/chair_001.obj",
    ] {
        assert_eq!(fa[name], fb[name], "{name}");
    }
    assert!(fb.contains_key("tower/tower_000.obj") && !fa.contains_key("tower/tower_000.obj"));
    assert_ne!(fa["bed/bed_000.obj"], fa["bed/bed_001.obj"]);
    // The same object from the stand-alone entry point.
    let (mesh, _) = category_object(9, Category::Bed, 1);
    let text = String::from_utf8(fa["bed/bed_001.obj"].clone()).unwrap();
    assert_eq!(super::tests::parse_obj(&text), mesh);

    let dup = write_split(
        &a,
        &[count(Category::Bed, 1, 0), count(Category::Bed, 1, 0)],
        9,
    );
    assert!(matches!(dup, Err(SplitError::Duplicate(Category::Bed))));
}
