//! Plots: success rate per method (bars) and stability curves over time, as PNG and SVG.
//!
//! Text in the PNGs is drawn with an embedded font (DejaVu Sans, `assets/`), so plots come out
//! the same on a machine without any fonts installed.

use crate::run::{EvalRun, ViewKind};
use crate::EvalError;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| "the embedded font does not load".to_string())
    })
    .clone()
}

const SIZE: (u32, u32) = (960, 600);

/// Success rate (%) per method and view kind: (method, [(view, rate)]).
fn success_rates(run: &EvalRun) -> Vec<(String, Vec<(ViewKind, f64)>)> {
    run.methods
        .iter()
        .map(|m| {
            let per_view = run
                .views
                .iter()
                .map(|v| {
                    let c = crate::aggregate::cell(
                        run.trials.iter().filter(|t| &t.method == m && t.view == *v),
                    );
                    (*v, c.success_pct.unwrap_or(0.0))
                })
                .collect();
            (m.clone(), per_view)
        })
        .collect()
}

/// Mean accumulated rotation over the placed trials of each (method, view), per curve sample.
pub fn mean_curves(run: &EvalRun) -> Vec<(String, ViewKind, Vec<f64>)> {
    let mut out = Vec::new();
    for m in &run.methods {
        for v in &run.views {
            let curves: Vec<&Vec<f32>> = run
                .trials
                .iter()
                .filter(|t| &t.method == m && t.view == *v)
                .filter_map(|t| t.outcome.as_ref().map(|o| &o.curve))
                .collect();
            let len = curves.iter().map(|c| c.len()).min().unwrap_or(0);
            let mean: Vec<f64> = (0..len)
                .map(|i| curves.iter().map(|c| c[i] as f64).sum::<f64>() / curves.len() as f64)
                .collect();
            out.push((m.clone(), *v, mean));
        }
    }
    out
}

fn draw_success<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    run: &EvalRun,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let rates = success_rates(run);
    let n = rates.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption("Success rate per method", ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n, 0.0..100.0)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .y_desc("success rate (%)")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(e)?;
    let k = run.views.len().max(1) as f64;
    for (i, (method, per_view)) in rates.iter().enumerate() {
        for (j, (v, rate)) in per_view.iter().enumerate() {
            let x0 = i as f64 + 0.1 + 0.8 * j as f64 / k;
            let x1 = x0 + 0.8 / k;
            let colour = Palette99::pick(j).mix(0.85);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, 0.0), (x1, *rate)],
                    colour.filled(),
                )))
                .map_err(e)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{rate:.0}"),
                    ((x0 + x1) / 2.0 - 0.03, (rate + 2.0).min(97.0)),
                    ("sans-serif", 14),
                )))
                .map_err(e)?;
            if i == 0 {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x0, -1.0), (x0, -1.0)],
                        colour.filled(),
                    )))
                    .map_err(e)?
                    .label(v.name())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled())
                    });
            }
        }
        chart
            .draw_series(std::iter::once(Text::new(
                method.clone(),
                (i as f64 + 0.45, 4.0),
                ("sans-serif", 18).into_font().color(&BLACK),
            )))
            .map_err(e)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

fn draw_curves<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    run: &EvalRun,
) -> Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let curves = mean_curves(run);
    let ymax = curves
        .iter()
        .flat_map(|c| c.2.iter().copied())
        .fold(10.0f64, f64::max)
        * 1.05;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Stability over time: mean accumulated rotation",
            ("sans-serif", 26),
        )
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..run.protocol.duration_s, 0.0..ymax)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("accumulated rotation (°)")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(e)?;
    // The success threshold.
    chart
        .draw_series(LineSeries::new(
            [(0.0, 10.0), (run.protocol.duration_s, 10.0)],
            BLACK.mix(0.4).stroke_width(1),
        ))
        .map_err(e)?
        .label("10° success limit")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.4)));
    for (i, (m, v, c)) in curves.iter().enumerate() {
        let mi = run.methods.iter().position(|x| x == m).unwrap_or(i);
        let colour = Palette99::pick(mi);
        let width = if *v == ViewKind::Partial { 3 } else { 1 };
        let style = colour.stroke_width(width);
        chart
            .draw_series(LineSeries::new(
                c.iter().enumerate().map(|(k, y)| {
                    (
                        (k as f64 * run.protocol.curve_dt).min(run.protocol.duration_s),
                        *y,
                    )
                }),
                style,
            ))
            .map_err(e)?
            .label(format!("{m} ({})", v.name()))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

fn out_err(path: &Path, reason: String) -> EvalError {
    EvalError::Output {
        path: path.to_path_buf(),
        reason,
    }
}

/// Writes `success_rate.{png,svg}` and `stability.{png,svg}` into `out`.
pub fn write_plots(run: &EvalRun, out: &Path) -> Result<Vec<PathBuf>, EvalError> {
    register_font().map_err(|r| out_err(out, r))?;
    let mut written = Vec::new();
    for name in ["success_rate", "stability"] {
        let png = out.join(format!("{name}.png"));
        let svg = out.join(format!("{name}.svg"));
        let draw_png = BitMapBackend::new(&png, SIZE).into_drawing_area();
        let draw_svg = SVGBackend::new(&svg, SIZE).into_drawing_area();
        let (a, b) = if name == "success_rate" {
            (draw_success(draw_png, run), draw_success(draw_svg, run))
        } else {
            (draw_curves(draw_png, run), draw_curves(draw_svg, run))
        };
        a.map_err(|r| out_err(&png, r))?;
        b.map_err(|r| out_err(&svg, r))?;
        written.push(png);
        written.push(svg);
    }
    Ok(written)
}
