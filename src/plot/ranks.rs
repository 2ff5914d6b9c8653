//! Rank histograms of a simulation-based calibration ([`pisces_harness::sbc`]), as in Talts et al.
//! (2018): one panel per parameter, the replicates per rank bin as bars, the count every bin
//! has when the sampler is calibrated as a line, and the central 99 % interval of one bin's
//! count under calibration (Binomial(R, 1/B)) as a grey band. A ∪ shape means posteriors
//! too narrow, ∩ too wide, a slope a biased posterior.

use super::Picture;
use super::corner::DrawResult;
use pisces_harness::sbc::Calibration;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

const PANEL_W: u32 = 340;
const PANEL_H: u32 = 290;
const COLUMNS: usize = 4;
const BAR: RGBColor = RGBColor(49, 104, 142);

/// The picture of a calibration, with a title line.
pub struct RankHistograms<'a> {
    pub calibration: &'a Calibration,
    pub title: String,
    pub label: &'a dyn Fn(&str) -> String,
}

/// Write `stem.png` and `stem.svg`; returns their paths.
/// `label` gives each parameter's caption (e.g. σ/β for a relative noise level).
pub fn write_ranks(
    stem: &Path,
    calibration: &Calibration,
    title: &str,
    label: &dyn Fn(&str) -> String,
) -> anyhow::Result<Vec<PathBuf>> {
    if calibration.parameters.is_empty() {
        return Err(anyhow::anyhow!("rank histograms: no parameters"));
    }
    super::write_png_svg(stem, &RankHistograms { calibration, title: title.to_string(), label })
}

impl Picture for RankHistograms<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.calibration.parameters.len();
        let cols = n.min(COLUMNS) as u32;
        let rows = n.div_ceil(COLUMNS) as u32;
        (PANEL_W * cols + 20, PANEL_H * rows + 70)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let c = self.calibration;
        root.fill(&WHITE)?;
        root.draw(&Text::new(self.title.clone(), (10, 8), ("sans-serif", 17).into_font().color(&BLACK)))?;
        let legend = format!(
            "{} replicates, ranks among L = {} draws in {} bins · line: {:.1} per bin when calibrated · grey: its 99 % band",
            c.replicates, c.draws, c.bins, c.expected_per_bin
        );
        root.draw(&Text::new(legend, (10, 32), ("sans-serif", 12).into_font().color(&BLACK.mix(0.75))))?;
        let body = root.margin(56, 0, 10, 10);
        let n = c.parameters.len();
        let cols = n.min(COLUMNS);
        let panels = body.split_evenly((n.div_ceil(COLUMNS), cols));
        for (area, p) in panels.iter().zip(&c.parameters) {
            let caption = match p.p_value {
                Some(pv) => format!("{}   (p = {})", (self.label)(&p.name), fmt_p(pv)),
                None => (self.label)(&p.name),
            };
            let top = p.histogram.iter().copied().max().unwrap_or(0).max(c.band_99[1]) as f64 * 1.15 + 1.0;
            let width = (c.draws + 1) as f64;
            let per_bin = width / c.bins as f64;
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 15))
                .margin(8)
                .x_label_area_size(40)
                .y_label_area_size(48)
                .build_cartesian_2d(0.0..width, 0.0..top)?;
            chart
                .configure_mesh()
                .x_desc("rank of the truth")
                .y_desc("replicates")
                .x_labels(6)
                .y_labels(6)
                .x_label_formatter(&|v| format!("{}", v.round() as i64))
                .y_label_formatter(&|v| format!("{}", v.round() as i64))
                .label_style(("sans-serif", 12))
                .axis_desc_style(("sans-serif", 14))
                .light_line_style(WHITE.mix(0.0))
                .draw()?;
            let (lo, hi) = (c.band_99[0] as f64, c.band_99[1] as f64);
            chart.draw_series(std::iter::once(Rectangle::new([(0.0, lo), (width, hi)], BLACK.mix(0.12).filled())))?;
            chart.draw_series(p.histogram.iter().enumerate().map(|(b, &h)| {
                let x0 = b as f64 * per_bin;
                Rectangle::new([(x0 + 0.06 * per_bin, 0.0), (x0 + 0.94 * per_bin, h as f64)], BAR.mix(0.85).filled())
            }))?;
            let e = c.expected_per_bin;
            chart.draw_series(LineSeries::new([(0.0, e), (width, e)], BLACK.stroke_width(1)))?;
        }
        Ok(())
    }
}

/// A p-value as text: three decimals, exponent notation below 0.001.
pub fn fmt_p(p: f64) -> String {
    if p < 1e-3 { format!("{p:.1e}") } else { format!("{p:.3}") }
}
