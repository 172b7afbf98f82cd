//! Loss curves as a PNG (plotters, with the DejaVu Sans font shipped in
//! `assets/fonts`, so no system font is needed).

use std::path::Path;
use std::sync::Once;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use crate::run::EpochMetrics;

static FONT: Once = Once::new();

pub fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| ())
            .expect("the shipped font loads");
    });
}

/// Training and validation loss per epoch (log scale) into `path`
/// (replaced whole: a kill leaves the old picture or the new one).
pub fn loss_curves(path: &Path, title: &str, metrics: &[EpochMetrics]) -> Result<()> {
    register_font();
    if metrics.is_empty() {
        return Ok(());
    }
    crate::run::durable::replace_with(path, |tmp| draw_loss_curves(tmp, title, metrics))
}

fn draw_loss_curves(path: &Path, title: &str, metrics: &[EpochMetrics]) -> Result<()> {
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| anyhow!("{}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let values: Vec<f64> = metrics
        .iter()
        .flat_map(|m| [m.train_loss, m.validation_loss])
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = values
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .max(1e-30);
    let hi = values.iter().copied().fold(0.0, f64::max).max(lo * 10.0);
    let last = metrics.last().map_or(1, |m| m.epoch + 1).max(2);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(0u64..last, (lo * 0.8..hi * 1.25).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("loss")
        .y_label_formatter(&|v| format!("{v:.1e}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(&e))?;
    let line =
        |pick: fn(&EpochMetrics) -> f64| metrics.iter().map(|m| (m.epoch, pick(m))).collect();
    let series = [
        ("train", BLUE, line(|m| m.train_loss)),
        ("validation", RED, line(|m| m.validation_loss)),
    ];
    labelled_lines(&mut chart, series, 14, &err)?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Draws each series (name, colour, points) on `chart` as a 2-pixel line
/// and the legend box naming them (labels in sans-serif of `font_size`);
/// `err` makes the error of a failed draw.
pub fn labelled_lines<'a, DB, CT, X, Y>(
    chart: &mut ChartContext<'a, DB, CT>,
    series: impl IntoIterator<Item = (&'static str, RGBColor, Vec<(X, Y)>)>,
    font_size: u32,
    err: &dyn Fn(&dyn std::fmt::Display) -> anyhow::Error,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate<From = (X, Y)>,
    X: Clone + 'static,
    Y: Clone + 'static,
{
    for (name, color, points) in series {
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", font_size))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
    Ok(())
}
