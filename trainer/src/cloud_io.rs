//! Point clouds from files for `uop predict`: PLY (any encoding, `vertex` x/y/z of any numeric
//! type, through ply-rs) and PCD (ASCII and binary, fields x y z of type F 4 or F 8).

use std::path::Path;

use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Property};

/// Why a point-cloud file could not be read; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CloudFileError {
    /// The file could not be read at all.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The bytes are not a PLY file with a usable `vertex` element.
    #[error("{path}: not a readable PLY point cloud: {reason}")]
    Ply {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The bytes are not a PCD file with usable x, y, z fields.
    #[error("{path}: not a readable PCD point cloud: {reason}")]
    Pcd {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The extension is none of the cloud formats `uop predict` reads.
    #[error("{path}: unsupported cloud format (use .ply, .pcd or .mcap)")]
    Unsupported {
        /// The file.
        path: String,
    },
}

/// Reads the points of a `.ply` or `.pcd` file, chosen by extension.
pub fn read_cloud(path: &Path) -> Result<Vec<[f32; 3]>, CloudFileError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| CloudFileError::Io {
        path: name.clone(),
        source,
    })?;
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("ply") => read_ply(&name, &bytes),
        Some("pcd") => read_pcd(&name, &bytes),
        _ => Err(CloudFileError::Unsupported { path: name }),
    }
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match p {
        Property::Char(v) => f64::from(*v),
        Property::UChar(v) => f64::from(*v),
        Property::Short(v) => f64::from(*v),
        Property::UShort(v) => f64::from(*v),
        Property::Int(v) => f64::from(*v),
        Property::UInt(v) => f64::from(*v),
        Property::Float(v) => f64::from(*v),
        Property::Double(v) => *v,
        _ => return None,
    })
}

/// Header counts this long overflow the integer ply-rs unwraps them into (it would panic).
const MAX_COUNT_DIGITS: usize = 19;

/// Parses PLY bytes (`name` only labels errors) into the `vertex` element's x, y, z.
pub fn read_ply(name: &str, bytes: &[u8]) -> Result<Vec<[f32; 3]>, CloudFileError> {
    let err = |reason: String| CloudFileError::Ply {
        path: name.to_string(),
        reason,
    };
    for line in bytes.split(|&b| b == b'\n') {
        let line = line.trim_ascii();
        if line == b"end_header" {
            break;
        }
        if line.starts_with(b"element")
            && line
                .split(|b| b.is_ascii_whitespace())
                .any(|w| w.len() > MAX_COUNT_DIGITS && w.iter().all(u8::is_ascii_digit))
        {
            return Err(err("element count out of range".into()));
        }
    }
    let mut body: &[u8] = bytes;
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut body)
        .map_err(|e| err(e.to_string()))?;
    let vertices = ply
        .payload
        .get("vertex")
        .ok_or_else(|| err("no vertex element".into()))?;
    vertices
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let c = |k: &str| {
                v.get(k)
                    .and_then(scalar)
                    .ok_or_else(|| err(format!("vertex {i} has no numeric {k}")))
            };
            Ok([c("x")? as f32, c("y")? as f32, c("z")? as f32])
        })
        .collect()
}

/// Parses PCD bytes (`name` only labels errors) into their x, y, z fields.
pub fn read_pcd(name: &str, bytes: &[u8]) -> Result<Vec<[f32; 3]>, CloudFileError> {
    let err = |reason: String| CloudFileError::Pcd {
        path: name.to_string(),
        reason,
    };
    let mut fields: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<String> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let mut points: Option<usize> = None;
    let mut pos = 0;
    let data_kind = loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .ok_or_else(|| err("header ends without a DATA line".into()))?;
        let line = String::from_utf8_lossy(&bytes[pos..end]).trim().to_string();
        pos = end + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut words = line.split_whitespace();
        let key = words.next().unwrap_or_default().to_ascii_uppercase();
        let rest: Vec<String> = words.map(str::to_string).collect();
        let nums = |v: &[String]| -> Result<Vec<usize>, CloudFileError> {
            v.iter()
                .map(|w| {
                    w.parse()
                        .map_err(|_| err(format!("{key}: bad number {w:?}")))
                })
                .collect()
        };
        match key.as_str() {
            "FIELDS" => fields = rest,
            "SIZE" => sizes = nums(&rest)?,
            "TYPE" => types = rest,
            "COUNT" => counts = nums(&rest)?,
            "POINTS" => points = nums(&rest)?.first().copied(),
            "DATA" => {
                break rest
                    .first()
                    .cloned()
                    .unwrap_or_default()
                    .to_ascii_lowercase()
            }
            _ => {}
        }
    };
    if counts.is_empty() {
        counts = vec![1; fields.len()];
    }
    if sizes.len() != fields.len() || types.len() != fields.len() || counts.len() != fields.len() {
        return Err(err("FIELDS, SIZE, TYPE and COUNT disagree in length".into()));
    }
    let col = |f: &str| {
        fields
            .iter()
            .position(|x| x == f)
            .ok_or_else(|| err(format!("no {f} field")))
    };
    let (ix, iy, iz) = (col("x")?, col("y")?, col("z")?);
    let points = points.ok_or_else(|| err("no POINTS line".into()))?;
    let body = &bytes[pos..];
    match data_kind.as_str() {
        "ascii" => {
            // Each field contributes COUNT values per point.
            let offset = |f: usize| counts[..f].iter().sum::<usize>();
            let (ox, oy, oz) = (offset(ix), offset(iy), offset(iz));
            let text = String::from_utf8_lossy(body);
            let mut out = Vec::with_capacity(points.min(1 << 24));
            for (i, line) in text.lines().filter(|l| !l.trim().is_empty()).enumerate() {
                let v: Vec<&str> = line.split_whitespace().collect();
                let get = |o: usize| -> Result<f32, CloudFileError> {
                    v.get(o)
                        .and_then(|s| s.parse::<f32>().ok())
                        .ok_or_else(|| err(format!("point {i}: bad or missing coordinate")))
                };
                out.push([get(ox)?, get(oy)?, get(oz)?]);
            }
            if out.len() != points {
                return Err(err(format!(
                    "POINTS says {points}, the data holds {}",
                    out.len()
                )));
            }
            Ok(out)
        }
        "binary" => {
            let stride: usize = sizes.iter().zip(&counts).map(|(s, c)| s * c).sum();
            let offset = |f: usize| -> usize { (0..f).map(|g| sizes[g] * counts[g]).sum() };
            for &f in &[ix, iy, iz] {
                if !types[f].eq_ignore_ascii_case("F") || !(sizes[f] == 4 || sizes[f] == 8) {
                    return Err(err("x, y, z must be of TYPE F, SIZE 4 or 8".into()));
                }
            }
            let need = points
                .checked_mul(stride)
                .ok_or_else(|| err("POINTS too large".into()))?;
            if body.len() < need {
                return Err(err(format!(
                    "{need} data bytes expected, {} present",
                    body.len()
                )));
            }
            let read = |rec: &[u8], f: usize| -> f32 {
                let o = offset(f);
                if sizes[f] == 4 {
                    f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]])
                } else {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&rec[o..o + 8]);
                    f64::from_le_bytes(b) as f32
                }
            };
            Ok(body[..need]
                .chunks_exact(stride)
                .map(|rec| [read(rec, ix), read(rec, iy), read(rec, iz)])
                .collect())
        }
        other => Err(err(format!(
            "DATA {other} is not supported (ascii or binary)"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pcd_ascii_and_binary_agree_with_the_written_points() {
        let pts = [[0.5f32, -1.0, 2.0], [3.0, 4.25, -5.5]];
        let ascii = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n0.5 -1 2 0\n3 4.25 -5.5 0\n";
        assert_eq!(read_pcd("a.pcd", ascii.as_bytes()).unwrap(), pts);
        let mut bin = b"VERSION 0.7\nFIELDS rgb x y z\nSIZE 4 4 4 8\nTYPE U F F F\nCOUNT 1 1 1 1\nPOINTS 2\nDATA binary\n".to_vec();
        for p in pts {
            bin.extend(7u32.to_le_bytes());
            bin.extend(p[0].to_le_bytes());
            bin.extend(p[1].to_le_bytes());
            bin.extend(f64::from(p[2]).to_le_bytes());
        }
        assert_eq!(read_pcd("b.pcd", &bin).unwrap(), pts);
        assert!(read_pcd("c.pcd", &bin[..bin.len() - 3]).is_err());
    }

    #[test]
    fn ply_ascii_points() {
        let ply = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty double z\nend_header\n1 2 3\n-1 0.5 7\n";
        assert_eq!(
            read_ply("a.ply", ply.as_bytes()).unwrap(),
            [[1.0, 2.0, 3.0], [-1.0, 0.5, 7.0]]
        );
        assert!(read_ply("b.ply", b"ply\nformat ascii 1.0\nend_header\n").is_err());
    }
}
