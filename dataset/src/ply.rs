//! PLY export of labelled clouds. ASCII PLY, because every viewer (MeshLab, CloudCompare,
//! Open3D, Blender) reads it and a person can inspect it; labels are extra vertex properties and
//! the colour shows the instance, so a plain viewer already shows the support regions.

use crate::record::ObjectRecord;
use crate::writer::write_atomic;
use crate::{DatasetError, PartialView, Result, SurfaceCloud};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Colour of points on no stable plane.
const UNLABELLED: [u8; 3] = [170, 170, 170];
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [188, 189, 34],
    [23, 190, 207],
    [127, 127, 127],
];

/// Colour of a point with the given instance label.
pub fn instance_color(instance: i32) -> [u8; 3] {
    if instance < 0 {
        UNLABELLED
    } else {
        PALETTE[instance as usize % PALETTE.len()]
    }
}

struct Cloud<'a> {
    points: &'a [f32],
    normals: &'a [f32],
    instance: &'a [i32],
    stable: &'a [bool],
    plane_mask: &'a [u64],
}

fn ply_text(c: &Cloud<'_>, comments: &[String]) -> String {
    let n = c.points.len() / 3;
    let with_normals = c.normals.len() == c.points.len() && n > 0;
    let mut s = String::with_capacity(64 + n * 64);
    s.push_str("ply\nformat ascii 1.0\n");
    for line in comments {
        // A newline would end the comment and corrupt the header.
        let _ = writeln!(s, "comment {}", line.replace(['\n', '\r'], " "));
    }
    let _ = writeln!(s, "element vertex {n}");
    for p in ["x", "y", "z"] {
        let _ = writeln!(s, "property float {p}");
    }
    if with_normals {
        for p in ["nx", "ny", "nz"] {
            let _ = writeln!(s, "property float {p}");
        }
    }
    s.push_str(
        "property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property int instance\nproperty uchar stable\n\
         property uint plane_mask_lo\nproperty uint plane_mask_hi\nend_header\n",
    );
    for i in 0..n {
        let p = &c.points[3 * i..3 * i + 3];
        let _ = write!(s, "{} {} {}", p[0], p[1], p[2]);
        if with_normals {
            let q = &c.normals[3 * i..3 * i + 3];
            let _ = write!(s, " {} {} {}", q[0], q[1], q[2]);
        }
        let inst = c.instance.get(i).copied().unwrap_or(-1);
        let [r, g, b] = instance_color(inst);
        let stable = u8::from(c.stable.get(i).copied().unwrap_or(false));
        let mask = c.plane_mask.get(i).copied().unwrap_or(0);
        let _ = writeln!(
            s,
            " {r} {g} {b} {inst} {stable} {} {}",
            mask as u32,
            (mask >> 32) as u32
        );
    }
    s
}

/// The surface cloud as PLY text.
pub fn surface_ply(s: &SurfaceCloud) -> String {
    ply_text(
        &Cloud {
            points: &s.points,
            normals: &s.normals,
            instance: &s.instance,
            stable: &s.stable,
            plane_mask: &s.plane_mask,
        },
        &[
            format!("uop-sim surface cloud of object {}", s.object_id),
            "object frame, metres; colour = instance (grey: none)".into(),
        ],
    )
}

/// A partial view as PLY text; the camera pose is recorded in the comments.
pub fn view_ply(v: &PartialView) -> String {
    let mut comments = vec![
        format!(
            "uop-sim partial view {} of object {}",
            v.view_index, v.object_id
        ),
        "object frame, metres; colour = instance (grey: none)".into(),
    ];
    if let Some(p) = &v.camera_pose {
        comments.push(format!(
            "camera position {:?} orientation xyzw {:?} (OpenCV convention)",
            p.position, p.orientation
        ));
    }
    ply_text(
        &Cloud {
            points: &v.points,
            normals: &[],
            instance: &v.instance,
            stable: &v.stable,
            plane_mask: &v.plane_mask,
        },
        &comments,
    )
}

/// Writes `ID_surface.ply`, `ID_view000.ply`, … and `ID_annotation.json` into `dir` (created if
/// needed); returns the paths written.
pub fn export_object(r: &ObjectRecord, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    // Object ids are hashes, but a file name must not be able to leave `dir`.
    let stem: String = r
        .object_id()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut out = Vec::new();
    let surface = dir.join(format!("{stem}_surface.ply"));
    write_atomic(&surface, surface_ply(&r.surface).as_bytes())?;
    out.push(surface);
    for v in &r.views {
        let p = dir.join(format!("{stem}_view{:03}.ply", v.view_index));
        write_atomic(&p, view_ply(v).as_bytes())?;
        out.push(p);
    }
    let json = dir.join(format!("{stem}_annotation.json"));
    let text =
        serde_json::to_string_pretty(&r.annotation).map_err(|source| DatasetError::Json {
            path: json.clone(),
            source,
        })?;
    write_atomic(&json, text.as_bytes())?;
    out.push(json);
    Ok(out)
}
