//! The plots' drawing backend: plotters' in-memory bitmap, with text drawn by this module.
//!
//! Owns glyph placement only; every other drawing call goes straight to `BitMapBackend`. It
//! refuses system fonts: the text is DejaVu Sans embedded through the `dejavu` crate.
//!
//! The design decision a reader would question: why not let plotters draw the text? Its
//! `ab_glyph` renderer ignores each glyph's left side bearing (so "AprilTag" reads "Apri lTag")
//! and puts the baseline half a font size below the anchor, so capitals stick out above the
//! text's box and titles are clipped at the top of the image. plotters still lays text out
//! (the text box comes from `layout_box`, so anchors and label areas agree with the chart); this
//! backend only places the glyphs inside that box: the pen advances by the font's advances and
//! kerning, each glyph is drawn at its own bounds, and the baseline sits so that capitals are
//! centred in the box.

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use plotters::prelude::BitMapBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
    FontStyle,
};

/// The embedded faces, parsed once.
pub(super) struct Fonts {
    regular: FontRef<'static>,
    bold: FontRef<'static>,
}

/// The embedded DejaVu Sans faces, or `None` if they fail to parse (a broken build).
pub(super) fn fonts() -> Option<&'static Fonts> {
    static FONTS: OnceLock<Option<Fonts>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            Some(Fonts {
                regular: FontRef::try_from_slice(dejavu::sans::regular()).ok()?,
                bold: FontRef::try_from_slice(dejavu::sans::bold()).ok()?,
            })
        })
        .as_ref()
}

/// `BitMapBackend` with correctly placed text.
pub(super) struct TextBackend<'a> {
    inner: BitMapBackend<'a>,
    fonts: &'static Fonts,
}

impl<'a> TextBackend<'a> {
    /// Draws into `buf`, an RGB buffer of `size` pixels.
    pub(super) fn new(buf: &'a mut [u8], size: (u32, u32), fonts: &'static Fonts) -> Self {
        TextBackend {
            inner: BitMapBackend::with_buffer(buf, size),
            fonts,
        }
    }
}

type BackendResult<E> = Result<(), DrawingErrorKind<E>>;

impl<'a> DrawingBackend for TextBackend<'a> {
    type ErrorType = <BitMapBackend<'a> as DrawingBackend>::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> BackendResult<Self::ErrorType> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> BackendResult<Self::ErrorType> {
        self.inner.present()
    }

    fn draw_pixel(&mut self, p: BackendCoord, c: BackendColor) -> BackendResult<Self::ErrorType> {
        self.inner.draw_pixel(p, c)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> BackendResult<Self::ErrorType> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> BackendResult<Self::ErrorType> {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn draw_text<TStyle: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &TStyle,
        pos: BackendCoord,
    ) -> BackendResult<Self::ErrorType> {
        let color = style.color();
        if color.alpha == 0.0 || text.is_empty() {
            return Ok(());
        }
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (box_w, box_h) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -box_w,
            HPos::Center => -box_w / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -box_h / 2,
            VPos::Bottom => -box_h,
        };
        let font = match style.style() {
            FontStyle::Bold => &self.fonts.bold,
            _ => &self.fonts.regular,
        };
        let scaled = font.as_scaled(PxScale::from(style.size() as f32));
        let cap_height_px = scaled
            .outline_glyph(scaled.scaled_glyph('H'))
            .map_or(scaled.ascent() * 0.75, |g| -g.px_bounds().min.y);
        let baseline = box_h as f32 / 2.0 + cap_height_px / 2.0;
        let transform = style.transform();
        let (w, h) = self.get_size();
        let mut pen = 0.0f32;
        let mut prev = None;
        let mut failure = None;
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(p) = prev {
                pen += scaled.kern(p, id);
            }
            prev = Some(id);
            let glyph = id.with_scale_and_position(scaled.scale(), point(pen, baseline));
            pen += scaled.h_advance(id);
            let Some(outline) = scaled.outline_glyph(glyph) else {
                continue; // a space
            };
            let bounds = outline.px_bounds();
            let inner = &mut self.inner;
            outline.draw(|gx, gy, coverage| {
                if failure.is_some() || coverage <= 0.0 {
                    return;
                }
                let x = bounds.min.x as i32 + gx as i32 + dx;
                let y = bounds.min.y as i32 + gy as i32 + dy;
                let (x, y) = transform.transform(x, y);
                let (x, y) = (pos.0 + x, pos.1 + y);
                if x >= 0 && y >= 0 && x < w as i32 && y < h as i32 {
                    let c = BackendColor {
                        alpha: color.alpha * f64::from(coverage.min(1.0)),
                        rgb: color.rgb,
                    };
                    if let Err(e) = inner.draw_pixel((x, y), c) {
                        failure = Some(e);
                    }
                }
            });
        }
        failure.map_or(Ok(()), Err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::prelude::*;
    use plotters::style::text_anchor::Pos;

    /// Anti-aliasing may put faint ink one pixel outside the box.
    const INK_SLACK_PX: i32 = 1;
    /// A pixel this dark (any channel below it) is ink, not background or faint fringe.
    const INK_LEVEL: u8 = 160;

    /// The ink bounding box of `text` drawn at `pos` with `anchor`: (min x, min y, max x, max y).
    fn ink_box(
        text: &str,
        size: u32,
        pos: (i32, i32),
        anchor: Pos,
    ) -> Option<(i32, i32, i32, i32)> {
        // Layout needs the font registered with plotters, as the plots do.
        crate::record::plots::tests_support_register_font();
        let fonts = fonts().expect("embedded fonts parse");
        let (w, h) = (400u32, 120u32);
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = TextBackend::new(&mut buf, (w, h), fonts).into_drawing_area();
            let style = TextStyle::from(("sans-serif", size).into_font()).pos(anchor);
            root.draw(&Text::new(text, pos, style)).expect("draws");
            root.present().expect("presents");
        }
        let mut found: Option<(i32, i32, i32, i32)> = None;
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let i = (y as usize * w as usize + x as usize) * 3;
                if buf[i..i + 3].iter().any(|c| *c < INK_LEVEL) {
                    found = Some(match found {
                        None => (x, y, x, y),
                        Some((a, b, c, d)) => (a.min(x), b.min(y), c.max(x), d.max(y)),
                    });
                }
            }
        }
        found
    }

    #[test]
    fn capitals_start_at_a_top_anchor() {
        let top_left = Pos::new(HPos::Left, VPos::Top);
        let (x0, y0, _, y1) = ink_box("HEIGHT", 40, (20, 30), top_left).expect("ink");
        // The ink starts at the anchor (not above it, which clipped titles), and the capitals
        // are most of the font size tall.
        assert!(
            y0 >= 30 - INK_SLACK_PX,
            "ink starts at y {y0}, above the anchor 30"
        );
        assert!(y0 <= 30 + 8, "ink starts at y {y0}, far below the anchor");
        assert!(y1 - y0 > 20, "capitals only {} px tall", y1 - y0);
        assert!(
            (20 - INK_SLACK_PX..=20 + 6).contains(&x0),
            "ink starts at x {x0}"
        );
    }

    #[test]
    fn centred_text_is_centred_on_its_anchor() {
        let centre = Pos::new(HPos::Center, VPos::Center);
        let (x0, y0, x1, y1) = ink_box("HXH", 30, (200, 60), centre).expect("ink");
        let (cx, cy) = ((x0 + x1) / 2, (y0 + y1) / 2);
        // Within 3 px: the layout box is whole pixels and capitals are symmetric.
        assert!((cx - 200).abs() <= 3, "centre x {cx}");
        assert!((cy - 60).abs() <= 3, "centre y {cy}");
    }

    #[test]
    fn glyphs_keep_their_side_bearings() {
        // "l" has a wide left side bearing in DejaVu Sans; drawn without it, "ll" would start
        // at the anchor. With it, the ink starts about 0.09 em to the right.
        let top_left = Pos::new(HPos::Left, VPos::Top);
        let (x0, _, _, _) = ink_box("ll", 60, (50, 10), top_left).expect("ink");
        assert!(
            x0 >= 50 + 3,
            "ink of \"ll\" starts at x {x0}: bearing dropped"
        );
    }
}
