//! Reading objects straight from a directory of MCAP shards, and choosing the split.

use std::collections::HashSet;
use std::path::Path;

use uop_dataset::{ObjectRecord, Split, SplitConfig};

use super::cloud::{Cloud, ObjectData};
use crate::TrainerError;

fn to_points(flat: &[f32]) -> Vec<[f32; 3]> {
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

fn cloud(points: &[f32], stable: &[bool], instance: &[i32]) -> Option<Cloud> {
    let n = points.len() / 3;
    (points.len() == 3 * n && stable.len() == n && instance.len() == n).then(|| Cloud {
        points: to_points(points),
        stable: stable.to_vec(),
        instance: instance.to_vec(),
    })
}

/// A record whose per-point arrays (points, stable flags, instance ids) disagree in length, so
/// it cannot be training data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum MismatchedArrays {
    /// The full-surface cloud's arrays.
    #[error("surface arrays of different lengths")]
    Surface,
    /// A single-view cloud's arrays.
    #[error("view arrays of different lengths")]
    View,
}

/// An object's record as training data, or which of its clouds has arrays that disagree.
pub fn object_data(r: &ObjectRecord) -> Result<ObjectData, MismatchedArrays> {
    let s = &r.surface;
    let surface = cloud(&s.points, &s.stable, &s.instance).ok_or(MismatchedArrays::Surface)?;
    let surface_normals = if s.normals.len() == s.points.len() {
        to_points(&s.normals)
    } else {
        Vec::new()
    };
    let views = r
        .views
        .iter()
        .filter(|v| !v.points.is_empty())
        .map(|v| cloud(&v.points, &v.stable, &v.instance).ok_or(MismatchedArrays::View))
        .collect::<Result<Vec<_>, _>>()?;
    let plane_normals = r
        .annotation
        .planes
        .iter()
        .map(|p| match p.normal.as_slice() {
            [x, y, z] => [*x, *y, *z],
            _ => [0.0; 3],
        })
        .collect();
    Ok(ObjectData {
        object_id: r.annotation.object_id.clone(),
        views,
        surface,
        surface_normals,
        plane_normals,
    })
}

/// Every readable object of every shard in `dir`. Damaged shards give what they hold, with a
/// warning; a directory without any object is an error.
pub fn load_dir(dir: &Path) -> Result<Vec<ObjectData>, TrainerError> {
    let paths = uop_dataset::shard_paths(dir)?;
    if paths.is_empty() {
        return Err(TrainerError::NoData(format!(
            "no *.mcap shards in {}",
            dir.display()
        )));
    }
    let mut out = Vec::new();
    for (path, res) in uop_dataset::par_shards(&paths, |r| r.read_objects()) {
        let rec = match res {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!("skipping {}: {e}", path.display());
                continue;
            }
        };
        if let Some(e) = rec.error {
            tracing::warn!(
                "{}: {e}; using the {} whole objects",
                path.display(),
                rec.items.len()
            );
        }
        for r in &rec.items {
            match object_data(r) {
                Ok(o) => out.push(o),
                Err(why) => tracing::warn!("{}: object {}: {why}", path.display(), r.object_id()),
            }
        }
    }
    if out.is_empty() {
        return Err(TrainerError::NoData(format!(
            "the shards in {} hold no readable object",
            dir.display()
        )));
    }
    Ok(out)
}

/// Training and validation objects: `DIR/split.json` when present (written by
/// `uop dataset split`), otherwise the dataset's deterministic 8:2 split by object id.
/// Test objects are never used. With no validation object (tiny datasets) the training objects
/// validate, with a warning.
pub fn split_objects(
    dir: &Path,
    objects: Vec<ObjectData>,
) -> Result<(Vec<ObjectData>, Vec<ObjectData>), TrainerError> {
    let split_file = dir.join(uop_dataset::SPLIT_FILE);
    let split = if split_file.exists() {
        Split::load(&split_file)?
    } else {
        uop_dataset::split(
            objects.iter().map(|o| (o.object_id.as_str(), "")),
            &SplitConfig::default(),
        )?
    };
    let train_ids: HashSet<&str> = split.train.iter().map(String::as_str).collect();
    let val_ids: HashSet<&str> = split.validation.iter().map(String::as_str).collect();
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for o in objects {
        if train_ids.contains(o.object_id.as_str()) {
            train.push(o);
        } else if val_ids.contains(o.object_id.as_str()) {
            val.push(o);
        }
    }
    if train.is_empty() {
        return Err(TrainerError::NoData(format!(
            "no object of {} is in the training split",
            dir.display()
        )));
    }
    if val.is_empty() {
        tracing::warn!("no validation object; validating on the training objects");
        val = train.clone();
    }
    Ok((train, val))
}
