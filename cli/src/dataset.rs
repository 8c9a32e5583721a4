//! `uop dataset`: inspect, verify, print, export, index and split UOP-Sim shards.

use anyhow::{bail, Context, Result};
use clap::{Subcommand, ValueEnum};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use uop_dataset::{
    ply, read_annotations_dir, shard_paths, split, verify, Manifest, MassSource, ObjectAnnotation,
    ObjectRecord, PartialView, ShardReader, SplitConfig, SurfaceCloud, MANIFEST_FILE,
};

#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Objects, views, planes, sizes, sources and parameter hashes of a shard or directory.
    Info {
        /// A shard (.mcap) or a dataset directory.
        path: PathBuf,
        /// One JSON document instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Check checksums, counts, decoding and label sanity; exits non-zero naming each problem.
    Verify {
        /// A shard (.mcap) or a dataset directory (checked against its manifest.json).
        path: PathBuf,
    },
    /// Print records as JSON lines.
    Cat {
        /// A shard (.mcap) or a dataset directory.
        path: PathBuf,
        #[arg(long, value_enum, default_value_t = CatTopic::Annotation)]
        topic: CatTopic,
        /// Only this object.
        #[arg(long)]
        id: Option<String>,
        /// Print every point instead of a count and the first few values.
        #[arg(long)]
        full: bool,
    },
    /// Write an object's surface cloud and views as PLY (labels as vertex properties) and its
    /// annotation as JSON.
    Export {
        /// A shard (.mcap) or a dataset directory.
        path: PathBuf,
        #[arg(long)]
        id: String,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write DIR/manifest.json from the shards present (checksums, counts, object ids).
    Manifest { dir: PathBuf },
    /// Deterministic train/validation split by object id; writes split.json and id lists.
    Split {
        dir: PathBuf,
        /// Fraction of objects in the training set.
        #[arg(long, default_value_t = 0.8)]
        ratio: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Put every object of this source in the test set (repeatable).
        #[arg(long = "holdout-source")]
        holdout_source: Vec<String>,
        /// Where to write the split files [default: DIR].
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CatTopic {
    Annotation,
    Surface,
    View,
}

pub fn run(cmd: DatasetCommand) -> Result<ExitCode> {
    match cmd {
        DatasetCommand::Info { path, json } => info(&path, json),
        DatasetCommand::Verify { path } => verify_cmd(&path),
        DatasetCommand::Cat {
            path,
            topic,
            id,
            full,
        } => match cat(&path, topic, id.as_deref(), full) {
            // `uop dataset cat … | head` closing the pipe is the reader being done, not a failure.
            Err(e)
                if e.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
            {
                Ok(ExitCode::SUCCESS)
            }
            other => other,
        },
        DatasetCommand::Export { path, id, out } => export(&path, &id, &out),
        DatasetCommand::Manifest { dir } => manifest(&dir),
        DatasetCommand::Split {
            dir,
            ratio,
            seed,
            holdout_source,
            out,
        } => split_cmd(&dir, ratio, seed, holdout_source, out),
    }
}

/// The shards a path names: itself, or the `*.mcap` files of a directory.
fn shards_of(path: &Path) -> Result<Vec<PathBuf>> {
    if path.is_dir() {
        let shards =
            shard_paths(path).with_context(|| format!("listing shards in {}", path.display()))?;
        if shards.is_empty() {
            bail!("{}: no shards (*.mcap)", path.display());
        }
        Ok(shards)
    } else if path.exists() {
        Ok(vec![path.to_path_buf()])
    } else {
        bail!("{}: no such file or directory", path.display())
    }
}

#[derive(Default)]
struct Tally {
    shards: u64,
    objects: u64,
    views: u64,
    planes: u64,
    stable_planes: u64,
    surface_points: u64,
    bytes: u64,
    sources: BTreeMap<String, u64>,
    params: BTreeMap<String, u64>,
    generators: BTreeMap<String, u64>,
    damaged: Vec<String>,
}

impl Tally {
    fn add(&mut self, a: &ObjectAnnotation) {
        self.objects += 1;
        self.views += a.num_views as u64;
        self.planes += a.planes.len() as u64;
        self.stable_planes += a.planes.iter().filter(|p| p.stable).count() as u64;
        self.surface_points += a.num_surface_points as u64;
        *self.sources.entry(a.source.clone()).or_default() += 1;
        *self.params.entry(a.params_sha256.clone()).or_default() += 1;
        *self
            .generators
            .entry(a.generator_version.clone())
            .or_default() += 1;
    }

    fn json(&self) -> Value {
        json!({
            "shards": self.shards,
            "objects": self.objects,
            "views": self.views,
            "planes": self.planes,
            "stable_planes": self.stable_planes,
            "surface_points": self.surface_points,
            "bytes": self.bytes,
            "sources": self.sources,
            "params_sha256": self.params,
            "generator_versions": self.generators,
            "damaged": self.damaged,
        })
    }
}

fn counts(m: &BTreeMap<String, u64>) -> String {
    if m.is_empty() {
        return "-".into();
    }
    m.iter()
        .map(|(k, v)| format!("{k} ({v})"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn info(path: &Path, as_json: bool) -> Result<ExitCode> {
    let shards = shards_of(path)?;
    let results = uop_dataset::par_shards(&shards, |r| (r.read_annotations(), r.file_len()));
    let mut total = Tally::default();
    let mut per_shard = Vec::new();
    for (p, r) in results {
        let name = p.display().to_string();
        let mut t = Tally {
            shards: 1,
            ..Tally::default()
        };
        match r {
            Ok((rec, bytes)) => {
                t.bytes = bytes;
                rec.items.iter().for_each(|a| t.add(a));
                if let Some(e) = rec.error {
                    t.damaged.push(e.to_string());
                }
            }
            Err(e) => t.damaged.push(e.to_string()),
        }
        total.shards += 1;
        total.objects += t.objects;
        total.views += t.views;
        total.planes += t.planes;
        total.stable_planes += t.stable_planes;
        total.surface_points += t.surface_points;
        total.bytes += t.bytes;
        for (k, v) in &t.sources {
            *total.sources.entry(k.clone()).or_default() += v;
        }
        for (k, v) in &t.params {
            *total.params.entry(k.clone()).or_default() += v;
        }
        for (k, v) in &t.generators {
            *total.generators.entry(k.clone()).or_default() += v;
        }
        total.damaged.extend(t.damaged.iter().cloned());
        per_shard.push((name, t));
    }
    let manifest = if path.is_dir() {
        let mp = path.join(MANIFEST_FILE);
        if mp.exists() {
            Some(Manifest::load(path).map_err(|e| e.to_string()))
        } else {
            None
        }
    } else {
        None
    };

    if as_json {
        let doc = json!({
            "path": path.display().to_string(),
            "total": total.json(),
            "shards": per_shard.iter().map(|(n, t)| {
                let mut v = t.json();
                v["file"] = json!(n);
                v
            }).collect::<Vec<_>>(),
            "manifest": match &manifest {
                None => Value::Null,
                Some(Ok(m)) => json!({"shards": m.total_shards, "objects": m.total_objects, "views": m.total_views}),
                Some(Err(e)) => json!({"error": e}),
            },
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(ExitCode::SUCCESS);
    }

    if per_shard.len() > 1 {
        for (name, t) in &per_shard {
            println!(
                "{name}: {} objects, {} views, {} planes ({} stable), {} bytes{}",
                t.objects,
                t.views,
                t.planes,
                t.stable_planes,
                t.bytes,
                if t.damaged.is_empty() {
                    ""
                } else {
                    ", DAMAGED"
                }
            );
        }
        println!();
    }
    println!("path:            {}", path.display());
    println!("shards:          {}", total.shards);
    println!("objects:         {}", total.objects);
    println!("views:           {}", total.views);
    println!(
        "planes:          {} ({} stable, {:.2} per object)",
        total.planes,
        total.stable_planes,
        total.planes as f64 / total.objects.max(1) as f64
    );
    println!("surface points:  {}", total.surface_points);
    println!(
        "size:            {} bytes ({:.1} MiB)",
        total.bytes,
        total.bytes as f64 / (1u64 << 20) as f64
    );
    println!("sources:         {}", counts(&total.sources));
    println!("params_sha256:   {}", counts(&total.params));
    println!("generator:       {}", counts(&total.generators));
    if shards.len() == 1 {
        if let Ok(r) = ShardReader::open(&shards[0]) {
            if let Some(m) = r.metadata() {
                println!("shard index:     {} (seed {})", m.shard_index, m.seed);
            }
        }
    }
    match &manifest {
        Some(Ok(m)) => println!(
            "manifest:        {} shards, {} objects, {} views",
            m.total_shards, m.total_objects, m.total_views
        ),
        Some(Err(e)) => println!("manifest:        unreadable: {e}"),
        None if path.is_dir() => println!("manifest:        none (uop dataset manifest DIR)"),
        None => {}
    }
    for d in &total.damaged {
        println!("damaged:         {d}");
    }
    Ok(ExitCode::SUCCESS)
}

fn verify_cmd(path: &Path) -> Result<ExitCode> {
    if !path.exists() {
        bail!("{}: no such file or directory", path.display());
    }
    let problems = verify(path).with_context(|| format!("verifying {}", path.display()))?;
    if problems.is_empty() {
        println!("{}: OK", path.display());
        return Ok(ExitCode::SUCCESS);
    }
    for p in &problems {
        println!("{p}");
    }
    eprintln!("{}: {} problem(s)", path.display(), problems.len());
    Ok(ExitCode::FAILURE)
}

/// Shown in place of a long array unless `--full`.
fn summarize(v: &mut Value, keys: &[&str], full: bool) {
    if full {
        return;
    }
    for k in keys {
        if let Some(Value::Array(a)) = v.get(*k) {
            let head: Vec<Value> = a.iter().take(6).cloned().collect();
            let n = a.len();
            v[*k] = json!({ "len": n, "head": head });
        }
    }
}

fn annotation_json(a: &ObjectAnnotation) -> Result<Value> {
    let mut v = serde_json::to_value(a)?;
    // Enum fields are integers on the wire; print the name people search for.
    v["mass_source"] = json!(MassSource::try_from(a.mass_source)
        .map(|m| m.as_str_name().to_string())
        .unwrap_or_else(|_| a.mass_source.to_string()));
    Ok(v)
}

fn surface_json(s: &SurfaceCloud, full: bool) -> Result<Value> {
    let mut v = serde_json::to_value(s)?;
    v["num_points"] = json!(s.points.len() / 3);
    v["stable_points"] = json!(s.stable.iter().filter(|x| **x).count());
    summarize(
        &mut v,
        &["points", "normals", "instance", "stable", "plane_mask"],
        full,
    );
    Ok(v)
}

fn view_json(w: &PartialView, full: bool) -> Result<Value> {
    let mut v = serde_json::to_value(w)?;
    v["num_points"] = json!(w.points.len() / 3);
    v["stable_points"] = json!(w.stable.iter().filter(|x| **x).count());
    summarize(
        &mut v,
        &["points", "instance", "stable", "plane_mask"],
        full,
    );
    Ok(v)
}

/// Finds one object in a shard or directory, using the manifest to go straight to its shard.
fn find_object(path: &Path, id: &str) -> Result<ObjectRecord> {
    let mut shards = shards_of(path)?;
    if path.is_dir() {
        if let Ok(m) = Manifest::load(path) {
            if let Some(file) = m.object_locations().get(id) {
                shards = vec![path.join(file)];
            }
        }
    }
    let mut last_err = None;
    for s in &shards {
        let r = ShardReader::open(s).with_context(|| format!("opening {}", s.display()))?;
        match r.get(id) {
            Ok(o) => return Ok(o),
            Err(uop_dataset::DatasetError::NotFound { .. }) => {}
            Err(e) => last_err = Some(e),
        }
    }
    match last_err {
        Some(e) => Err(e).with_context(|| format!("object {id} not found intact")),
        None => bail!("object {id} not found in {}", path.display()),
    }
}

fn cat(path: &Path, topic: CatTopic, id: Option<&str>, full: bool) -> Result<ExitCode> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut emit = |v: Value| -> Result<()> {
        writeln!(out, "{}", serde_json::to_string(&v)?)?;
        Ok(())
    };
    if let Some(id) = id {
        let o = find_object(path, id)?;
        match topic {
            CatTopic::Annotation => emit(annotation_json(&o.annotation)?)?,
            CatTopic::Surface => emit(surface_json(&o.surface, full)?)?,
            CatTopic::View => {
                for v in &o.views {
                    emit(view_json(v, full)?)?;
                }
            }
        }
        out.flush()?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut damaged = false;
    for s in shards_of(path)? {
        let r = ShardReader::open(&s).with_context(|| format!("opening {}", s.display()))?;
        let error = match topic {
            CatTopic::Annotation => {
                let rec = r.read_annotations();
                for a in &rec.items {
                    emit(annotation_json(a)?)?;
                }
                rec.error
            }
            CatTopic::Surface => {
                let rec = r.read_surfaces();
                for c in &rec.items {
                    emit(surface_json(c, full)?)?;
                }
                rec.error
            }
            CatTopic::View => {
                let rec = r.read_views();
                for v in &rec.items {
                    emit(view_json(v, full)?)?;
                }
                rec.error
            }
        };
        if let Some(e) = error {
            eprintln!("warning: {e}");
            damaged = true;
        }
    }
    out.flush()?;
    Ok(if damaged {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

fn export(path: &Path, id: &str, out: &Path) -> Result<ExitCode> {
    let o = find_object(path, id)?;
    let files = ply::export_object(&o, out)
        .with_context(|| format!("exporting {id} to {}", out.display()))?;
    for f in files {
        println!("{}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn manifest(dir: &Path) -> Result<ExitCode> {
    if !dir.is_dir() {
        bail!("{}: not a directory", dir.display());
    }
    let m = Manifest::scan(dir).with_context(|| format!("scanning {}", dir.display()))?;
    let p = m
        .write(dir)
        .with_context(|| format!("writing the manifest in {}", dir.display()))?;
    println!(
        "{}: {} shards, {} objects, {} views, {} bytes",
        p.display(),
        m.total_shards,
        m.total_objects,
        m.total_views,
        m.total_bytes
    );
    Ok(ExitCode::SUCCESS)
}

fn split_cmd(
    dir: &Path,
    ratio: f64,
    seed: u64,
    holdout_sources: Vec<String>,
    out: Option<PathBuf>,
) -> Result<ExitCode> {
    if !dir.is_dir() {
        bail!("{}: not a directory", dir.display());
    }
    let shards = read_annotations_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
    let mut pairs: Vec<(String, String)> = Vec::new();
    for s in shards {
        if let Some(e) = s.error {
            // A split that silently leaves out a damaged shard's objects would differ from the
            // next one made after a repair.
            return Err(e).context("cannot split a damaged dataset; run `uop dataset verify`");
        }
        pairs.extend(s.items.into_iter().map(|a| (a.object_id, a.source)));
    }
    for h in &holdout_sources {
        if !pairs.iter().any(|(_, s)| s == h) {
            bail!("no object has source {h:?}");
        }
    }
    let config = SplitConfig {
        train_ratio: ratio,
        seed,
        holdout_sources,
    };
    let result = split(pairs.iter().map(|(i, s)| (i.as_str(), s.as_str())), &config)?;
    let out = out.unwrap_or_else(|| dir.to_path_buf());
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let files = result
        .write(&out)
        .with_context(|| format!("writing the split to {}", out.display()))?;
    println!(
        "train {}, validation {}, test {} (ratio {ratio}, seed {seed})",
        result.train.len(),
        result.validation.len(),
        result.test.len()
    );
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}
