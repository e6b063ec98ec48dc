//! Text for pictures: the bundled DejaVu Sans (`assets/fonts/DejaVuSans.ttf`, Bitstream Vera
//! licence in `assets/fonts/LICENSE-DejaVu.txt`) rasterised with `ab_glyph`. A string is laid
//! out on one line (advances and kerning, glyphs on whole pixels so small sizes stay crisp), its
//! glyph coverage accumulated into one `Vec<f32>`, and only then turned into a tensor.
use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use std::sync::OnceLock;
use tch::{Kind, Tensor};

static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        FontRef::try_from_slice(FONT_BYTES).expect("the bundled assets/fonts/DejaVuSans.ttf parses")
    })
}

/// Glyph coverage of one line of text, `height` × `width` row-major in [0, 1].
#[derive(Debug, Clone)]
pub struct TextMask {
    pub height: usize,
    pub width: usize,
    pub coverage: Vec<f32>,
}

impl TextMask {
    /// The coverage as a `[1, height, width]` f32 tensor.
    pub fn to_tensor(&self) -> Tensor {
        Tensor::from_slice(&self.coverage).view([1, self.height as i64, self.width as i64])
    }
}

/// Height in pixels of a line of text at `px` (ascent + descent, rounded up).
pub fn line_height(px: f32) -> usize {
    let f = font().as_scaled(PxScale::from(px));
    (f.ascent() - f.descent()).ceil().max(1.0) as usize
}

/// Glyph origins (whole pixels) and the advance width of `text` at `px`.
fn layout(text: &str, px: f32) -> (Vec<ab_glyph::Glyph>, usize) {
    let f = font().as_scaled(PxScale::from(px));
    let baseline = f.ascent().round();
    let mut caret = 0.0f32;
    let mut prev = None;
    let mut glyphs = Vec::with_capacity(text.len());
    for ch in text.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            caret += f.kern(p, id);
        }
        glyphs.push(id.with_scale_and_position(f.scale(), point(caret.round(), baseline)));
        caret += f.h_advance(id);
        prev = Some(id);
    }
    (glyphs, caret.ceil().max(0.0) as usize)
}

/// Width in pixels of `text` at `px` (its advance).
pub fn text_width(text: &str, px: f32) -> usize {
    layout(text, px).1
}

/// Rasterise `text` at `px` into a [`TextMask`] of [`line_height`] × [`text_width`] (ink outside
/// that box, e.g. a glyph's overhang, is clipped).
pub fn rasterise(text: &str, px: f32) -> TextMask {
    let (glyphs, width) = layout(text, px);
    let height = line_height(px);
    let mut coverage = vec![0f32; height * width];
    let f = font();
    for g in glyphs {
        let Some(o) = f.outline_glyph(g) else {
            continue; // a space
        };
        let b = o.px_bounds();
        let (x0, y0) = (b.min.x as i64, b.min.y as i64);
        o.draw(|x, y, c| {
            let (px, py) = (x0 + x as i64, y0 + y as i64);
            if (0..width as i64).contains(&px) && (0..height as i64).contains(&py) {
                let v = &mut coverage[py as usize * width + px as usize];
                *v = (*v + c).min(1.0);
            }
        });
    }
    TextMask {
        height,
        width,
        coverage,
    }
}

/// A `[3, 1, 1]` f32 colour.
fn colour(rgb: [u8; 3]) -> Tensor {
    Tensor::from_slice(&rgb.map(f32::from)).view([3, 1, 1])
}

/// `text` at `px` as a label strip: a `[3, line_height, text_width]` u8 tensor, `fg` on `bg`.
pub fn label_strip(text: &str, px: f32, fg: [u8; 3], bg: [u8; 3]) -> Tensor {
    let m = rasterise(text, px).to_tensor();
    let bg = colour(bg);
    let img = &bg + (colour(fg) - &bg) * m;
    img.round().clamp(0.0, 255.0).to_kind(Kind::Uint8)
}

/// Draw `text` at `px` in `fg` onto `canvas` (`[3, H, W]` u8 on the CPU), its top-left corner
/// at (`x`, `y`), blended by glyph coverage with what is there; clipped to the canvas.
pub fn draw_text(canvas: &Tensor, text: &str, x: i64, y: i64, px: f32, fg: [u8; 3]) {
    let m = rasterise(text, px);
    let (ch, cw) = (canvas.size()[1], canvas.size()[2]);
    let (x0, y0) = (x.max(0), y.max(0));
    let x1 = (x + m.width as i64).min(cw);
    let y1 = (y + m.height as i64).min(ch);
    if x1 <= x0 || y1 <= y0 {
        return;
    }
    let cov = m
        .to_tensor()
        .narrow(1, y0 - y, y1 - y0)
        .narrow(2, x0 - x, x1 - x0);
    let mut dst = canvas.narrow(1, y0, y1 - y0).narrow(2, x0, x1 - x0);
    let under = dst.to_kind(Kind::Float);
    let blended = &under + (colour(fg) - &under) * cov;
    dst.copy_(&blended.round().clamp(0.0, 255.0).to_kind(Kind::Uint8));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distinct RGB triples of a `[3, h, w]` u8 tensor.
    fn colours(t: &Tensor) -> std::collections::BTreeSet<[i64; 3]> {
        let (_, h, w) = t.size3().unwrap();
        let v =
            Vec::<i64>::try_from(t.to_kind(Kind::Int64).permute([1, 2, 0]).flatten(0, -1)).unwrap();
        assert_eq!(v.len() as i64, h * w * 3);
        v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()
    }

    #[test]
    fn label_strips_show_ink_and_differ_per_string() {
        let (fg, bg) = ([255, 255, 255], [0, 0, 0]);
        let a = label_strip("t+1", 13.0, fg, bg);
        assert_eq!(a.size()[0], 3);
        assert_eq!(a.size()[1], line_height(13.0) as i64);
        assert_eq!(a.size()[2], text_width("t+1", 13.0) as i64);
        let c = colours(&a);
        assert!(c.len() > 2, "anti-aliased ink, not one colour: {c:?}");
        assert!(c.contains(&[0, 0, 0]), "background shows");
        let ink = a.to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
        assert!(ink > 10.0, "some pixels are inked (mean {ink})");
        // same width, other glyph
        let b = label_strip("t+3", 13.0, fg, bg);
        assert_eq!(a.size(), b.size());
        assert!(!a.equal(&b), "another string gives another strip");
        assert!(!label_strip("car", 13.0, fg, bg).equal(&label_strip("bus", 13.0, fg, bg)));
        assert_eq!(text_width("", 13.0), 0);
        assert!(text_width("GT panoptic", 13.0) > text_width("GT", 13.0));
    }

    #[test]
    fn draw_text_blends_into_the_canvas_and_clips() {
        let canvas = Tensor::zeros([3, 20, 30], (Kind::Uint8, tch::Device::Cpu));
        draw_text(&canvas, "t−3", 2, 2, 13.0, [200, 100, 50]);
        let max = Vec::<i64>::try_from(canvas.amax([1, 2], false).to_kind(Kind::Int64)).unwrap();
        for (m, want) in max.iter().zip([200, 100, 50]) {
            assert!(*m <= want && *m as f64 >= 0.95 * want as f64, "{max:?}");
        }
        // partly and fully outside: no panic
        draw_text(&canvas, "clipped text", 25, 15, 13.0, [255, 255, 255]);
        draw_text(&canvas, "gone", -100, -100, 13.0, [255, 255, 255]);
        draw_text(&canvas, "gone", 40, 0, 13.0, [255, 255, 255]);
    }
}
