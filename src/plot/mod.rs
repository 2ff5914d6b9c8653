//! Pictures (plotters): PNG and SVG side by side.

pub mod corner;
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
