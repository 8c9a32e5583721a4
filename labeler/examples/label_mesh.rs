//! Labels one mesh from code and prints its stable planes.
//!
//!     cargo run --release -p uop-labeler --example label_mesh -- [MESH]
//!
//! With no argument it labels a generated mesh (`uop synth`'s first object), so it runs anywhere.
//! The annotation is the same one `uop label MESH --json` prints; here the planes are listed.

use uop_labeler::{label_bytes, Params};
use uop_synth as synth;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (name, bytes) = match std::env::args_os().nth(1) {
        Some(path) => {
            let name = path.to_string_lossy().into_owned();
            (name, std::fs::read(&path)?)
        }
        None => {
            // A generated object, written as OBJ bytes: the same path a file on disk takes.
            let object = synth::generate(0, 0);
            let mut obj = Vec::new();
            synth::write_obj(&object.mesh, &mut obj)?;
            (format!("{}.obj", object.name), obj)
        }
    };
    // Fewer surface samples than the default keep the example quick; everything else is default.
    let params = Params {
        surface_points: 2000,
        ..Params::default()
    };
    let annotation = label_bytes(&name, &bytes, &params)?;
    println!(
        "{name}: {} planes from {} drops ({} simulated), mass from {:?}",
        annotation.planes.len(),
        annotation.drops.total,
        annotation.drops.simulated,
        annotation.mass_source,
    );
    for (k, plane) in annotation.planes.iter().enumerate() {
        let [x, y, z] = plane.normal;
        println!(
            "  plane {k}: normal ({x:+.3}, {y:+.3}, {z:+.3}), {:>3} drops, {}, tilt margin {:.1}°",
            plane.drops,
            if plane.stable { "stable" } else { "tips over" },
            plane.tilt_margin_deg,
        );
    }
    Ok(())
}
