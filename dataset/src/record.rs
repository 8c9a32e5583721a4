use crate::reader::raw::FormatError;
use crate::SHARD_FORMAT;
use serde::Serialize;
use std::collections::BTreeMap;
use uop_proto::farm::v1::LabelAudit;
/// One object as stored in a shard; defined in `uop-proto`, which the labeler shares.
pub use uop_proto::ObjectRecord;

/// Tolerance on unit lengths of normals and quaternions.
const UNIT_TOLERANCE: f64 = 1e-6;

fn check_unit(what: &str, v: &[f64], want_len: usize, out: &mut Vec<String>) {
    if v.len() != want_len {
        out.push(format!(
            "{what} has {} values, expected {want_len}",
            v.len()
        ));
        return;
    }
    if v.iter().any(|x| !x.is_finite()) {
        out.push(format!("{what} is not finite"));
        return;
    }
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > UNIT_TOLERANCE {
        out.push(format!(
            "{what} has length {norm}, expected 1 within {UNIT_TOLERANCE}"
        ));
    }
}

fn check_finite_len(what: &str, v: &[f64], want_len: usize, out: &mut Vec<String>) {
    if v.len() != want_len {
        out.push(format!(
            "{what} has {} values, expected {want_len}",
            v.len()
        ));
    } else if v.iter().any(|x| !x.is_finite()) {
        out.push(format!("{what} is not finite"));
    }
}

/// Checks the per-point labels of a cloud against the planes: lengths, ranges, and the rule that
/// a point's instance is the first stable plane whose support region (mask bit) holds it.
fn check_labels(
    what: &str,
    points: &[f32],
    instance: &[i32],
    stable: &[bool],
    plane_mask: &[u64],
    planes_stable: &[bool],
    out: &mut Vec<String>,
) -> usize {
    if !points.len().is_multiple_of(3) {
        out.push(format!(
            "{what}: {} coordinates is not a multiple of 3",
            points.len()
        ));
        return 0;
    }
    let n = points.len() / 3;
    if let Some(i) = points.iter().position(|x| !x.is_finite()) {
        out.push(format!("{what}: point {} is not finite", i / 3));
    }
    for (name, len) in [
        ("instance", instance.len()),
        ("stable", stable.len()),
        ("plane_mask", plane_mask.len()),
    ] {
        if len != n {
            out.push(format!("{what}: {name} has {len} entries for {n} points"));
            return n;
        }
    }
    let num_planes = planes_stable.len();
    let valid_bits = if num_planes >= 64 {
        u64::MAX
    } else {
        (1u64 << num_planes) - 1
    };
    // Report the first offending point of each kind: one broken labeller would otherwise flood
    // the report with thousands of identical lines.
    let mut reported = [false; 5];
    let mut report = |kind: usize, msg: String, out: &mut Vec<String>| {
        if !reported[kind] {
            reported[kind] = true;
            out.push(msg);
        }
    };
    for i in 0..n {
        let inst = instance[i];
        let mask = plane_mask[i];
        if inst < -1 || inst >= num_planes as i32 {
            report(
                0,
                format!("{what}: point {i} has instance {inst}, outside -1..{num_planes}"),
                out,
            );
        }
        if mask & !valid_bits != 0 {
            report(
                1,
                format!("{what}: point {i} has plane_mask {mask:#x} with bits beyond {num_planes} planes"),
                out,
            );
        }
        if stable[i] != (inst >= 0) {
            report(
                2,
                format!(
                    "{what}: point {i} has stable={} but instance {inst}",
                    stable[i]
                ),
                out,
            );
        }
        let first_stable = (0..num_planes.min(64))
            .find(|&k| planes_stable[k] && mask & (1u64 << k) != 0)
            .map_or(-1, |k| k as i32);
        // Masks hold planes 0..64 only, so beyond that only "no representable stable plane
        // holds it" can be checked.
        let consistent = if inst >= 64 {
            first_stable == -1
        } else {
            inst == first_stable
        };
        if inst >= -1 && inst < num_planes as i32 && !consistent {
            report(
                3,
                format!(
                    "{what}: point {i} has instance {inst} but its first stable supporting plane is {first_stable}"
                ),
                out,
            );
        }
    }
    n
}

/// Label sanity of one record, as `verify` and the writer apply it: unit normals, array lengths,
/// finite values, instance and mask ranges, stable flags consistent with instances, counts
/// consistent with the annotation. Empty when the record is sound.
pub fn check_record(r: &ObjectRecord) -> Vec<String> {
    let mut out = Vec::new();
    let a = &r.annotation;
    if a.object_id.is_empty() {
        out.push("object_id is empty".into());
    }
    if !(a.scale.is_finite() && a.scale > 0.0) {
        out.push(format!("scale {} is not a positive number", a.scale));
    }
    check_finite_len("bbox_center", &a.bbox_center, 3, &mut out);
    check_finite_len("bbox_size", &a.bbox_size, 3, &mut out);
    check_finite_len("center_of_mass", &a.center_of_mass, 3, &mut out);
    check_finite_len("inertia", &a.inertia, 9, &mut out);
    if crate::MassSource::try_from(a.mass_source).is_err() {
        out.push(format!(
            "mass_source {} is not a known value",
            a.mass_source
        ));
    }
    if let Some(d) = &a.drops {
        if d.settled + d.unsettled != d.total {
            out.push(format!(
                "drops: settled {} + unsettled {} != total {}",
                d.settled, d.unsettled, d.total
            ));
        }
    }
    for (k, p) in a.planes.iter().enumerate() {
        check_unit(&format!("plane {k} normal"), &p.normal, 3, &mut out);
        if !p.weakest_direction.is_empty() {
            check_finite_len(
                &format!("plane {k} weakest_direction"),
                &p.weakest_direction,
                3,
                &mut out,
            );
        }
    }
    let planes_stable: Vec<bool> = a.planes.iter().map(|p| p.stable).collect();

    if r.surface.object_id != a.object_id {
        out.push(format!(
            "surface cloud belongs to {:?}",
            r.surface.object_id
        ));
    }
    let s = &r.surface;
    let n = check_labels(
        "surface",
        &s.points,
        &s.instance,
        &s.stable,
        &s.plane_mask,
        &planes_stable,
        &mut out,
    );
    if n != a.num_surface_points as usize {
        out.push(format!(
            "surface has {n} points, annotation says {}",
            a.num_surface_points
        ));
    }
    if !s.normals.is_empty() && s.normals.len() != s.points.len() {
        out.push(format!(
            "surface has {} normal values for {} point values",
            s.normals.len(),
            s.points.len()
        ));
    }
    if s.normals.iter().any(|x| !x.is_finite()) {
        out.push("surface normals are not finite".into());
    }

    if r.views.len() != a.num_views as usize {
        out.push(format!(
            "{} views, annotation says {}",
            r.views.len(),
            a.num_views
        ));
    }
    for (i, v) in r.views.iter().enumerate() {
        let what = format!("view {i}");
        if v.object_id != a.object_id {
            out.push(format!("{what} belongs to {:?}", v.object_id));
        }
        if v.view_index as usize != i {
            out.push(format!("{what} has view_index {}", v.view_index));
        }
        let n = check_labels(
            &what,
            &v.points,
            &v.instance,
            &v.stable,
            &v.plane_mask,
            &planes_stable,
            &mut out,
        );
        if n > 0 && v.unique_points == 0 {
            out.push(format!("{what}: {n} points but unique_points is 0"));
        }
        match &v.camera_pose {
            Some(pose) => {
                check_finite_len(
                    &format!("{what} camera position"),
                    &pose.position,
                    3,
                    &mut out,
                );
                check_unit(
                    &format!("{what} camera orientation"),
                    &pose.orientation,
                    4,
                    &mut out,
                );
            }
            None => out.push(format!("{what} has no camera pose")),
        }
        if v.intrinsics.is_none() {
            out.push(format!("{what} has no intrinsics"));
        }
    }
    out
}

/// The `uop.shard` metadata record of a shard, written when the shard is finished.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct ShardMetadata {
    /// [`SHARD_FORMAT`](crate::SHARD_FORMAT) when written by this version.
    pub format: String,
    /// Version of the program that wrote the shard.
    pub generator_version: String,
    /// The shard's index in the run.
    pub shard_index: u64,
    /// The labelling parameters, as JSON.
    pub params_json: String,
    /// Hash of those parameters.
    pub params_sha256: String,
    /// The labelling seed.
    pub seed: u64,
    /// Objects in the shard.
    pub objects: u64,
    /// Partial views over all objects.
    pub views: u64,
    /// Candidate planes over all objects.
    pub planes: u64,
    /// Planes that held on the tilted table.
    pub stable_planes: u64,
    /// Surface samples over all objects.
    pub surface_points: u64,
    /// Object ids in the order they were written (object `k` logs at `k` seconds).
    pub object_ids: Vec<String>,
    /// Objects per source.
    pub sources: BTreeMap<String, u64>,
    /// The label-fidelity audit summed over the objects that carried one (the labeler counts it
    /// per object, `uop_labeler::audit`); `None` in shards written before it existed or whose
    /// records carry none.
    pub audit: Option<LabelAudit>,
}

impl ShardMetadata {
    pub(crate) fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("format".into(), self.format.clone());
        m.insert("generator_version".into(), self.generator_version.clone());
        m.insert("shard_index".into(), self.shard_index.to_string());
        m.insert("params_json".into(), self.params_json.clone());
        m.insert("params_sha256".into(), self.params_sha256.clone());
        m.insert("seed".into(), self.seed.to_string());
        m.insert("objects".into(), self.objects.to_string());
        m.insert("views".into(), self.views.to_string());
        m.insert("planes".into(), self.planes.to_string());
        m.insert("stable_planes".into(), self.stable_planes.to_string());
        m.insert("surface_points".into(), self.surface_points.to_string());
        // Serialising strings and string maps cannot fail.
        m.insert(
            "object_ids".into(),
            serde_json::to_string(&self.object_ids).unwrap_or_default(),
        );
        m.insert(
            "sources".into(),
            serde_json::to_string(&self.sources).unwrap_or_default(),
        );
        if let Some(a) = &self.audit {
            m.insert("audit".into(), serde_json::to_string(a).unwrap_or_default());
        }
        m
    }

    pub(crate) fn from_map(m: &BTreeMap<String, String>) -> Result<Self, FormatError> {
        let get = |k: &str| {
            m.get(k)
                .ok_or_else(|| FormatError::MetadataMissing(k.to_string()))
        };
        let num = |k: &str| -> Result<u64, FormatError> {
            get(k)?
                .parse()
                .map_err(|_| FormatError::MetadataNotNumber(k.to_string()))
        };
        let format = get("format")?.clone();
        if format != SHARD_FORMAT {
            return Err(FormatError::UnknownFormat(format));
        }
        Ok(ShardMetadata {
            format,
            generator_version: get("generator_version")?.clone(),
            shard_index: num("shard_index")?,
            params_json: get("params_json")?.clone(),
            params_sha256: get("params_sha256")?.clone(),
            seed: num("seed")?,
            objects: num("objects")?,
            views: num("views")?,
            planes: num("planes")?,
            stable_planes: num("stable_planes")?,
            surface_points: num("surface_points")?,
            object_ids: serde_json::from_str(get("object_ids")?).map_err(|source| {
                FormatError::MetadataJson {
                    key: "object_ids",
                    source,
                }
            })?,
            sources: serde_json::from_str(get("sources")?).map_err(|source| {
                FormatError::MetadataJson {
                    key: "sources",
                    source,
                }
            })?,
            audit: m
                .get("audit")
                .map(|a| {
                    serde_json::from_str(a).map_err(|source| FormatError::MetadataJson {
                        key: "audit",
                        source,
                    })
                })
                .transpose()?,
        })
    }
}
