//! Protobuf schemas of the UOP-Sim dataset (`uop.dataset.v1`) and the Foxglove visualisation
//! messages (`foxglove`) that shards carry, with the generated Rust types and the encoded
//! `FileDescriptorSet` that MCAP files embed so any reader decodes them without this code.
//!
//! The `.proto` files live in `proto/proto/`; see `annotation.proto` for the frames and units.
//!
//! Besides the generated code it holds the little that crates which must not depend on each
//! other share: the [`ObjectRecord`] the labeler produces and the dataset writes, the mesh
//! extensions the catalog and the labeler agree on, and the settings of the farm's gRPC link.

/// Generated types of the `uop.dataset.v1` package.
pub mod dataset {
    pub mod v1 {
        include!(concat!(env!("OUT_DIR"), "/uop.dataset.v1.rs"));
    }
}

/// The coordinator ↔ worker gRPC API (`uop.farm.v1`), with tonic client and server.
pub mod farm {
    pub mod v1 {
        include!(concat!(env!("OUT_DIR"), "/uop.farm.v1.rs"));
    }
}

/// Generated types of the `foxglove` package (field numbers as in Foxglove's own schemas).
pub mod foxglove {
    include!(concat!(env!("OUT_DIR"), "/foxglove.rs"));
}

pub mod catalog;
pub mod record;
pub mod rpc;

pub use catalog::{is_mesh, MESH_EXTENSIONS};
pub use prost;
pub use prost_types;
pub use record::ObjectRecord;

use prost::Message;
use prost_types::{FileDescriptorProto, FileDescriptorSet};
use std::collections::HashMap;

/// Every `.proto` file of this crate and its imports (the Google well-known types included),
/// dependencies before dependants, with source info (comments) kept.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/file_descriptor_set.bin"));

/// The decoded [`FILE_DESCRIPTOR_SET`].
pub fn file_descriptor_set() -> FileDescriptorSet {
    // The bytes were produced by the build script from the same prost version; failing to decode
    // them would be a build defect, not a runtime condition.
    FileDescriptorSet::decode(FILE_DESCRIPTOR_SET)
        .expect("FILE_DESCRIPTOR_SET was encoded by this crate's build script")
}

fn defines(file: &FileDescriptorProto, full_name: &str) -> bool {
    let package = file.package();
    let local = if package.is_empty() {
        full_name
    } else {
        match full_name
            .strip_prefix(package)
            .and_then(|rest| rest.strip_prefix('.'))
        {
            Some(local) => local,
            None => return false,
        }
    };
    // Top-level name only: a nested type is reached through its enclosing message's file.
    let top = local.split('.').next().unwrap_or(local);
    file.message_type.iter().any(|m| m.name() == top)
        || file.enum_type.iter().any(|e| e.name() == top)
}

/// The encoded `FileDescriptorSet` an MCAP `protobuf` schema record needs for one message type:
/// the file that defines `full_name` (e.g. `"foxglove.PointCloud"`) and all its transitive
/// imports, dependencies first. `None` if no file of this crate defines it.
///
/// Comments (source info) are kept for this crate's own `uop/` files, which document units and
/// frames to readers without this code, and dropped for the Foxglove and Google files, which are
/// documented upstream and would otherwise triple the size of every shard's schemas.
pub fn message_schema(full_name: &str) -> Option<Vec<u8>> {
    let set = file_descriptor_set();
    let by_name: HashMap<&str, &FileDescriptorProto> =
        set.file.iter().map(|f| (f.name(), f)).collect();
    let root = set.file.iter().find(|f| defines(f, full_name))?;

    let mut ordered: Vec<FileDescriptorProto> = Vec::new();
    let mut seen: Vec<&str> = Vec::new();
    // Depth-first post-order gives dependencies before the files that import them, which is the
    // order protoc writes and the order strict pools (e.g. C++ DescriptorPool) need.
    fn visit<'a>(
        file: &'a FileDescriptorProto,
        by_name: &HashMap<&str, &'a FileDescriptorProto>,
        seen: &mut Vec<&'a str>,
        ordered: &mut Vec<FileDescriptorProto>,
    ) {
        if seen.contains(&file.name()) {
            return;
        }
        seen.push(file.name());
        for dep in &file.dependency {
            if let Some(d) = by_name.get(dep.as_str()) {
                visit(d, by_name, seen, ordered);
            }
        }
        let mut file = file.clone();
        if !file.name().starts_with("uop/") {
            file.source_code_info = None;
        }
        ordered.push(file);
    }
    visit(root, &by_name, &mut seen, &mut ordered);
    Some(FileDescriptorSet { file: ordered }.encode_to_vec())
}

/// [`message_schema`] for a generated type.
pub fn schema_of<T: prost::Name>() -> Vec<u8> {
    // Every generated type is defined in FILE_DESCRIPTOR_SET, so the lookup cannot miss.
    message_schema(&T::full_name()).expect("generated types are defined in FILE_DESCRIPTOR_SET")
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Name;

    fn files_of(bytes: &[u8]) -> Vec<String> {
        FileDescriptorSet::decode(bytes)
            .unwrap()
            .file
            .into_iter()
            .map(|f| f.name().to_string())
            .collect()
    }

    #[test]
    fn schema_holds_the_file_and_its_imports_dependencies_first() {
        let files = files_of(&schema_of::<foxglove::PointCloud>());
        assert_eq!(files.last().unwrap(), "foxglove/PointCloud.proto");
        for needed in [
            "foxglove/Pose.proto",
            "foxglove/Vector3.proto",
            "foxglove/Quaternion.proto",
            "foxglove/PackedElementField.proto",
            "google/protobuf/timestamp.proto",
        ] {
            assert!(files.iter().any(|f| f == needed), "{needed} missing");
        }
        let pose = files
            .iter()
            .position(|f| f == "foxglove/Pose.proto")
            .unwrap();
        let vec3 = files
            .iter()
            .position(|f| f == "foxglove/Vector3.proto")
            .unwrap();
        assert!(vec3 < pose);
        assert!(!files.iter().any(|f| f.contains("SceneEntity")));
    }

    #[test]
    fn dataset_schemas_are_self_contained() {
        assert_eq!(
            files_of(&schema_of::<dataset::v1::ObjectAnnotation>()),
            ["uop/dataset/v1/annotation.proto"]
        );
        assert_eq!(
            files_of(&schema_of::<dataset::v1::PartialView>()),
            ["uop/dataset/v1/view.proto"]
        );
        assert_eq!(
            dataset::v1::SurfaceCloud::full_name(),
            "uop.dataset.v1.SurfaceCloud"
        );
        assert!(message_schema("uop.dataset.v1.Nope").is_none());
        assert!(message_schema("foxglove.SceneUpdate").is_some());
    }

    #[test]
    fn foxglove_field_numbers_match_the_official_schemas() {
        use prost_types::field_descriptor_proto::Type;
        let set = file_descriptor_set();
        let field = |msg: &str, name: &str| -> (i32, Type) {
            for f in &set.file {
                for m in &f.message_type {
                    if format!("{}.{}", f.package(), m.name()) == msg {
                        let fd = m.field.iter().find(|fd| fd.name() == name).unwrap();
                        return (fd.number(), fd.r#type());
                    }
                }
            }
            panic!("{msg} not found")
        };
        assert_eq!(
            field("foxglove.PointCloud", "point_stride"),
            (4, Type::Fixed32)
        );
        assert_eq!(field("foxglove.PointCloud", "data"), (6, Type::Bytes));
        assert_eq!(
            field("foxglove.PackedElementField", "offset"),
            (2, Type::Fixed32)
        );
        assert_eq!(field("foxglove.SceneEntity", "arrows"), (7, Type::Message));
        assert_eq!(field("foxglove.SceneEntity", "models"), (14, Type::Message));
        assert_eq!(
            field("foxglove.SceneUpdate", "entities"),
            (2, Type::Message)
        );
        assert_eq!(
            field("foxglove.ArrowPrimitive", "color"),
            (6, Type::Message)
        );
        assert_eq!(
            field("foxglove.LinePrimitive", "indices"),
            (8, Type::Fixed32)
        );
    }
}
