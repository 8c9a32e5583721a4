//! A mesh read straight from the object store its catalog was listed from, with the presigned
//! GET URL the lease carries (`CatalogObject.url`), so that the coordinator never carries it.
//!
//! What is read must be what the catalog listed: never more than the listed size is taken, the
//! size must be the listed one, and a plain (non-multipart) ETag, the MD5 of the object's
//! bytes, must be the MD5 of the bytes read. The ETag also goes as `If-Match`, so a store that
//! holds another version says so (412) before sending it. An object that fails any of these was
//! overwritten after the listing: it fails as `changed`, and no label is made from bytes the
//! catalog does not describe.

use std::time::Duration;

/// How reading one object's URL ended.
#[derive(Debug, PartialEq, Eq)]
pub enum Read {
    /// The listed object's bytes, checked.
    Bytes(Vec<u8>),
    /// The store refused the URL (403: expired, or its signature no longer holds): a fresh
    /// one from the coordinator may do.
    Refused(String),
    /// The object is not what the catalog listed (size, MD5, or the store's 412).
    Changed(String),
    /// The object is gone (404).
    Missing(String),
    /// The store could not be read now (no connection, 5xx, a stall): worth trying again.
    Transient(String),
    /// Any other answer: the store does not take this request, which no retry changes.
    Failed(String),
}

/// The MD5 an ETag of a plain upload spells (`"<32 hex digits>"`), if it is one.
fn etag_md5(etag: &str) -> Option<[u8; 16]> {
    let hex_part = etag.trim_matches('"');
    let mut md5 = [0u8; 16];
    hex::decode_to_slice(hex_part, &mut md5).ok()?;
    Some(md5)
}

/// GETs `url`, the mesh `rel_path` listed with `size` bytes and `etag` (empty: none), giving
/// up on a body that sends nothing for `stall`.
pub async fn read(
    http: &reqwest::Client,
    url: &str,
    rel_path: &str,
    size: u64,
    etag: &str,
    stall: Duration,
) -> Read {
    let mut req = http.get(url);
    if !etag.is_empty() {
        req = req.header(reqwest::header::IF_MATCH, etag);
    }
    let resp = match tokio::time::timeout(stall, req.send()).await {
        Err(_) => {
            return Read::Transient(format!(
                "{rel_path}: the store did not answer in {} s",
                stall.as_secs()
            ))
        }
        Ok(Err(e)) => {
            return Read::Transient(format!("{rel_path}: {}", uop_proto::rpc::error_chain(&e)))
        }
        Ok(Ok(r)) => r,
    };
    let status = resp.status();
    if !status.is_success() {
        // S3 says why in a short XML body (`<Code>AccessDenied</Code><Message>Request has
        // expired</Message>`): kept, cut, for the reason.
        let body = tokio::time::timeout(stall, resp.text())
            .await
            .ok()
            .and_then(Result::ok)
            .unwrap_or_default();
        let said = summary(&body);
        let why = format!("{rel_path}: the store answered {status}{said}");
        return match status.as_u16() {
            403 => Read::Refused(why),
            // Some S3-compatible stores answer an expired signature with 400.
            400 if body.contains("xpired") => Read::Refused(why),
            404 => Read::Missing(format!("{why} (gone since the catalog was listed)")),
            412 => Read::Changed(format!(
                "{rel_path}: overwritten since the catalog was listed (the store's ETag is no \
                 longer {etag}; 412 Precondition Failed)"
            )),
            408 | 429 | 500..=599 => Read::Transient(why),
            _ => Read::Failed(why),
        };
    }
    let mut resp = resp;
    // Never more than the listed size (and one byte to see there is more): a grown object is
    // told apart without being held whole.
    let mut body = Vec::with_capacity(size.min(64 << 20) as usize);
    loop {
        let chunk = match tokio::time::timeout(stall, resp.chunk()).await {
            Err(_) => {
                return Read::Transient(format!(
                    "{rel_path}: the store's body stalled (nothing for {} s after {} bytes)",
                    stall.as_secs(),
                    body.len()
                ))
            }
            Ok(Err(e)) => {
                return Read::Transient(format!("{rel_path}: {}", uop_proto::rpc::error_chain(&e)))
            }
            Ok(Ok(None)) => break,
            Ok(Ok(Some(c))) => c,
        };
        body.extend_from_slice(&chunk);
        if body.len() as u64 > size {
            return Read::Changed(format!(
                "{rel_path}: overwritten since the catalog was listed (larger than the {size} \
                 bytes listed)"
            ));
        }
    }
    if body.len() as u64 != size {
        return Read::Changed(format!(
            "{rel_path}: overwritten since the catalog was listed ({} bytes, {size} listed)",
            body.len()
        ));
    }
    if let Some(listed) = etag_md5(etag) {
        use md5::Digest;
        let read: [u8; 16] = md5::Md5::digest(&body).into();
        if read != listed {
            return Read::Changed(format!(
                "{rel_path}: overwritten since the catalog was listed (MD5 {} of the bytes \
                 read, {etag} listed)",
                hex::encode(read)
            ));
        }
    }
    Read::Bytes(body)
}

/// The gist of an S3 error body: its `<Code>` and `<Message>`, or its start.
fn summary(body: &str) -> String {
    let tag = |name: &str| {
        let open = format!("<{name}>");
        let start = body.find(&open)? + open.len();
        let end = body[start..].find('<')? + start;
        Some(body[start..end].trim().to_string())
    };
    match (tag("Code"), tag("Message")) {
        (Some(c), Some(m)) => format!(" ({c}: {m})"),
        (Some(c), None) => format!(" ({c})"),
        _ if body.trim().is_empty() => String::new(),
        _ => format!(" ({})", uop_proto::rpc::cap(body.trim(), 200)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read as _, Write};

    /// A one-request HTTP server on a free loopback port answering `answer` (status line,
    /// headers and body); returns its URL and the request it got.
    fn serve_once(answer: Vec<u8>) -> (String, std::thread::JoinHandle<String>) {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let url = format!(
            "http://{}/b/k.obj?X-Amz-Signature=x",
            l.local_addr().unwrap()
        );
        let got = std::thread::spawn(move || {
            let (mut s, _) = l.accept().unwrap();
            let mut req = Vec::new();
            let mut buf = [0u8; 4096];
            while !req.windows(4).any(|w| w == b"\r\n\r\n") {
                let n = s.read(&mut buf).unwrap();
                if n == 0 {
                    break;
                }
                req.extend_from_slice(&buf[..n]);
            }
            s.write_all(&answer).unwrap();
            String::from_utf8_lossy(&req).into_owned()
        });
        (url, got)
    }

    fn ok(body: &[u8]) -> Vec<u8> {
        let mut a = format!(
            "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
            body.len()
        )
        .into_bytes();
        a.extend_from_slice(body);
        a
    }

    fn answer(code: &str, body: &str) -> Vec<u8> {
        format!(
            "HTTP/1.1 {code}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        )
        .into_bytes()
    }

    const MESH: &[u8] = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";

    fn etag_of(bytes: &[u8]) -> String {
        use md5::Digest;
        format!("\"{}\"", hex::encode(md5::Md5::digest(bytes)))
    }

    async fn get(answer: Vec<u8>, size: u64, etag: &str) -> (Read, String) {
        let (url, got) = serve_once(answer);
        let http = reqwest::Client::new();
        let r = read(&http, &url, "k.obj", size, etag, Duration::from_secs(10)).await;
        (r, got.join().unwrap())
    }

    #[tokio::test]
    async fn the_listed_bytes_are_taken_and_the_etag_is_sent_as_if_match() {
        let etag = etag_of(MESH);
        let (r, req) = get(ok(MESH), MESH.len() as u64, &etag).await;
        assert_eq!(r, Read::Bytes(MESH.to_vec()));
        let req = req.to_ascii_lowercase();
        assert!(req.contains(&format!("if-match: {etag}")), "{req}");
        // A multipart ETag is no MD5 of the bytes: the size and the store's If-Match decide.
        let (r, _) = get(ok(MESH), MESH.len() as u64, "\"0123-2\"").await;
        assert_eq!(r, Read::Bytes(MESH.to_vec()));
    }

    #[tokio::test]
    async fn an_object_overwritten_since_the_listing_is_changed_not_read() {
        let etag = etag_of(MESH);
        let n = MESH.len() as u64;
        // The same size, other bytes: only the MD5 shows it.
        let mut other = MESH.to_vec();
        other[2] = b'9';
        let (r, _) = get(ok(&other), n, &etag).await;
        assert!(matches!(&r, Read::Changed(w) if w.contains("MD5")), "{r:?}");
        let (r, _) = get(ok(&MESH[..10]), n, &etag).await;
        assert!(
            matches!(&r, Read::Changed(w) if w.contains("10 bytes")),
            "{r:?}"
        );
        let mut longer = MESH.to_vec();
        longer.extend_from_slice(b"v 2 2 2\n");
        let (r, _) = get(ok(&longer), n, &etag).await;
        assert!(
            matches!(&r, Read::Changed(w) if w.contains("larger")),
            "{r:?}"
        );
        let (r, _) = get(answer("412 Precondition Failed", ""), n, &etag).await;
        assert!(matches!(&r, Read::Changed(w) if w.contains("412")), "{r:?}");
    }

    #[tokio::test]
    async fn refusals_missing_objects_and_store_trouble_are_told_apart() {
        let expired =
            "<Error><Code>AccessDenied</Code><Message>Request has expired</Message></Error>";
        let (r, _) = get(answer("403 Forbidden", expired), 3, "").await;
        assert!(
            matches!(&r, Read::Refused(w) if w.contains("AccessDenied: Request has expired")),
            "{r:?}"
        );
        let (r, _) = get(
            answer("404 Not Found", "<Error><Code>NoSuchKey</Code></Error>"),
            3,
            "",
        )
        .await;
        assert!(
            matches!(&r, Read::Missing(w) if w.contains("NoSuchKey")),
            "{r:?}"
        );
        let (r, _) = get(answer("503 Slow Down", ""), 3, "").await;
        assert!(matches!(r, Read::Transient(_)), "{r:?}");
        let (r, _) = get(answer("405 Method Not Allowed", ""), 3, "").await;
        assert!(matches!(r, Read::Failed(_)), "{r:?}");
        // Nobody listening.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let http = reqwest::Client::new();
        let url = format!("http://127.0.0.1:{port}/b/k.obj");
        let r = read(&http, &url, "k.obj", 3, "", Duration::from_secs(5)).await;
        assert!(matches!(r, Read::Transient(_)), "{r:?}");
    }
}
