//! Swimmer pictures: the shapes at one time with tail-end traces, the flow around them
//! (velocity arrows over a pressure colour map, like the paper's Fig. 1 and 3), and time
//! series (head-centre x against time). Each is written as PNG and SVG.
//!
//! Pure drawing: the caller computes shapes, traces and fields (`cli/simulate.rs`).

use anyhow::anyhow;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One swimmer's outline at one time.
#[derive(Debug, Clone, Default)]
pub struct Outline {
    /// Flagellum points, tail end first.
    pub flagellum: Vec<(f64, f64)>,
    /// Head points around the circle.
    pub head: Vec<(f64, f64)>,
}

/// Swimmers at one time plus the paths their tail ends and head centres took.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    /// Time of the outlines.
    pub time: f64,
    pub outlines: Vec<Outline>,
    /// Tail-end path of each swimmer.
    pub tail_traces: Vec<Vec<(f64, f64)>>,
    /// Head-centre path of each swimmer.
    pub head_traces: Vec<Vec<(f64, f64)>>,
}

/// A rectangle of the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub x: (f64, f64),
    pub y: (f64, f64),
}

impl Bounds {
    /// Smallest rectangle around every point of the scene, grown by `margin` on each side.
    pub fn around(scene: &Scene, margin: f64) -> Self {
        let mut b = Bounds { x: (f64::INFINITY, f64::NEG_INFINITY), y: (f64::INFINITY, f64::NEG_INFINITY) };
        let pts = scene
            .outlines
            .iter()
            .flat_map(|o| o.flagellum.iter().chain(&o.head))
            .chain(scene.tail_traces.iter().flatten())
            .chain(scene.head_traces.iter().flatten());
        for &(x, y) in pts {
            if x.is_finite() && y.is_finite() {
                b.x = (b.x.0.min(x), b.x.1.max(x));
                b.y = (b.y.0.min(y), b.y.1.max(y));
            }
        }
        if !b.x.0.is_finite() {
            return Bounds { x: (-1.0, 1.0), y: (-1.0, 1.0) };
        }
        Bounds { x: (b.x.0 - margin, b.x.1 + margin), y: (b.y.0 - margin, b.y.1 + margin) }
    }
    /// Width and height.
    pub fn size(&self) -> (f64, f64) {
        (self.x.1 - self.x.0, self.y.1 - self.y.0)
    }
    /// Grow the shorter side so that width / height = `aspect`.
    pub fn with_aspect(self, aspect: f64) -> Self {
        let (w, h) = self.size();
        let (cx, cy) = (0.5 * (self.x.0 + self.x.1), 0.5 * (self.y.0 + self.y.1));
        let (w, h) = if w / h > aspect { (w, w / aspect) } else { (h * aspect, h) };
        Bounds { x: (cx - 0.5 * w, cx + 0.5 * w), y: (cy - 0.5 * h, cy + 0.5 * h) }
    }
}

/// Pressure on a regular grid of cells.
#[derive(Debug, Clone)]
pub struct PressureGrid {
    pub bounds: Bounds,
    pub nx: usize,
    pub ny: usize,
    /// Value of cell (i, j) (i along x) at `j * nx + i`, sampled at the cell centre.
    pub values: Vec<f64>,
}

impl PressureGrid {
    /// Centres of the cells, in `values` order.
    pub fn centres(bounds: Bounds, nx: usize, ny: usize) -> (Vec<f64>, Vec<f64>) {
        let (w, h) = bounds.size();
        let (dx, dy) = (w / nx as f64, h / ny as f64);
        let mut xs = Vec::with_capacity(nx * ny);
        let mut ys = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                xs.push(bounds.x.0 + (i as f64 + 0.5) * dx);
                ys.push(bounds.y.0 + (j as f64 + 0.5) * dy);
            }
        }
        (xs, ys)
    }
}

/// Velocity arrows: position and velocity of each.
#[derive(Debug, Clone, Default)]
pub struct Arrows {
    pub at: Vec<(f64, f64)>,
    pub velocity: Vec<(f64, f64)>,
    /// Spacing of the arrow grid (the longest arrow is drawn this long).
    pub spacing: f64,
}

/// Points of a regular grid with spacing `spacing` inside `bounds` (half a spacing in).
pub fn grid_points(bounds: Bounds, spacing: f64) -> Vec<(f64, f64)> {
    let (w, h) = bounds.size();
    let nx = (w / spacing).floor().max(1.0) as usize;
    let ny = (h / spacing).floor().max(1.0) as usize;
    let (ox, oy) =
        (bounds.x.0 + 0.5 * (w - (nx - 1) as f64 * spacing), bounds.y.0 + 0.5 * (h - (ny - 1) as f64 * spacing));
    (0..ny).flat_map(|j| (0..nx).map(move |i| (ox + i as f64 * spacing, oy + j as f64 * spacing))).collect()
}

const SWIMMER_COLOURS: [RGBColor; 4] =
    [RGBColor(0, 0, 0), RGBColor(120, 40, 140), RGBColor(0, 100, 60), RGBColor(140, 80, 0)];
const TAIL_COLOUR: RGBColor = RGBColor(214, 39, 40);
const HEAD_COLOUR: RGBColor = RGBColor(31, 119, 180);

fn swimmer_colour(i: usize) -> RGBColor {
    SWIMMER_COLOURS[i % SWIMMER_COLOURS.len()]
}

/// Diverging colour map: −1 blue, 0 white, +1 red (clamped).
pub fn diverging(v: f64) -> RGBColor {
    let v = if v.is_finite() { v.clamp(-1.0, 1.0) } else { 0.0 };
    let (r, g, b) = if v >= 0.0 { (1.0, 1.0 - 0.75 * v, 1.0 - 0.8 * v) } else { (1.0 + 0.8 * v, 1.0 + 0.6 * v, 1.0) };
    RGBColor((255.0 * r) as u8, (255.0 * g) as u8, (255.0 * b) as u8)
}

/// `q`-quantile of |values| (finite ones), for clipping colour and arrow scales.
pub fn abs_quantile(values: &[f64], q: f64) -> f64 {
    let mut a: Vec<f64> = values.iter().filter(|v| v.is_finite()).map(|v| v.abs()).collect();
    if a.is_empty() {
        return 0.0;
    }
    a.sort_by(f64::total_cmp);
    a[((a.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Write `stem.png` and `stem.svg`, running the drawing body once per backend; the value
/// is the two paths (`anyhow::Result<Vec<PathBuf>>`).
macro_rules! png_and_svg {
    ($stem:expr, $size:expr, |$root:ident| $body:block) => {{
        super::register_font();
        let png = $stem.with_extension("png");
        let svg = $stem.with_extension("svg");
        let size = $size;
        let mut rgb = super::png_buffer(size);
        {
            let $root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
            let r: DrawResult = (|| {
                let $root = &$root;
                $body
            })();
            r.map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
            $root.present().map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
        }
        super::save_png(&png, &rgb, size)?;
        let mut text = String::new();
        {
            let $root = SVGBackend::with_string(&mut text, size).into_drawing_area();
            let r: DrawResult = (|| {
                let $root = &$root;
                $body
            })();
            r.map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
            $root.present().map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
        }
        super::save_svg(&svg, &text)?;
        Ok::<Vec<PathBuf>, anyhow::Error>(vec![png, svg])
    }};
}

/// Picture size for `bounds` at equal axis scales (plot area about `width` pixels wide).
fn size_for(bounds: Bounds, width: u32, extra_w: u32) -> (u32, u32) {
    let (w, h) = bounds.size();
    let plot_h = (width as f64 * h / w).round() as u32;
    (width + extra_w + 70, plot_h + 90)
}

/// Bounds shaped so that a `size_for` picture shows them at equal axis scales.
pub fn picture_bounds(scene: &Scene, margin: f64) -> Bounds {
    let b = Bounds::around(scene, margin);
    let (w, h) = b.size();
    // Keep pictures between 3:1 landscape and 1:1.3 portrait.
    b.with_aspect((w / h).clamp(1.0 / 1.3, 3.0))
}

fn draw_scene_on<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    scene: &Scene,
    with_traces: bool,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    if with_traces {
        for (i, tr) in scene.tail_traces.iter().enumerate() {
            let s = chart.draw_series(LineSeries::new(tr.iter().copied(), TAIL_COLOUR.stroke_width(1)))?;
            if i == 0 {
                s.label("tail-end path").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], TAIL_COLOUR));
            }
        }
        for (i, tr) in scene.head_traces.iter().enumerate() {
            let s = chart.draw_series(LineSeries::new(tr.iter().copied(), HEAD_COLOUR.stroke_width(1)))?;
            if i == 0 {
                s.label("head-centre path").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], HEAD_COLOUR));
            }
        }
    }
    for (i, o) in scene.outlines.iter().enumerate() {
        let c = swimmer_colour(i);
        chart.draw_series(LineSeries::new(o.flagellum.iter().copied(), c.stroke_width(2)))?;
        let mut ring = o.head.clone();
        if let Some(&first) = o.head.first() {
            ring.push(first);
        }
        chart.draw_series(std::iter::once(Polygon::new(o.head.clone(), c.mix(0.25).filled())))?;
        chart.draw_series(LineSeries::new(ring, c.stroke_width(2)))?;
        chart.draw_series(o.flagellum.iter().chain(&o.head).map(|&p| Circle::new(p, 2, c.filled())))?;
        if let Some(&tail) = o.flagellum.first() {
            chart.draw_series(std::iter::once(Circle::new(tail, 4, TAIL_COLOUR.filled())))?;
        }
    }
    Ok(())
}

/// The swimmers at `scene.time` with the paths of their tail ends and head centres.
pub fn write_scene(stem: &Path, scene: &Scene) -> anyhow::Result<Vec<PathBuf>> {
    let bounds = picture_bounds(scene, 0.1);
    let size = size_for(bounds, 900, 0);
    let title = format!("swimmers at t = {:.3}", scene.time);
    png_and_svg!(stem, size, |root| {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(root)
            .caption(&title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(bounds.x.0..bounds.x.1, bounds.y.0..bounds.y.1)?;
        chart.configure_mesh().x_desc("x").y_desc("y").light_line_style(WHITE.mix(0.0)).draw()?;
        draw_scene_on(&mut chart, scene, true)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font(("sans-serif", 13))
            .draw()?;
        Ok(())
    })
}

/// Pressure colour map, velocity arrows and the swimmers (with tail-end paths).
pub fn write_flow(
    stem: &Path,
    scene: &Scene,
    pressure: &PressureGrid,
    arrows: &Arrows,
) -> anyhow::Result<Vec<PathBuf>> {
    let bounds = pressure.bounds;
    let bar_w = 90;
    let (w, h) = size_for(bounds, 900, bar_w);
    // Colour limits: clip at the 97th percentile of |p| (the blobs' peaks would swamp it).
    let pmax = abs_quantile(&pressure.values, 0.97).max(f64::MIN_POSITIVE);
    let vmax = abs_quantile(&arrows.velocity.iter().map(|(u, v)| u.hypot(*v)).collect::<Vec<_>>(), 0.95)
        .max(f64::MIN_POSITIVE);
    let title = format!("flow and pressure at t = {:.3}", scene.time);
    png_and_svg!(stem, (w, h), |root| {
        root.fill(&WHITE)?;
        let (main, bar) = root.split_horizontally(w - bar_w);
        let mut chart = ChartBuilder::on(&main)
            .caption(&title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(bounds.x.0..bounds.x.1, bounds.y.0..bounds.y.1)?;
        chart.configure_mesh().x_desc("x").y_desc("y").disable_mesh().draw()?;
        let (cw, ch) = (bounds.size().0 / pressure.nx as f64, bounds.size().1 / pressure.ny as f64);
        chart.draw_series((0..pressure.ny).flat_map(|j| (0..pressure.nx).map(move |i| (i, j))).map(|(i, j)| {
            let x0 = bounds.x.0 + i as f64 * cw;
            let y0 = bounds.y.0 + j as f64 * ch;
            let c = diverging(pressure.values[j * pressure.nx + i] / pmax);
            Rectangle::new([(x0, y0), (x0 + cw, y0 + ch)], c.filled())
        }))?;
        // Arrows: length ∝ speed, capped at the grid spacing (95th percentile speed).
        let grey = RGBColor(40, 40, 40);
        for (&(x, y), &(u, v)) in arrows.at.iter().zip(&arrows.velocity) {
            let s = u.hypot(v);
            if !(s.is_finite() && s > 0.0) {
                continue;
            }
            let len = 0.9 * arrows.spacing * (s / vmax).min(1.0);
            let (ex, ey) = (u / s, v / s);
            let (tx, ty) = (x + len * ex, y + len * ey);
            let hl = 0.35 * len;
            let (nx, ny) = (-ey, ex);
            let left = (tx - hl * ex + 0.5 * hl * nx, ty - hl * ey + 0.5 * hl * ny);
            let right = (tx - hl * ex - 0.5 * hl * nx, ty - hl * ey - 0.5 * hl * ny);
            chart.draw_series(std::iter::once(PathElement::new(vec![(x, y), (tx, ty)], grey.stroke_width(1))))?;
            chart.draw_series(std::iter::once(Polygon::new(vec![(tx, ty), left, right], grey.filled())))?;
        }
        draw_scene_on(&mut chart, scene, true)?;

        // Colour bar.
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(45)
            .margin_bottom(47)
            .margin_right(8)
            .y_label_area_size(55)
            .caption("p", ("sans-serif", 16))
            .build_cartesian_2d(0.0..1.0, -pmax..pmax)?;
        cb.configure_mesh()
            .disable_x_axis()
            .disable_mesh()
            .y_labels(7)
            .y_label_formatter(&|v| format!("{v:.2e}"))
            .draw()?;
        let n = 100;
        cb.draw_series((0..n).map(|k| {
            let a = -pmax + 2.0 * pmax * k as f64 / n as f64;
            let b = -pmax + 2.0 * pmax * (k + 1) as f64 / n as f64;
            Rectangle::new([(0.0, a), (1.0, b)], diverging(0.5 * (a + b) / pmax).filled())
        }))?;
        Ok(())
    })
}

/// Line plot of several named series against a common x (e.g. head-centre x against t).
pub fn write_series(
    stem: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> anyhow::Result<Vec<PathBuf>> {
    let pts = || series.iter().flat_map(|(_, s)| s.iter()).filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0).max(1e-9);
    let (y0, y1) = (y0 - pad, y1 + pad);
    png_and_svg!(stem, (900, 500), |root| {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw()?;
        for (i, (name, s)) in series.iter().enumerate() {
            let c = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(s.iter().copied(), c.stroke_width(2)))?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        }
        if series.len() > 1 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .label_font(("sans-serif", 13))
                .draw()?;
        }
        Ok(())
    })
}
