//! Pictures (plotters): PNG and SVG side by side.

pub mod corner;
pub mod ranks;
pub mod stages;
pub mod swimmer;

use std::sync::Once;

/// Register the bundled DejaVu Sans font for the bitmap backend (SVG needs none).
/// Call before drawing any PNG with text.
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        // The font is bundled and valid; failure here would be a build defect.
        if plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, bytes).is_err() {
            crate::cli::eprint_line("warning: could not register the bundled font; PNG text may be missing");
        }
    });
}

/// A picture that can be drawn on any plotters backend (PNG and SVG alike).
pub trait Picture {
    /// Draw on `root`, which is `size()` pixels.
    fn draw<DB: plotters::prelude::DrawingBackend>(
        &self,
        root: &plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    ) -> corner::DrawResult
    where
        DB::ErrorType: 'static;
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32);
}

/// Write `stem.png` and `stem.svg` of `picture`; returns their paths.
pub fn write_png_svg(stem: &std::path::Path, picture: &impl Picture) -> anyhow::Result<Vec<std::path::PathBuf>> {
    use anyhow::anyhow;
    use plotters::prelude::{BitMapBackend, IntoDrawingArea, SVGBackend};
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    {
        let root = BitMapBackend::new(&png, picture.size()).into_drawing_area();
        picture.draw(&root).map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, picture.size()).into_drawing_area();
        picture.draw(&root).map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
    }
    Ok(vec![png, svg])
}
