//! What both ends of the farm's gRPC link (coordinator and worker) share besides the generated
//! service: the message-size limit and how a failed call is put into words.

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
