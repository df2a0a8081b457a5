//! The one font of the tooling's images (AP plots, overlays): DejaVu Sans, embedded in the binary
//! so that no system font is needed (`assets/fonts/DejaVuSans.ttf`, unmodified from Debian's
//! `fonts-dejavu-core`; licence in `assets/fonts/LICENSE-DejaVu.txt`: Bitstream Vera / DejaVu,
//! free to use, copy and redistribute).

use ab_glyph::FontRef;

/// The TrueType bytes.
pub static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// The font, parsed (cheap: `ab_glyph` reads the tables in place).
pub fn sans() -> FontRef<'static> {
    // The embedded file is a valid TrueType font (tested), so parsing cannot fail at run time.
    FontRef::try_from_slice(DEJAVU_SANS).expect("embedded DejaVu Sans parses")
}

#[cfg(test)]
mod tests {
    #[test]
    fn embedded_font_parses() {
        let _ = super::sans();
    }
}
