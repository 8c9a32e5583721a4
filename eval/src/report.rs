//! The paper's tables (I: per source dataset, II: partial vs whole clouds, III: seen vs unseen
//! categories) as Markdown and CSV, each stating the run's protocol, and the per-trial CSV.

pub use crate::aggregate::{cell, Cell};
use crate::protocol::Protocol;
use crate::run::{EvalRun, TrialRecord, ViewKind};
use crate::EvalError;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Which trials a column group holds.
type Filter<'a> = Box<dyn Fn(&TrialRecord) -> bool + 'a>;

/// A table: column groups, and per method one cell per group.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// `table_i`, `table_ii`, `table_iii`.
    pub id: &'static str,
    /// Heading in `tables.md`.
    pub title: String,
    /// The clouds of the table (`partial`, `whole`, or `both` for Table II).
    pub view: String,
    /// Names of the column groups (sources, cloud kinds, or seen / unseen).
    pub groups: Vec<String>,
    /// (method, one cell per group)
    pub rows: Vec<(String, Vec<Cell>)>,
}

fn primary_view(run: &EvalRun) -> ViewKind {
    if run.views.contains(&ViewKind::Partial) {
        ViewKind::Partial
    } else {
        ViewKind::Whole
    }
}

fn build(
    run: &EvalRun,
    id: &'static str,
    title: String,
    view: String,
    groups: Vec<(String, Filter<'_>)>,
) -> Table {
    let rows = run
        .methods
        .iter()
        .map(|m| {
            let cells = groups
                .iter()
                .map(|(_, keep)| cell(run.trials.iter().filter(|t| &t.method == m && keep(t))))
                .collect();
            (m.clone(), cells)
        })
        .collect();
    Table {
        id,
        title,
        view,
        groups: groups.into_iter().map(|g| g.0).collect(),
        rows,
    }
}

/// Tables I–III of a run.
pub fn tables(run: &EvalRun) -> Vec<Table> {
    let pv = primary_view(run);
    let sources: Vec<String> = run
        .trials
        .iter()
        .map(|t| t.source.clone())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let mut g1: Vec<(String, Filter<'static>)> = sources
        .into_iter()
        .map(|s| {
            let name = s.clone();
            (
                name,
                Box::new(move |t: &TrialRecord| t.view == pv && t.source == s) as Filter<'static>,
            )
        })
        .collect();
    g1.push((
        "total".into(),
        Box::new(move |t: &TrialRecord| t.view == pv),
    ));
    let t1 = build(
        run,
        "table_i",
        format!(
            "Table I: object stability and success rate per source dataset ({} clouds)",
            pv.name()
        ),
        pv.name().into(),
        g1,
    );
    let g2: Vec<(String, Filter<'static>)> = run
        .views
        .iter()
        .map(|v| {
            let v = *v;
            (
                v.name().to_string(),
                Box::new(move |t: &TrialRecord| t.view == v) as Filter<'static>,
            )
        })
        .collect();
    let t2 = build(
        run,
        "table_ii",
        "Table II: partial views against whole clouds (all sources)".into(),
        "both".into(),
        g2,
    );
    // The paper's Table III: seen and unseen categories, for each kind of cloud evaluated.
    let g3: Vec<(String, Filter<'static>)> = run
        .views
        .iter()
        .flat_map(|v| {
            let v = *v;
            [true, false].map(|seen| {
                (
                    format!("{} {}", v.name(), if seen { "seen" } else { "unseen" }),
                    Box::new(move |t: &TrialRecord| t.view == v && t.seen == seen)
                        as Filter<'static>,
                )
            })
        })
        .collect();
    let t3 = build(
        run,
        "table_iii",
        "Table III: seen against unseen categories, per kind of cloud".into(),
        "both".into(),
        g3,
    );
    vec![t1, t2, t3]
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_string(), |x| format!("{x:.digits$}"))
}

/// Markdown of the tables, with the run's protocol.
pub fn markdown(run: &EvalRun, tables: &[Table]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Placement evaluation\n");
    let p = &run.protocol;
    let _ = writeln!(
        s,
        "{} objects, {} trials; {} s simulated per placement, table tilt {}°. \
         OS = object stability: accumulated rotation (°) / translation (cm), lower is better; \
         SR = success rate (accumulated rotation under {}°), higher is better. Per object \
         averaged over its trials, then over objects; a method that finds no plane fails.\n",
        run.objects,
        run.trials.len(),
        p.duration_s,
        p.tilt_deg,
        p.success_deg
    );
    let _ = writeln!(s, "## Protocol\n\n{}", p.markdown());
    for t in tables {
        let _ = writeln!(s, "## {}\n", t.title);
        let mut head = String::from("| Method |");
        let mut rule = String::from("|---|");
        for g in &t.groups {
            let _ = write!(head, " {g} OS rot (°) | {g} OS trans (cm) | {g} SR (%) |");
            rule.push_str("---:|---:|---:|");
        }
        let _ = writeln!(s, "{head}\n{rule}");
        for (m, cells) in &t.rows {
            let _ = write!(s, "| {m} |");
            for c in cells {
                let _ = write!(
                    s,
                    " {} | {} | {} |",
                    fmt(c.rotation_deg, 2),
                    fmt(c.translation_cm, 2),
                    fmt(c.success_pct, 1)
                );
            }
            s.push('\n');
        }
        // The counts behind each column group, from the first method (all methods see the same
        // clouds).
        if let Some((_, cells)) = t.rows.first() {
            let counts: Vec<String> = t
                .groups
                .iter()
                .zip(cells)
                .map(|(g, c)| format!("{g}: {} objects, {} trials", c.objects, c.trials))
                .collect();
            let _ = writeln!(s, "\n{}.", counts.join("; "));
        }
        let np: Vec<String> = t
            .rows
            .iter()
            .filter_map(|(m, cells)| {
                let n: usize = cells.last().map_or(0, |c| c.no_plane);
                (n > 0).then(|| format!("{m} {n}"))
            })
            .collect();
        if !np.is_empty() {
            let _ = writeln!(s, "No plane found (last column group): {}.", np.join(", "));
        }
        s.push('\n');
    }
    s
}

fn csv_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Output {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// One long-format CSV per table: a row per (group, method), each ending with the protocol
/// settings that differ between runs (duration, tilt, early stop, the method's seed or
/// checkpoint), so a row can be compared with another run's without its `tables.md`.
pub fn write_table_csv(path: &Path, t: &Table, protocol: &Protocol) -> Result<(), EvalError> {
    let mut w = csv::Writer::from_path(path).map_err(|e| csv_err(path, e))?;
    w.write_record([
        "table",
        "view",
        "group",
        "method",
        "objects",
        "trials",
        "no_plane",
        "rotation_deg",
        "translation_cm",
        "success_rate_pct",
        "duration_s",
        "tilt_deg",
        "rest_hold_s",
        "method_settings",
    ])
    .map_err(|e| csv_err(path, e))?;
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    let rest = protocol
        .rest_hold_s
        .map_or_else(|| "none".to_string(), |h| h.to_string());
    for (gi, g) in t.groups.iter().enumerate() {
        for (m, cells) in &t.rows {
            let c = &cells[gi];
            w.write_record([
                t.id.to_string(),
                t.view.clone(),
                g.clone(),
                m.clone(),
                c.objects.to_string(),
                c.trials.to_string(),
                c.no_plane.to_string(),
                opt(c.rotation_deg),
                opt(c.translation_cm),
                opt(c.success_pct),
                protocol.duration_s.to_string(),
                protocol.tilt_deg.to_string(),
                rest.clone(),
                protocol.method_settings(m).to_string(),
            ])
            .map_err(|e| csv_err(path, e))?;
        }
    }
    w.flush().map_err(|e| csv_err(path, e))
}

/// Every trial, one row each.
pub fn write_trials_csv(path: &Path, run: &EvalRun) -> Result<(), EvalError> {
    let mut w = csv::Writer::from_path(path).map_err(|e| csv_err(path, e))?;
    w.write_record([
        "object_id",
        "source",
        "category",
        "seen",
        "view",
        "view_index",
        "method",
        "placed",
        "rotation_deg",
        "translation_cm",
        "success",
        "steps",
        "settled",
        "failure",
    ])
    .map_err(|e| csv_err(path, e))?;
    for t in &run.trials {
        let o = t.outcome.as_ref();
        w.write_record([
            t.object_id.clone(),
            t.source.clone(),
            t.category.clone(),
            t.seen.to_string(),
            t.view.name().to_string(),
            t.view_index.to_string(),
            t.method.clone(),
            o.is_some().to_string(),
            o.map(|o| format!("{:.6}", o.rotation_deg))
                .unwrap_or_default(),
            o.map(|o| format!("{:.6}", o.translation_cm))
                .unwrap_or_default(),
            t.success().to_string(),
            o.map(|o| o.steps.to_string()).unwrap_or_default(),
            o.map(|o| o.settled.to_string()).unwrap_or_default(),
            t.failure.clone().unwrap_or_default(),
        ])
        .map_err(|e| csv_err(path, e))?;
    }
    w.flush().map_err(|e| csv_err(path, e))
}

/// Writes `tables.md`, `table_i.csv`, `table_ii.csv`, `table_iii.csv`, `protocol.json`,
/// `trials.csv` and the plots into `out`; returns the paths written.
pub fn write_all(run: &EvalRun, out: &Path) -> Result<Vec<PathBuf>, EvalError> {
    std::fs::create_dir_all(out).map_err(|e| EvalError::io(out, e))?;
    let tables = tables(run);
    let mut written = Vec::new();
    let md = out.join("tables.md");
    std::fs::write(&md, markdown(run, &tables)).map_err(|e| EvalError::io(&md, e))?;
    written.push(md);
    for t in &tables {
        let p = out.join(format!("{}.csv", t.id));
        write_table_csv(&p, t, &run.protocol)?;
        written.push(p);
    }
    let p = out.join("protocol.json");
    let json = serde_json::to_string_pretty(&run.protocol).map_err(|e| csv_err(&p, e))?;
    std::fs::write(&p, json + "\n").map_err(|e| EvalError::io(&p, e))?;
    written.push(p);
    let p = out.join("trials.csv");
    write_trials_csv(&p, run)?;
    written.push(p);
    written.extend(crate::plots::write_plots(run, out)?);
    Ok(written)
}
