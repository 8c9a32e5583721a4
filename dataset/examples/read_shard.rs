//! Reads a shard from Rust: its metadata, then every object with its planes and clouds.
//!
//!     cargo run -p uop-dataset --example read_shard -- uop-data/shard-00000.mcap
//!
//! (`cargo run --release -p uop -- farm local` writes such a shard.) A damaged shard still gives
//! back every whole object; the damage is reported after them.

use uop_dataset::ShardReader;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Some(path) = std::env::args_os().nth(1) else {
        return Err("usage: read_shard SHARD.mcap".into());
    };
    let reader = ShardReader::open(&path)?;
    if let Some(meta) = reader.metadata() {
        println!(
            "{}: shard {} of format {}, {} objects, {} views, {} of {} planes stable",
            reader.path().display(),
            meta.shard_index,
            meta.format,
            meta.objects,
            meta.views,
            meta.stable_planes,
            meta.planes,
        );
    }
    // `objects()` reassembles each object from its annotation, surface cloud and views;
    // `annotations()` would read only the small annotation chunks.
    for object in reader.objects() {
        let object = match object {
            Ok(o) => o,
            Err(damage) => {
                eprintln!("damaged shard: {damage}");
                std::process::exit(1);
            }
        };
        let a = &object.annotation;
        let stable = a.planes.iter().filter(|p| p.stable).count();
        println!(
            "{} ({}): {} planes, {stable} stable; {} surface points, {} views",
            a.object_id,
            a.source_path,
            a.planes.len(),
            object.surface.points.len() / 3,
            object.views.len(),
        );
    }
    Ok(())
}
