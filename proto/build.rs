//! Compiles `proto/**/*.proto` with protox (pure Rust, so no system `protoc` is needed) and
//! generates the Rust types with prost-build from the resulting descriptor set.
//!
//! The descriptor set is compiled once and handed to the generator, rather than letting the
//! generator parse the files, so that the bytes embedded in shards and the generated code come
//! from the same compilation. tonic-prost-build generates the `uop.farm.v1` service stubs from
//! the same descriptor set.

use prost::Message;
use std::error::Error;
use std::path::{Path, PathBuf};

fn proto_files(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            proto_files(&path, out)?;
        } else if path.extension().is_some_and(|e| e == "proto") {
            out.push(path);
        }
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    let manifest_dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    let root = manifest_dir.join("proto");
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    println!("cargo:rerun-if-changed=proto");

    let mut files = Vec::new();
    proto_files(&root, &mut files)?;
    // Sorted so that the descriptor set's bytes do not depend on directory order.
    files.sort();
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
    }

    let fds = protox::Compiler::new([&root])?
        .include_imports(true)
        .include_source_info(true)
        .open_files(&files)?
        .file_descriptor_set();
    std::fs::write(out_dir.join("file_descriptor_set.bin"), fds.encode_to_vec())?;

    let mut config = prost_build::Config::new();
    config
        .enable_type_names()
        .type_attribute(".uop.dataset.v1", "#[derive(serde::Serialize)]")
        // The coordinator keeps object failures in its job state as they arrive on the wire.
        .type_attribute(
            ".uop.farm.v1.ObjectFailure",
            "#[derive(serde::Serialize, serde::Deserialize)]",
        )
        // A shard's summary is the manifest's entry and part of the coordinator's job state:
        // serde gives both their JSON, with the field names the manifest has always had.
        // `default` lets state written before a field existed load.
        .type_attribute(
            ".uop.farm.v1.ShardSummary",
            "#[derive(serde::Serialize, serde::Deserialize)] #[serde(default)]",
        )
        .field_attribute(
            ".uop.farm.v1.ShardSummary.audit",
            "#[serde(skip_serializing_if = \"Option::is_none\")]",
        )
        // The audit counts go into shard metadata, the manifest and the job state as JSON.
        .type_attribute(
            ".uop.farm.v1.LabelAudit",
            "#[derive(serde::Serialize, serde::Deserialize)] #[serde(default)]",
        )
        // ... with the kind by its name, as the job state held it when it was a string.
        .field_attribute(
            ".uop.farm.v1.ObjectFailure.kind",
            "#[serde(with = \"crate::rpc::failure_kind_by_name\")]",
        );
    // The farm service gets tonic client and server stubs; messages as above.
    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds_with_config(fds, config)?;
    Ok(())
}
