//! Per-stage diagnostics of a TMCMC run: the tempering exponent q_j (log scale), the
//! Metropolis acceptance rate, and ln S_j (the log of the mean plausibility weight, whose
//! sum over stages is the log-evidence) against the stage index. PNG and SVG.
//!
//! Runs of other samplers give whatever of these their per-step records hold (Metropolis:
//! the acceptance rate per block); a panel with no values is left out.

use super::corner::{DrawResult, format_tick};
use anyhow::anyhow;
use pisces_samplers::{StepRecord, StepSummary};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One diagnostic against the step index.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Panel title.
    pub title: String,
    /// Axis name.
    pub y_label: String,
    /// (step, value) points.
    pub points: Vec<(f64, f64)>,
    /// Draw the values on a log scale (only positive values are shown).
    pub log_scale: bool,
    /// Fixed y range, if any.
    pub y_range: Option<(f64, f64)>,
}

/// What a stage-diagnostics picture shows.
#[derive(Debug, Clone, Default)]
pub struct StagePlot {
    pub title: String,
    pub series: Vec<Series>,
}

/// The series of a run's per-step summaries (`summary.json` `steps`, any sampler): the
/// tempering exponent, the acceptance rate (Metropolis: the mean over chains) and ln S,
/// against the step's number; a step without a value is left out of its series.
pub fn from_steps(steps: &[StepRecord]) -> Vec<Series> {
    let pick = |value: fn(&StepSummary) -> Option<f64>| -> Vec<(f64, f64)> {
        steps
            .iter()
            .filter_map(|s| Some((s.summary.index as f64, value(&s.summary).filter(|v| v.is_finite())?)))
            .collect()
    };
    vec![
        Series {
            title: "tempering exponent".into(),
            y_label: "q_j".into(),
            points: pick(|s| s.exponent).into_iter().filter(|p| p.1 > 0.0).collect(),
            log_scale: true,
            y_range: None,
        },
        Series {
            title: "acceptance rate".into(),
            y_label: "accepted / proposed".into(),
            points: pick(|s| s.acceptance),
            log_scale: false,
            y_range: Some((0.0, 1.0)),
        },
        Series {
            title: "log mean weight".into(),
            y_label: "ln S_j".into(),
            points: pick(|s| s.ln_s),
            log_scale: false,
            y_range: None,
        },
    ]
    .into_iter()
    .filter(|s| !s.points.is_empty())
    .collect()
}

const PANEL_W: u32 = 380;
const PANEL_H: u32 = 320;
const LINE: RGBColor = RGBColor(49, 104, 142);

/// Write `stem.png` and `stem.svg`; returns their paths.
pub fn write_stages(stem: &Path, plot: &StagePlot) -> anyhow::Result<Vec<PathBuf>> {
    if plot.series.is_empty() {
        return Err(anyhow!("stage diagnostics: nothing to plot (the run has no per-step q, acceptance or ln S)"));
    }
    let size = (PANEL_W * plot.series.len() as u32 + 20, PANEL_H + 50);
    super::register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let mut rgb = super::png_buffer(size);
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root, plot).map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    }
    super::save_png(&png, &rgb, size)?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        draw(&root, plot).map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
    }
    super::save_svg(&svg, &text)?;
    Ok(vec![png, svg])
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, plot: &StagePlot) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    root.draw(&Text::new(plot.title.clone(), (10, 8), ("sans-serif", 17).into_font().color(&BLACK)))?;
    let body = root.margin(40, 0, 10, 10);
    let panels = body.split_evenly((1, plot.series.len()));
    for (area, s) in panels.iter().zip(&plot.series) {
        draw_panel(area, s)?;
    }
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, s: &Series) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let n_max = s.points.iter().map(|p| p.0).fold(1.0, f64::max);
    let xr = 0.5..n_max + 0.5;
    let (mut lo, mut hi) =
        s.points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if let Some(r) = s.y_range {
        lo = lo.min(r.0);
        hi = hi.max(r.1);
    }
    let x_ticks = (n_max as usize).clamp(1, 10);
    let fx = |v: &f64| format!("{}", v.round() as i64);
    if s.log_scale {
        let (lo, hi) = (lo / 2.0, (hi * 1.4).max(lo * 10.0));
        let mut chart = ChartBuilder::on(area)
            .caption(&s.title, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(62)
            .build_cartesian_2d(xr, (lo..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("stage j")
            .y_desc(s.y_label.as_str())
            .x_labels(x_ticks)
            .x_label_formatter(&fx)
            .y_label_formatter(&log_label)
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        chart.draw_series(LineSeries::new(s.points.iter().copied(), LINE.stroke_width(2)))?;
        chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, LINE.filled())))?;
    } else {
        let pad = if hi > lo { 0.06 * (hi - lo) } else { 0.5_f64.max(0.1 * hi.abs()) };
        let (lo, hi) = match s.y_range {
            Some(r) if lo >= r.0 && hi <= r.1 => (r.0, r.1),
            _ => (lo - pad, hi + pad),
        };
        let fy = |v: &f64| format_tick(*v, hi - lo);
        let mut chart = ChartBuilder::on(area)
            .caption(&s.title, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(62)
            .build_cartesian_2d(xr, lo..hi)?;
        chart
            .configure_mesh()
            .x_desc("stage j")
            .y_desc(s.y_label.as_str())
            .x_labels(x_ticks)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .light_line_style(WHITE.mix(0.0))
            .draw()?;
        chart.draw_series(LineSeries::new(s.points.iter().copied(), LINE.stroke_width(2)))?;
        chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, LINE.filled())))?;
    }
    Ok(())
}

/// Label only the powers of ten of a log axis (plotters also ticks 2…9 × 10^k, whose
/// labels would overlap).
fn log_label(v: &f64) -> String {
    let e = v.log10();
    if (e - e.round()).abs() > 1e-9 {
        String::new()
    } else if e.round() == 0.0 {
        "1".to_string()
    } else {
        format!("1e{}", e.round() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pisces_samplers::metropolis::MetropolisBlock;
    use pisces_samplers::surrogate::SurrogateStage;
    use pisces_samplers::tmcmc::TmcmcStage;

    #[test]
    fn series_from_tmcmc_and_metropolis_records() {
        let stage = |stage, q, acceptance, ln_s| {
            StepRecord::new(&TmcmcStage { stage, q, acceptance, ln_s, ..Default::default() })
        };
        let s = from_steps(&[stage(1, 0.01, 0.5, -3.0), stage(2, 1.0, 0.4, -1.0)]);
        assert_eq!(s.len(), 3);
        assert_eq!(s[0].points, vec![(1.0, 0.01), (2.0, 1.0)]);
        let block = MetropolisBlock { block: 1, acceptance: vec![0.2, 0.4, f64::NAN], ..Default::default() };
        let m = from_steps(&[StepRecord::new(&block)]);
        assert_eq!(m.len(), 1);
        assert!((m[0].points[0].1 - 0.3).abs() < 1e-12);
    }

    /// A surrogate run's correction step keeps its q but is not drawn as a stage's
    /// acceptance (0) and ln S (ln mean w).
    #[test]
    fn a_surrogate_correction_is_not_a_stage() {
        let step = |stage, kind: &str, acceptance, ln_s| {
            StepRecord::new(&SurrogateStage {
                stage,
                kind: kind.into(),
                q: 1.0,
                ln_s,
                log_evidence: -3.0,
                acceptance,
                training_runs: 10,
                ..Default::default()
            })
        };
        let s = from_steps(&[step(5, "tempering", 0.4, -2.5), step(5, "correction", 0.0, -0.001)]);
        assert_eq!(s.len(), 3);
        assert_eq!(s[0].points.len(), 2, "q of both steps");
        assert_eq!(s[1].points, vec![(5.0, 0.4)], "acceptance of the stage only");
        assert_eq!(s[2].points, vec![(5.0, -2.5)], "ln S of the stage only");
    }
}
