//! What both ends of the farm's gRPC link (coordinator and worker) share besides the generated
//! service: the message-size limit, how a failed call is put into words, and the names of the
//! failure kinds.

use crate::farm::v1::FailureKind;
use std::error::Error;

/// Largest gRPC message either end accepts or sends (256 MiB): a lease's object list and a
/// status with many failures stay far below it, and tonic's 4 MiB default would not.
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;

/// Longest worker name the coordinator keeps (bytes); a longer one is cut.
pub const MAX_NAME_BYTES: usize = 256;

/// Longest failure or fault reason either end keeps or sends (bytes); a longer one is cut.
pub const MAX_REASON_BYTES: usize = 1024;

/// `s` cut to at most `max` bytes on a character boundary, with `…` marking the cut, so a
/// runaway name or error message cannot grow a status or a job state without bound.
pub fn cap(s: &str, max: usize) -> String {
    if s.len() <= max {
        return s.to_string();
    }
    const MARK: &str = "…";
    let mut end = max.saturating_sub(MARK.len());
    while end > 0 && !s.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}{MARK}", &s[..end])
}

/// `first`, then every cause under `source` not already part of the text, joined by `": "`.
fn chain(first: String, source: Option<&(dyn Error + 'static)>) -> String {
    let mut out = first;
    let mut cur = source;
    while let Some(e) = cur {
        let m = e.to_string();
        if !out.contains(&m) {
            out.push_str(": ");
            out.push_str(&m);
        }
        cur = e.source();
    }
    out
}

/// An error and its causes on one line. Transport and TLS errors say little at the top ("transport
/// error"); rustls' reason sits several levels down.
pub fn error_chain(e: &dyn Error) -> String {
    chain(e.to_string(), e.source())
}

/// A failed call's message and the causes under it; unlike [`error_chain`] it starts from the
/// message, not from the status' debug-like `Display` (code, message, details, metadata).
pub fn status_chain(s: &tonic::Status) -> String {
    chain(s.message().to_string(), Error::source(s))
}

/// The metadata key of a refusal's kind: a refusal the other end must act on in its own way
/// carries it, so it is told apart by a value, not by the words of its message.
pub const REFUSAL_KEY: &str = "uop-refusal";

/// A refusal of the coordinator that is not about the call's shard but about the worker that
/// made it. It travels as `FAILED_PRECONDITION` (what an older worker treats as "drop the
/// shard") with [`REFUSAL_KEY`] set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// A completion named a shard that the coordinator does not find at the shard's location
    /// in the job's output (or named another location): the worker published into an output
    /// that is not the coordinator's (an unshared volume, another bucket or endpoint). The
    /// coordinator has already given the lease back as a fault of the worker, with no attempt
    /// counted against the shard.
    NotInOutput,
    /// A FetchMesh for a catalog in an object store: the coordinator does not carry those
    /// meshes; the lease's presigned URLs (`CatalogObject.url`) are where the worker reads them.
    ReadFromStore,
}

impl Refusal {
    /// The value of [`REFUSAL_KEY`] for this refusal.
    pub fn as_str(self) -> &'static str {
        match self {
            Refusal::NotInOutput => "not-in-output",
            Refusal::ReadFromStore => "read-from-store",
        }
    }

    /// A `FAILED_PRECONDITION` status with `message` that carries this refusal.
    pub fn status(self, message: impl Into<String>) -> tonic::Status {
        let mut s = tonic::Status::failed_precondition(message);
        s.metadata_mut().insert(
            REFUSAL_KEY,
            tonic::metadata::MetadataValue::from_static(self.as_str()),
        );
        s
    }

    /// The refusal a status carries, if any.
    pub fn of(s: &tonic::Status) -> Option<Refusal> {
        let v = s.metadata().get(REFUSAL_KEY)?.to_str().ok()?;
        if s.code() != tonic::Code::FailedPrecondition {
            return None;
        }
        [Refusal::NotInOutput, Refusal::ReadFromStore]
            .into_iter()
            .find(|r| r.as_str() == v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Layer(&'static str, Option<Box<Layer>>);
    impl std::fmt::Display for Layer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.0)
        }
    }
    impl Error for Layer {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            self.1.as_deref().map(|l| l as &(dyn Error + 'static))
        }
    }

    #[test]
    fn a_refusal_survives_as_metadata_and_nothing_else_reads_as_one() {
        let s = Refusal::NotInOutput.status("shard 3 is not in /data/out");
        assert_eq!(s.code(), tonic::Code::FailedPrecondition);
        assert_eq!(Refusal::of(&s), Some(Refusal::NotInOutput));
        let s = Refusal::ReadFromStore.status("read it from the store");
        assert_eq!(Refusal::of(&s), Some(Refusal::ReadFromStore));
        assert_eq!(Refusal::of(&tonic::Status::failed_precondition("x")), None);
        // The key on another code is not this refusal.
        let mut other = tonic::Status::not_found("x");
        other.metadata_mut().insert(
            REFUSAL_KEY,
            tonic::metadata::MetadataValue::from_static("not-in-output"),
        );
        assert_eq!(Refusal::of(&other), None);
    }

    #[test]
    fn cap_cuts_on_a_char_boundary_and_marks_the_cut() {
        assert_eq!(cap("short", 10), "short");
        let long = "é".repeat(100);
        let c = cap(&long, 11);
        assert!(c.len() <= 11, "{c}");
        assert!(c.ends_with('…') && c.starts_with("éééé"), "{c}");
        assert_eq!(
            cap(&"x".repeat(5 << 20), MAX_NAME_BYTES).len(),
            MAX_NAME_BYTES
        );
    }

    #[test]
    fn chain_lists_new_causes_once() {
        let e = Layer(
            "transport error",
            Some(Box::new(Layer(
                "transport error",
                Some(Box::new(Layer(
                    "invalid peer certificate: UnknownIssuer",
                    None,
                ))),
            ))),
        );
        assert_eq!(
            error_chain(&e),
            "transport error: invalid peer certificate: UnknownIssuer"
        );
        let s = tonic::Status::unavailable("connect failed");
        assert_eq!(status_chain(&s), "connect failed");
    }
}

impl FailureKind {
    /// The kind's name where people and files see it (the status, `failures.json`, the job
    /// state): the names the kinds had before they were an enum; unspecified is `""`.
    pub fn name(self) -> &'static str {
        match self {
            FailureKind::Unspecified => "",
            FailureKind::Mesh => "mesh",
            FailureKind::Missing => "missing",
            FailureKind::Unreadable => "unreadable",
            FailureKind::TooLarge => "too_large",
            FailureKind::Timeout => "timeout",
            FailureKind::Refused => "refused",
            FailureKind::Crashed => "crashed",
            FailureKind::Changed => "changed",
        }
    }

    /// The kind [`name`](Self::name) gives `name`, if any.
    pub fn from_name(name: &str) -> Option<Self> {
        [
            FailureKind::Unspecified,
            FailureKind::Mesh,
            FailureKind::Missing,
            FailureKind::Unreadable,
            FailureKind::TooLarge,
            FailureKind::Timeout,
            FailureKind::Refused,
            FailureKind::Crashed,
            FailureKind::Changed,
        ]
        .into_iter()
        .find(|k| k.name() == name)
    }

    /// What a failure of this kind counts as: an unspecified kind (an older worker's) is a bad
    /// mesh, the kind such workers mostly reported.
    pub fn counted(self) -> Self {
        match self {
            FailureKind::Unspecified => FailureKind::Mesh,
            k => k,
        }
    }
}

/// Serde of `ObjectFailure::kind` (an `i32` on the wire) by the kind's name, so the job state
/// keeps the JSON it had when the kind was a string. A name no kind has (only a worker could have
/// sent one, before the enum) and a number no kind has read as unspecified.
pub mod failure_kind_by_name {
    use super::FailureKind;
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes the kind's name.
    pub fn serialize<S: Serializer>(kind: &i32, s: S) -> Result<S::Ok, S::Error> {
        let kind = FailureKind::try_from(*kind).unwrap_or(FailureKind::Unspecified);
        s.serialize_str(kind.name())
    }

    /// Reads a kind's name.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<i32, D::Error> {
        let name = String::deserialize(d)?;
        Ok(FailureKind::from_name(&name).unwrap_or(FailureKind::Unspecified) as i32)
    }
}

#[cfg(test)]
mod failure_kind_tests {
    use super::*;
    use crate::farm::v1::ObjectFailure;

    #[test]
    fn kinds_round_trip_by_name_and_read_the_json_of_string_kinds() {
        for k in 0..7 {
            let kind = FailureKind::try_from(k).unwrap();
            assert_eq!(FailureKind::from_name(kind.name()), Some(kind));
        }
        // The job state as coordinators wrote it when the kind was a string.
        let old = r#"{"object_id":"a","rel_path":"a.obj","reason":"no faces","kind":"too_large"}"#;
        let f: ObjectFailure = serde_json::from_str(old).unwrap();
        assert_eq!(f.kind(), FailureKind::TooLarge);
        assert_eq!(serde_json::to_string(&f).unwrap(), old);
        let empty = r#"{"object_id":"a","rel_path":"a.obj","reason":"r","kind":""}"#;
        let f: ObjectFailure = serde_json::from_str(empty).unwrap();
        assert_eq!(f.kind(), FailureKind::Unspecified);
        assert_eq!(f.kind().counted(), FailureKind::Mesh);
        let odd = r#"{"object_id":"a","rel_path":"a.obj","reason":"r","kind":"gremlins"}"#;
        let f: ObjectFailure = serde_json::from_str(odd).unwrap();
        assert_eq!(f.kind(), FailureKind::Unspecified);
    }
}
