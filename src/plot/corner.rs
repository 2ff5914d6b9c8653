//! Corner plot of posterior samples, as in the paper's Fig. 2, 4 and 5: for d parameters a
//! d × d grid with
//!
//! - the diagonal: a histogram of each parameter's marginal,
//! - below it: the joint marginal density of each pair, a smoothed 2-D histogram drawn as
//!   a viridis colour map (yellow likely, dark blue unlikely),
//! - above it: the samples themselves, coloured by their log-likelihood (viridis, yellow
//!   the most likely; drawn in order of likelihood, so the best lie on top),
//!
//! with the nominal ("true") values as red lines where they are known. Written as PNG and
//! SVG. Pure drawing: the caller reads the samples (`cli/plot.rs`).

use anyhow::anyhow;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// What a corner plot shows.
#[derive(Debug, Clone, Default)]
pub struct CornerData {
    /// Axis labels (one per parameter), in column order.
    pub labels: Vec<String>,
    /// Samples, one row per sample.
    pub samples: Vec<Vec<f64>>,
    /// Log-likelihood of every sample (colours the scatter).
    pub ln_likelihood: Vec<f64>,
    /// Nominal value of each parameter, where known.
    pub nominal: Vec<Option<f64>>,
    /// Title line (e.g. the run directory and stage).
    pub title: String,
}

/// Drawing options.
#[derive(Debug, Clone, Copy)]
pub struct CornerOptions {
    /// Histogram bins on the diagonal.
    pub bins: usize,
    /// Bins per axis of the 2-D density.
    pub density_bins: usize,
    /// Gaussian smoothing of the 2-D histogram, in bins (0: none).
    pub smoothing: f64,
    /// Size of one panel's plot area in pixels.
    pub panel: u32,
}

impl Default for CornerOptions {
    fn default() -> Self {
        CornerOptions { bins: 30, density_bins: 40, smoothing: 1.5, panel: 230 }
    }
}

/// What the drawing functions return (plotters' errors are backend-specific).
pub type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// The viridis colour map at `t` ∈ [0, 1] (0 dark blue-violet, 1 yellow): linear
/// interpolation between nine anchors of matplotlib's table.
pub fn viridis(t: f64) -> RGBColor {
    const A: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (71.0, 44.0, 122.0),
        (59.0, 81.0, 139.0),
        (44.0, 113.0, 142.0),
        (33.0, 144.0, 141.0),
        (39.0, 173.0, 129.0),
        (92.0, 200.0, 99.0),
        (170.0, 220.0, 50.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * 8.0;
    let i = (t.floor() as usize).min(7);
    let f = t - i as f64;
    let (a, b) = (A[i], A[i + 1]);
    let mix = |x: f64, y: f64| (x + f * (y - x)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Tick label for `v` on an axis spanning `span`: enough decimals to tell ticks apart.
pub fn format_tick(v: f64, span: f64) -> String {
    if !(span > 0.0 && span.is_finite()) || !v.is_finite() {
        return format!("{v}");
    }
    let mag = v.abs().max(span);
    if mag >= 1e5 || mag < 1e-3 {
        return format!("{v:.2e}");
    }
    let decimals = (1.0 - (span / 4.0).log10().floor()).clamp(0.0, 8.0) as usize;
    format!("{v:.decimals$}")
}

const LEFT: u32 = 78;
const BOTTOM: u32 = 62;
const TOP: u32 = 58;
const RIGHT: u32 = 24;

/// Display range of one parameter: its sample range, padded by 4 % on each side.
pub fn axis_range(xs: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &x in xs.iter().filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let w = hi - lo;
    if w <= 1e-12 * lo.abs().max(1e-300) {
        let pad = if lo == 0.0 { 0.5 } else { 1e-3 * lo.abs() };
        return (lo - pad, hi + pad);
    }
    (lo - 0.04 * w, hi + 0.04 * w)
}

/// Counts of `xs` in `bins` equal bins over `range` (values outside are dropped).
pub fn histogram(xs: &[f64], range: (f64, f64), bins: usize) -> Vec<f64> {
    let mut h = vec![0.0; bins];
    let w = (range.1 - range.0) / bins as f64;
    for &x in xs {
        if x.is_finite() && x >= range.0 && x <= range.1 {
            let i = (((x - range.0) / w) as usize).min(bins - 1);
            h[i] += 1.0;
        }
    }
    h
}

/// Smoothed 2-D histogram normalised to a maximum of 1: cell (i, j) (i along x) at `j * n + i`.
pub fn density_2d(xs: &[f64], ys: &[f64], rx: (f64, f64), ry: (f64, f64), n: usize, smoothing: f64) -> Vec<f64> {
    let mut h = vec![0.0; n * n];
    let (wx, wy) = ((rx.1 - rx.0) / n as f64, (ry.1 - ry.0) / n as f64);
    for (&x, &y) in xs.iter().zip(ys) {
        if x.is_finite() && y.is_finite() && x >= rx.0 && x <= rx.1 && y >= ry.0 && y <= ry.1 {
            let i = (((x - rx.0) / wx) as usize).min(n - 1);
            let j = (((y - ry.0) / wy) as usize).min(n - 1);
            h[j * n + i] += 1.0;
        }
    }
    if smoothing > 0.0 {
        // Separable Gaussian blur, truncated at 3σ; mass leaving the grid is lost.
        let r = (3.0 * smoothing).ceil() as isize;
        let k: Vec<f64> = (-r..=r).map(|d| (-0.5 * (d as f64 / smoothing).powi(2)).exp()).collect();
        let blur = |src: &[f64], along_x: bool| -> Vec<f64> {
            let mut out = vec![0.0; n * n];
            for j in 0..n {
                for i in 0..n {
                    let mut acc = 0.0;
                    for (t, kv) in k.iter().enumerate() {
                        let d = t as isize - r;
                        let (ii, jj) =
                            if along_x { (i as isize + d, j as isize) } else { (i as isize, j as isize + d) };
                        if ii >= 0 && jj >= 0 && (ii as usize) < n && (jj as usize) < n {
                            acc += kv * src[jj as usize * n + ii as usize];
                        }
                    }
                    out[j * n + i] = acc;
                }
            }
            out
        };
        h = blur(&blur(&h, true), false);
    }
    let max = h.iter().copied().fold(0.0, f64::max);
    if max > 0.0 {
        for v in &mut h {
            *v /= max;
        }
    }
    h
}

/// Colour position in [0, 1] of each log-likelihood: linear between the 5 % quantile and
/// the maximum of the finite values (the long lower tail would otherwise wash the
/// picture out); non-finite values get 0.
pub fn likelihood_levels(ln_l: &[f64]) -> Vec<f64> {
    let mut finite: Vec<f64> = ln_l.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return vec![0.0; ln_l.len()];
    }
    finite.sort_by(f64::total_cmp);
    let lo = finite[(0.05 * (finite.len() - 1) as f64) as usize];
    let hi = finite[finite.len() - 1];
    ln_l.iter()
        .map(|&v| {
            if !v.is_finite() {
                0.0
            } else if hi > lo {
                ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
            } else {
                1.0
            }
        })
        .collect()
}

/// Write `stem.png` and `stem.svg`; returns their paths.
pub fn write_corner(stem: &Path, data: &CornerData, opts: &CornerOptions) -> anyhow::Result<Vec<PathBuf>> {
    let d = data.labels.len();
    if d == 0 {
        return Err(anyhow!("corner plot: no parameters"));
    }
    if data.samples.is_empty() {
        return Err(anyhow!("corner plot: no samples"));
    }
    if data.samples.iter().any(|s| s.len() != d) || data.ln_likelihood.len() != data.samples.len() {
        return Err(anyhow!("corner plot: samples, labels and log-likelihoods disagree in length"));
    }
    let size = (LEFT + RIGHT + opts.panel * d as u32, TOP + BOTTOM + opts.panel * d as u32);
    super::register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let mut rgb = super::png_buffer(size);
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root, data, opts).map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    }
    super::save_png(&png, &rgb, size)?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        draw(&root, data, opts).map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
    }
    super::save_svg(&svg, &text)?;
    Ok(vec![png, svg])
}

const NOMINAL: RGBColor = RGBColor(220, 30, 30);
const HIST: RGBColor = RGBColor(49, 104, 142);

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, data: &CornerData, opts: &CornerOptions) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let d = data.labels.len();
    let p = opts.panel as i32;
    root.draw(&Text::new(data.title.clone(), (10, 8), ("sans-serif", 17).into_font().color(&BLACK)))?;
    let legend = "diagonal: marginal histograms · below: joint density (yellow likely, blue unlikely) · \
                  above: samples coloured by log-likelihood · red: nominal values";
    root.draw(&Text::new(legend, (10, 32), ("sans-serif", 12).into_font().color(&BLACK.mix(0.75))))?;

    let cols: Vec<Vec<f64>> = (0..d).map(|k| data.samples.iter().map(|s| s[k]).collect()).collect();
    let ranges: Vec<(f64, f64)> = cols.iter().map(|c| axis_range(c)).collect();
    let labels = &data.labels;
    let levels = likelihood_levels(&data.ln_likelihood);
    let mut order: Vec<usize> = (0..data.samples.len()).collect();
    order.sort_by(|&a, &b| levels[a].total_cmp(&levels[b]));

    // Pixel breakpoints: every plot area is p × p; the left column and bottom row also hold
    // the tick labels and axis names.
    let xb: Vec<i32> = (1..d as i32).map(|k| LEFT as i32 + k * p).collect();
    let yb: Vec<i32> = (1..d as i32).map(|k| TOP as i32 + k * p).collect();
    let areas = root.split_by_breakpoints(&xb, &yb);
    for (idx, area) in areas.iter().enumerate() {
        let (row, col) = (idx / d, idx % d);
        let left = if col == 0 { LEFT } else { 0 };
        let bottom = if row == d - 1 { BOTTOM } else { 0 };
        let top = if row == 0 { TOP } else { 0 };
        let right = if col == d - 1 { RIGHT } else { 0 };
        let area = area.margin(top + 2, 2, 2, right + 2);
        let rx = ranges[col];
        let fx = |v: &f64| format_tick(*v, rx.1 - rx.0);
        if row == col {
            let counts = histogram(&cols[col], rx, opts.bins);
            let top_count = counts.iter().copied().fold(0.0, f64::max).max(1.0) * 1.08;
            let mut chart = ChartBuilder::on(&area)
                .x_label_area_size(bottom)
                .y_label_area_size(left)
                .build_cartesian_2d(rx.0..rx.1, 0.0..top_count)?;
            let mut mesh = chart.configure_mesh();
            mesh.disable_mesh().x_labels(4).y_labels(0).x_label_formatter(&fx).label_style(("sans-serif", 12));
            if row == d - 1 {
                mesh.x_desc(labels[col].as_str()).axis_desc_style(("sans-serif", 16));
            }
            mesh.draw()?;
            let bw = (rx.1 - rx.0) / opts.bins as f64;
            chart.draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0.0).map(|(i, &c)| {
                let x0 = rx.0 + i as f64 * bw;
                Rectangle::new([(x0, 0.0), (x0 + bw, c)], HIST.mix(0.85).filled())
            }))?;
            if let Some(v) = data.nominal[col].filter(|v| *v >= rx.0 && *v <= rx.1) {
                chart.draw_series(LineSeries::new(vec![(v, 0.0), (v, top_count)], NOMINAL.stroke_width(2)))?;
            }
            frame(&mut chart, rx, (0.0, top_count))?;
        } else {
            let ry = ranges[row];
            let fy = |v: &f64| format_tick(*v, ry.1 - ry.0);
            let mut chart = ChartBuilder::on(&area)
                .x_label_area_size(bottom)
                .y_label_area_size(left)
                .build_cartesian_2d(rx.0..rx.1, ry.0..ry.1)?;
            let mut mesh = chart.configure_mesh();
            mesh.disable_mesh()
                .x_labels(4)
                .y_labels(4)
                .x_label_formatter(&fx)
                .y_label_formatter(&fy)
                .label_style(("sans-serif", 12))
                .axis_desc_style(("sans-serif", 16));
            if row == d - 1 {
                mesh.x_desc(labels[col].as_str());
            }
            if col == 0 {
                mesh.y_desc(labels[row].as_str());
            }
            mesh.draw()?;
            if row > col {
                let n = opts.density_bins;
                let dens = density_2d(&cols[col], &cols[row], rx, ry, n, opts.smoothing);
                let (wx, wy) = ((rx.1 - rx.0) / n as f64, (ry.1 - ry.0) / n as f64);
                chart.draw_series((0..n * n).map(|k| {
                    let (i, j) = (k % n, k / n);
                    let (x0, y0) = (rx.0 + i as f64 * wx, ry.0 + j as f64 * wy);
                    Rectangle::new([(x0, y0), (x0 + wx, y0 + wy)], viridis(dens[k]).filled())
                }))?;
            } else {
                chart.draw_series(order.iter().map(|&k| {
                    let s = &data.samples[k];
                    Circle::new((s[col], s[row]), 2, viridis(levels[k]).filled())
                }))?;
            }
            if let Some(v) = data.nominal[col].filter(|v| *v >= rx.0 && *v <= rx.1) {
                chart.draw_series(LineSeries::new(vec![(v, ry.0), (v, ry.1)], NOMINAL.stroke_width(1)))?;
            }
            if let Some(v) = data.nominal[row].filter(|v| *v >= ry.0 && *v <= ry.1) {
                chart.draw_series(LineSeries::new(vec![(rx.0, v), (rx.1, v)], NOMINAL.stroke_width(1)))?;
            }
            frame(&mut chart, rx, ry)?;
        }
    }
    Ok(())
}

/// A thin black frame around the plot area.
fn frame<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    rx: (f64, f64),
    ry: (f64, f64),
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(rx.0, ry.0), (rx.1, ry.0), (rx.1, ry.1), (rx.0, ry.1), (rx.0, ry.0)],
        BLACK.stroke_width(1),
    )))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_and_density_count_every_sample() {
        let xs = [0.0, 0.5, 1.0, 1.0];
        assert_eq!(histogram(&xs, (0.0, 1.0), 2), vec![1.0, 3.0]);
        let dens = density_2d(&xs, &xs, (0.0, 1.0), (0.0, 1.0), 4, 0.0);
        assert_eq!(dens.iter().copied().fold(0.0, f64::max), 1.0);
        assert_eq!(dens[3 * 4 + 3], 1.0);
        let lv = likelihood_levels(&[f64::NEG_INFINITY, -10.0, -1.0]);
        assert_eq!(lv[0], 0.0);
        assert_eq!(lv[2], 1.0);
    }

    #[test]
    fn ranges_are_padded_and_never_empty() {
        let (lo, hi) = axis_range(&[1.0, 2.0]);
        assert!(lo < 1.0 && hi > 2.0);
        let (lo, hi) = axis_range(&[3.0, 3.0]);
        assert!(lo < 3.0 && hi > 3.0);
        assert_eq!(axis_range(&[]), (0.0, 1.0));
    }
}
