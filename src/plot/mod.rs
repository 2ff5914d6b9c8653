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
    let size = picture.size();
    let mut rgb = png_buffer(size);
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        picture.draw(&root).map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    }
    save_png(&png, &rgb, size)?;
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        picture.draw(&root).map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
    }
    save_svg(&svg, &text)?;
    Ok(vec![png, svg])
}

/// The RGB pixel buffer a PNG of `size` is drawn into (`BitMapBackend::with_buffer`).
pub fn png_buffer((w, h): (u32, u32)) -> Vec<u8> {
    vec![0; w as usize * h as usize * 3]
}

/// Encode the drawn `rgb` buffer as PNG and write it to `path` atomically, never through a
/// symbolic link at its name (plotters' own file output follows links).
pub fn save_png(path: &std::path::Path, rgb: &[u8], (w, h): (u32, u32)) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    let encoded = (|| {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
        writer.finish()
    })();
    encoded.map_err(|e| anyhow::anyhow!("encoding {}: {e}", path.display()))?;
    pisces_core::file::write_atomic(path, &bytes).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
}

/// Write the drawn SVG `text` to `path` as [`save_png`] writes a PNG.
pub fn save_svg(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    pisces_core::file::write_atomic(path, text.as_bytes())
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
}
