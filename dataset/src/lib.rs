//! The UOP-Sim shard format: one MCAP file per shard holding, for every object, its
//! [`ObjectAnnotation`], labelled [`SurfaceCloud`] and [`PartialView`]s as protobuf messages whose
//! schemas are embedded, plus Foxglove visualisation topics; a manifest over a directory of shards;
//! verification; and deterministic train/validation splits.
//!
//! Layout of a shard (`dataset/README.md` has the full description):
//!
//! | topic | schema | per object |
//! |---|---|---|
//! | `/uop/annotation` | `uop.dataset.v1.ObjectAnnotation` | 1 |
//! | `/foxglove/planes` | `foxglove.SceneUpdate` | 1 |
//! | `/uop/surface` | `uop.dataset.v1.SurfaceCloud` | 1 |
//! | `/foxglove/surface` | `foxglove.PointCloud` | 1 |
//! | `/uop/view` | `uop.dataset.v1.PartialView` | `num_views` |
//!
//! Each object takes two zstd chunks (its annotation, then everything else), so a reader of
//! annotations decompresses only the small ones and a cut file loses at most the object being
//! written.

mod card;
mod error;
mod foxglove;
mod manifest;
pub mod ply;
mod reader;
mod record;
mod split;
mod verify;
mod writer;

pub use card::{render_card, CardInfo, CARD_FILE};
pub use error::{DatasetError, Result};
pub use manifest::{Manifest, ManifestTotals, MANIFEST_FORMAT};
pub use reader::{
    par_shards, read_annotations_dir, shard_paths, Annotations, Objects, Recovered, ShardReader,
    ShardResult,
};
pub use record::{check_record, ObjectRecord, ShardMetadata};
pub use split::{split, split_fraction, Split, SplitConfig, SPLIT_FILE};
/// What [`ShardWriter::finish`] returns and [`Manifest`] lists: the proto message, so the worker,
/// the coordinator and the manifest share one description of a shard.
pub use uop_proto::farm::v1::{LabelAudit, ShardSummary};
pub use verify::{verify, verify_dir, verify_shard, Problem};
pub use writer::{sha256_file, shard_file_name, ShardProvenance, ShardWriter};

pub use uop_proto;
pub use uop_proto::dataset::v1::{
    CameraIntrinsics, CameraPose, DropStats, MassSource, MeshStats, ObjectAnnotation, PartialView,
    Plane, SurfaceCloud, TiltTrial,
};

/// Topic of the [`ObjectAnnotation`] of each object.
pub const TOPIC_ANNOTATION: &str = "/uop/annotation";
/// Topic of each object's labelled [`SurfaceCloud`].
pub const TOPIC_SURFACE: &str = "/uop/surface";
/// Topic of each object's [`PartialView`]s.
pub const TOPIC_VIEW: &str = "/uop/view";
/// Topic of the surface cloud as a Foxglove `PointCloud`, for viewing.
pub const TOPIC_FOXGLOVE_SURFACE: &str = "/foxglove/surface";
/// Topic of the planes as a Foxglove `SceneUpdate`, for viewing.
pub const TOPIC_FOXGLOVE_PLANES: &str = "/foxglove/planes";
/// `frame_id` of every Foxglove message: the object frame of `annotation.proto`.
pub const FRAME_ID: &str = "object";
/// Name of the MCAP metadata record describing the shard.
pub const SHARD_METADATA_NAME: &str = "uop.shard";
/// Value of the `format` key of that record; bumped on incompatible layout changes.
pub const SHARD_FORMAT: &str = "uop-sim-shard/1";
/// Name of the manifest file in a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// Nanoseconds of log time per object: object `k` of a shard logs in `[k s, k+1 s)`.
pub const OBJECT_TIME_NS: u64 = 1_000_000_000;

/// The topics of a shard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// [`TOPIC_ANNOTATION`].
    Annotation,
    /// [`TOPIC_SURFACE`].
    Surface,
    /// [`TOPIC_VIEW`].
    View,
    /// [`TOPIC_FOXGLOVE_SURFACE`].
    FoxgloveSurface,
    /// [`TOPIC_FOXGLOVE_PLANES`].
    FoxglovePlanes,
}

impl Topic {
    /// Every topic, in the order an object's messages are written.
    pub const ALL: [Topic; 5] = [
        Topic::Annotation,
        Topic::FoxglovePlanes,
        Topic::Surface,
        Topic::FoxgloveSurface,
        Topic::View,
    ];

    /// The topic's MCAP name, e.g. `/uop/annotation`.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Annotation => TOPIC_ANNOTATION,
            Topic::Surface => TOPIC_SURFACE,
            Topic::View => TOPIC_VIEW,
            Topic::FoxgloveSurface => TOPIC_FOXGLOVE_SURFACE,
            Topic::FoxglovePlanes => TOPIC_FOXGLOVE_PLANES,
        }
    }

    /// The topic named `name`, if it is one of the shard's.
    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Full protobuf name of the topic's message type.
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::Annotation => "uop.dataset.v1.ObjectAnnotation",
            Topic::Surface => "uop.dataset.v1.SurfaceCloud",
            Topic::View => "uop.dataset.v1.PartialView",
            Topic::FoxgloveSurface => "foxglove.PointCloud",
            Topic::FoxglovePlanes => "foxglove.SceneUpdate",
        }
    }

    /// The fixed MCAP channel id the writer gives the topic. Part of the format, so a reader of a
    /// shard whose first chunk (holding the channel records) is damaged still knows the topics.
    pub fn channel_id(self) -> u16 {
        match self {
            Topic::Annotation => 1,
            Topic::FoxglovePlanes => 2,
            Topic::Surface => 3,
            Topic::FoxgloveSurface => 4,
            Topic::View => 5,
        }
    }

    pub(crate) fn from_channel_id(id: u16) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.channel_id() == id)
    }

    /// Offset of the topic's messages inside an object's second of log time (views add their
    /// index).
    pub(crate) fn time_offset(self) -> u64 {
        match self {
            Topic::Annotation => 0,
            Topic::FoxglovePlanes => 1,
            Topic::Surface => 2,
            Topic::FoxgloveSurface => 3,
            Topic::View => 4,
        }
    }
}
