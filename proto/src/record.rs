//! One object as a dataset shard stores it, shared by the crate that produces records (the
//! labeler) and the crate that writes and reads shards (the dataset), which do not depend on
//! each other.

use crate::dataset::v1::{ObjectAnnotation, PartialView, SurfaceCloud};
use crate::farm::v1::LabelAudit;
use serde::Serialize;

/// One object as stored in a shard: its annotation, labelled surface cloud and partial views.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct ObjectRecord {
    /// Catalog identity, mass properties and the candidate planes with their verdicts.
    pub annotation: ObjectAnnotation,
    /// The labelled surface point cloud.
    pub surface: SurfaceCloud,
    /// The labelled single-view point clouds, `view_index` 0, 1, … in order.
    pub views: Vec<PartialView>,
    /// The label-fidelity audit of the object, counted by the labeler where it made the labels
    /// (`uop_labeler::audit`). Not stored per object: the shard writer adds it into the shard's
    /// metadata, so a record read back from a shard has `None`, as does one made elsewhere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub audit: Option<LabelAudit>,
}

impl ObjectRecord {
    /// The object's catalog id (the annotation's; surface and views carry the same).
    pub fn object_id(&self) -> &str {
        &self.annotation.object_id
    }
}
