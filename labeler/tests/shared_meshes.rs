//! Labels on real meshes from `../shared/meshes` (pybullet's data). Skipped, saying so, where
//! `../shared` is absent (a user's fresh clone).

use glam::DVec3;
use std::path::PathBuf;
use uop_labeler::audit::AUDIT_BAND_DEG;
use uop_labeler::mass::MassSource;
use uop_labeler::{label_file, Params};

fn shared(rel: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/meshes")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/meshes/{rel} not present");
        None
    }
}

#[test]
fn mug_col_stands_on_its_bottom_on_the_tilted_table() {
    let Some(path) = shared("pybullet_data/objects/mug_col.obj") else {
        return;
    };
    let a = label_file(&path, &Params::default()).expect("labels");
    // Six closed convex parts that overlap: their union, not their sum.
    assert_eq!(a.mass_source, MassSource::UnionVoxels);
    let bottom = a
        .planes
        .iter()
        .find(|p| DVec3::from_array(p.normal).dot(-DVec3::Z) > 0.9998)
        .expect("bottom plane");
    assert!(bottom.stable, "{bottom:?}");
    assert!(bottom.tilt_margin_deg > 10.0);
    for t in &bottom.tilt_trials {
        assert!(t.slide_m < 1e-3, "{t:?}");
    }
}

#[test]
fn nan_mesh_is_rejected_with_its_name() {
    let Some(path) = shared("pybullet_data/random_urdfs/168/168.obj") else {
        return;
    };
    let e = label_file(&path, &Params::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("168.obj") && msg.contains("not finite"),
        "{msg}"
    );
}

#[test]
fn converted_twins_get_the_same_stable_planes() {
    // The same object written by another program (already scaled by 0.015) must label the same.
    for (twin, obj) in [
        (
            "converted/rnd_002.off",
            "pybullet_data/random_urdfs/002/002.obj",
        ),
        (
            "converted/rnd_004.glb",
            "pybullet_data/random_urdfs/004/004.obj",
        ),
        (
            "converted/mug_col.ascii.stl",
            "pybullet_data/objects/mug_col.obj",
        ),
    ] {
        let (Some(t), Some(o)) = (shared(twin), shared(obj)) else {
            return;
        };
        let a = label_file(&t, &Params::default()).expect("twin labels");
        let b = label_file(&o, &Params::default()).expect("obj labels");
        let normals = |x: &uop_labeler::Annotation| -> Vec<DVec3> {
            x.planes
                .iter()
                .filter(|p| p.stable)
                .map(|p| DVec3::from_array(p.normal))
                .collect()
        };
        let (na, nb) = (normals(&a), normals(&b));
        // Every stable plane of one has a twin within 2° in the other, unless it is marginal:
        // its rocking-aware margin within the audit band of the tilt (random_urdfs/004 has a
        // plane that rocks 1.91° of the 2° allowance, 11.5°).
        for (x, y, yann) in [(&na, &nb, &b), (&nb, &na, &a)] {
            for n in x.iter() {
                let matched = y.iter().any(|m| m.dot(*n) > 2f64.to_radians().cos());
                let marginal = yann.planes.iter().any(|p| {
                    DVec3::from_array(p.normal).dot(*n) > 2f64.to_radians().cos()
                        && (p.rocking_margin_deg - 10.0).abs() <= AUDIT_BAND_DEG
                });
                assert!(matched || marginal, "{twin}: plane {n:?} has no twin");
            }
        }
    }
}

#[test]
fn random_urdfs_label_without_error() {
    let Some(dir) = shared("pybullet_data/random_urdfs") else {
        return;
    };
    for i in [0, 17, 42, 99, 149] {
        let path = dir.join(format!("{i:03}/{i:03}.obj"));
        let a = label_file(&path, &Params::default()).expect("labels");
        assert_eq!(a.drops.total, 512);
        assert!(a.mass_source == MassSource::UnionVoxels || a.mass_source == MassSource::Volume);
        for p in &a.planes {
            let n = DVec3::from_array(p.normal);
            assert!((n.length() - 1.0).abs() < 1e-9);
            // A facet whose analytic margin clears the tilt must hold in simulation.
            if p.tilt_margin_deg > 11.5 {
                assert!(p.stable, "{}: {p:?}", path.display());
            }
            // The reverse can differ on real meshes: an object may rock onto a near-coplanar
            // neighbouring facet and stop there, within the allowed turn, which the single-facet
            // margin does not see. Then every trial must have turned only that little.
            if p.stable && p.tilt_margin_deg < 8.5 {
                for t in &p.tilt_trials {
                    assert!(t.rotation_deg < 2.0, "{}: {t:?}", path.display());
                }
            }
        }
    }
}

/// The plane of `a` closest to `normal` (within 3°).
fn plane_near(a: &uop_labeler::Annotation, normal: [f64; 3]) -> &uop_labeler::annotate::Plane {
    let n = DVec3::from(normal).normalize();
    a.planes
        .iter()
        .find(|p| DVec3::from(p.normal).angle_between(n).to_degrees() < 3.0)
        .unwrap_or_else(|| panic!("{}: no plane near {normal:?}: {:#?}", a.mesh, a.planes))
}

#[test]
fn shared_meshes_whose_single_facet_margins_mislead_are_explained_by_the_rocking() {
    use uop_labeler::audit::{audit, Reason};
    let params = Params::default();
    // (mesh, a held plane's normal, its single-facet margin): the examples.
    let cases = [
        ("001", [0.035, -0.001, -0.999], 5.7),
        ("001", [-0.018, 0.0, 1.0], 0.7),
        ("005", [-0.015, 0.001, -1.0], -68.1),
        ("051", [-1.0, -0.01, 0.006], -54.0),
        ("057", [0.066, 0.014, -0.998], -58.5),
    ];
    let mut labelled = std::collections::BTreeMap::new();
    for (mesh, normal, single) in cases {
        let Some(path) = shared(&format!("pybullet_data/random_urdfs/{mesh}/{mesh}.obj")) else {
            return;
        };
        let a = labelled
            .entry(mesh)
            .or_insert_with(|| label_file(&path, &params).expect("labels"));
        let p = plane_near(a, normal);
        assert!((p.tilt_margin_deg - single).abs() < 0.2, "{mesh}: {p:?}");
        // The simulation holds it, and so does the rolled hull, by far more than the band:
        // the object rocks onto a near-coplanar facet within the allowance and stays there.
        assert!(p.stable && p.rocking_stable, "{mesh}: {p:?}");
        assert!(p.rocking_margin_deg > 12.0, "{mesh}: {p:?}");
        let rot = p.rocking_rotation_deg.expect("rests");
        assert!(rot < 2.0, "{mesh}: {p:?}");
        let rest = DVec3::from(p.rocking_rest_normal.expect("rests"));
        assert!(
            rest.angle_between(DVec3::from(p.normal)).to_degrees() < 2.0,
            "{mesh}: {p:?}"
        );
    }
    // 005's plane that rocks 1.2° at rest (2.09° in flight) is held now that the allowance is
    // judged at the end of the trial.
    let p = plane_near(&labelled["005"], [0.907, 0.421, -0.019]);
    assert!(p.stable && p.rocking_stable, "{p:?}");
    // The audit lists nothing on these four. 057's top face, which the rolled hull holds up to
    // 45°, never came to rest in one trial while the contacts were re-chosen every step
    // (`never_settled`); the tilt trials now hold their contacts (README).
    let listed: Vec<(&str, Reason)> = labelled
        .iter()
        .flat_map(|(m, a)| audit(a).into_iter().map(move |d| (*m, d.reason)))
        .collect();
    assert!(listed.is_empty(), "{listed:?}");
}
