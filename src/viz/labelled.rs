//! The labelled forecast picture ([`labelled_grid`]): past frames, per-horizon rows with their
//! names, column headings, a depth colour bar in metres and a class legend.
use super::text::{draw_text, line_height, text_width};
use super::{depth_colormap_range, panoptic_colormap};
use crate::data::labels::LabelSet;
use crate::metrics::column::Column;
use tch::{Device, Kind, Tensor};

/// Text size in pixels of every label of the picture.
pub const FONT_PX: f32 = 13.0;
/// Cells of feeds lower than this are upscaled ×2 (nearest).
const UPSCALE_BELOW: i64 = 128;
const MARGIN: i64 = 8;
const GAP: i64 = 4;
/// Vertical space between the sections (past frames, horizons, colour bar, legend).
const SECTION_GAP: i64 = 10;
const BG: [u8; 3] = [18, 18, 18];
const FG: [u8; 3] = [235, 235, 235];
const DIM: [u8; 3] = [150, 150, 150];
/// A missing cell (a GT row where this column has none).
const NA: [u8; 3] = [60, 60, 60];
const SWATCH: i64 = 12;
const BAR_HEIGHT: i64 = 14;
const TICK: i64 = 4;
/// Narrowest colour bar in pixels.
const MIN_BAR: i64 = 320;
/// Nearest depth of the colour map when the far end lies beyond `NEAR_RAISE_FAR`.
const DISPLAY_NEAR_M: f64 = 1.0;
const NEAR_RAISE_FAR: f64 = 10.0;

/// The rows of a horizon column, top to bottom.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Row {
    Frame,
    GtPanoptic,
    Panoptic,
    GtDepth,
    Depth,
}

impl Row {
    /// The row's name; the depth row says whether its depth is median-scaled to the GT (as the
    /// metrics score self-supervised depth) or drawn as predicted.
    fn label(self, cols: &[Column]) -> &'static str {
        match self {
            Row::Frame => "frame t+Δ",
            Row::GtPanoptic => "GT panoptic",
            Row::Panoptic => "panoptic",
            Row::GtDepth => "GT depth",
            Row::Depth => {
                let scaled = cols.iter().filter(|c| c.median_scaled).count();
                if scaled == 0 {
                    DEPTH_UNSCALED
                } else if scaled == cols.len() {
                    DEPTH_SCALED
                } else {
                    DEPTH_SOME_SCALED
                }
            }
        }
    }
}

const DEPTH_UNSCALED: &str = "depth (unscaled)";
const DEPTH_SCALED: &str = "depth (median-scaled)";
const DEPTH_SOME_SCALED: &str = "depth (scaled with GT)";

const INPUT_LABEL: &str = "input";
const BAR_LABEL: &str = "depth (m)";
const LEGEND_STUFF: &str = "stuff:";
const LEGEND_THINGS: &str = "things:";

/// The colour-map range (near, far) of the depth cells and the bar, both drawn with
/// [`depth_colormap_range`]: `near` is the range's own minimum, raised to 1 m (`DISPLAY_NEAR_M`) when
/// the far end is beyond 10 m (`NEAR_RAISE_FAR`) (the models' 0.1 m would spend a third of the colours
/// on depths a street scene does not have).
pub fn display_range(depth_range_m: (f64, f64)) -> (f64, f64) {
    let (lo, hi) = depth_range_m;
    let lo = if lo.is_finite() && lo > 0.0 { lo } else { 0.1 };
    let hi = if hi.is_finite() && hi > lo {
        hi
    } else {
        lo * 100.0
    };
    let near = if hi > NEAR_RAISE_FAR {
        lo.max(DISPLAY_NEAR_M)
    } else {
        lo
    };
    (near, hi)
}

/// [`depth_colormap_range`]'s colour parameter of a depth (1 at `near`, 0 at `far`).
fn colour_param(d: f64, near: f64, far: f64) -> f64 {
    ((far / d).ln() / (far / near).ln()).clamp(0.0, 1.0)
}

/// A horizontal depth colour bar: near on the left, far on the right, its columns linear in
/// the colour map's parameter (log depth); `ticks` are (metres, x) with the bar's column x
/// coloured exactly as [`depth_colormap_range`] colours that depth.
pub struct DepthBar {
    /// `[3, BAR_HEIGHT, width]` u8
    pub image: Tensor,
    pub ticks: Vec<(f64, i64)>,
}

/// Tick candidates in metres: 1-2-5 steps, and 80 m (the KITTI evaluation cap).
fn tick_candidates() -> Vec<f64> {
    let mut v = vec![];
    for e in -1..=3 {
        for m in [1.0, 2.0, 5.0] {
            v.push(m * 10f64.powi(e));
        }
    }
    v.push(80.0);
    v.sort_by(f64::total_cmp);
    v
}

/// The tick's number as printed ("0.5", "10", "80").
fn tick_text(d: f64) -> String {
    if d >= 1.0 {
        format!("{}", d.round() as i64)
    } else {
        format!("{d:.1}")
    }
}

/// The colour bar of [`display_range`]`(depth_range_m)`, `width` pixels wide. A tick's number
/// is centred on it but kept within the bar ([`tick_text_x`]); ticks whose numbers would come
/// closer than 6 px to the previous one's are left out.
pub fn depth_bar(width: i64, depth_range_m: (f64, f64)) -> DepthBar {
    let (near, far) = display_range(depth_range_m);
    let width = width.max(2);
    let x_of = |d: f64| ((1.0 - colour_param(d, near, far)) * (width - 1) as f64).round() as i64;
    let mut depth: Vec<f32> = (0..width)
        .map(|x| {
            let v = 1.0 - x as f64 / (width - 1) as f64;
            (far * (near / far).powf(v)) as f32
        })
        .collect();
    let mut ticks: Vec<(f64, i64)> = vec![];
    let mut last_right = i64::MIN;
    for d in tick_candidates()
        .into_iter()
        .filter(|&d| d >= near * 0.999 && d <= far * 1.001)
    {
        let x = x_of(d).clamp(0, width - 1);
        let tw = text_width(&tick_text(d), FONT_PX) as i64;
        let left = tick_text_x(x, tw, width);
        if left < last_right + 6 {
            continue;
        }
        last_right = left + tw;
        depth[x as usize] = d as f32;
        ticks.push((d, x));
    }
    let row = depth_colormap_range(
        &Tensor::from_slice(&depth).view([1, 1, 1, width]),
        near,
        far,
    )
    .get(0);
    DepthBar {
        image: row.expand([3, BAR_HEIGHT, width], false).contiguous(),
        ticks,
    }
}

/// Left edge of a tick number `tw` px wide: centred on the tick at `x`, moved inwards where it
/// would overhang either end of a bar `width` px wide.
fn tick_text_x(x: i64, tw: i64, width: i64) -> i64 {
    (x - tw / 2).clamp(0, (width - tw).max(0))
}

/// The last two dims of `t` (a 1-d tensor is one row).
fn plane_size(t: &Tensor) -> (i64, i64) {
    match t.size().as_slice() {
        [.., h, w] => (*h, *w),
        [w] => (1, *w),
        [] => (1, 1),
    }
}

/// `t` on the CPU as `[lead, H, W]` from its last two dims (so `[H, W]` and `[1, H, W]` both
/// work for one-channel maps, `[3, H, W]` and `[1, 3, H, W]` for frames); of more planes the
/// first `lead` are taken, a single plane is repeated.
fn trailing(t: &Tensor, lead: i64) -> Tensor {
    let (h, w) = plane_size(t);
    let t = t.to_device(Device::Cpu).reshape([-1, h, w]);
    if t.size()[0] >= lead {
        t.narrow(0, 0, lead)
    } else {
        t.narrow(0, 0, 1).expand([lead, h, w], false)
    }
}

/// `[3, H, W]` f32 in [0, 1] -> u8.
fn frame_u8(f: &Tensor) -> Tensor {
    (trailing(f, 3).to_kind(Kind::Float) * 255.0)
        .clamp(0.0, 255.0)
        .round()
        .to_kind(Kind::Uint8)
}

/// `[H, W]` class·1000 + instance (i64 or float) -> `[3, H, W]` u8.
fn panoptic_u8(p: &Tensor, labels: LabelSet) -> Tensor {
    let p = trailing(p, 1);
    let p = if p.is_floating_point() {
        p.round().to_kind(Kind::Int64)
    } else {
        p.to_kind(Kind::Int64)
    };
    panoptic_colormap(&p, labels).get(0)
}

/// Sparse depth made visible: a pixel without depth takes the nearest depth of its 3×3
/// neighbourhood (pictures only), so that LiDAR points show as dots rather than single pixels.
fn densify(depth: &Tensor) -> Tensor {
    let d = depth.to_kind(Kind::Float).unsqueeze(0); // [1, 1, H, W]
    let valid = d.gt(0.0);
    let inv = d.clamp_min(1e-6).reciprocal() * valid.to_kind(Kind::Float);
    let near = inv.max_pool2d([3, 3], [1, 1], [1, 1], [1, 1], false);
    let fill = near.clamp_min(1e-6).reciprocal() * near.gt(0.0).to_kind(Kind::Float);
    d.where_self(&valid, &fill).get(0)
}

/// `[1, H, W]` metres -> `[3, H, W]` u8 with the fixed colour map of `range` ([`display_range`]).
fn depth_u8(d: &Tensor, range: (f64, f64), sparse: bool) -> Tensor {
    let d = trailing(d, 1).to_kind(Kind::Float);
    let d = if sparse { densify(&d) } else { d };
    depth_colormap_range(&d.unsqueeze(0), range.0, range.1).get(0)
}

/// Solid `[3, h, w]` u8.
fn solid(rgb: [u8; 3], h: i64, w: i64) -> Tensor {
    Tensor::from_slice(&rgb)
        .view([3, 1, 1])
        .expand([3, h, w], false)
        .contiguous()
}

/// Copy `img` `[3, h, w]` into `canvas` at (`x`, `y`), resized (nearest) to `h` × `w` first
/// when it has another size.
fn paste(canvas: &Tensor, img: &Tensor, x: i64, y: i64, h: i64, w: i64) {
    let img = img.to_device(Device::Cpu);
    let s = img.size();
    let img = if (s[1], s[2]) == (h, w) {
        img
    } else if h == 2 * s[1] && w == 2 * s[2] {
        img.repeat_interleave_self_int(2, Some(1), None)
            .repeat_interleave_self_int(2, Some(2), None)
    } else {
        img.to_kind(Kind::Float)
            .unsqueeze(0)
            .upsample_nearest2d([h, w], None, None)
            .get(0)
            .round()
            .to_kind(Kind::Uint8)
    };
    let mut dst = canvas.narrow(1, y, h).narrow(2, x, w);
    dst.copy_(&img.to_kind(Kind::Uint8));
}

fn fill(canvas: &Tensor, rgb: [u8; 3], x: i64, y: i64, h: i64, w: i64) {
    let mut dst = canvas.narrow(1, y, h).narrow(2, x, w);
    dst.copy_(&solid(rgb, h, w));
}

/// Text centred horizontally on `cx`.
fn draw_centred(canvas: &Tensor, text: &str, cx: i64, y: i64, rgb: [u8; 3]) {
    let w = text_width(text, FONT_PX) as i64;
    draw_text(canvas, text, cx - w / 2, y, FONT_PX, rgb);
}

/// One entry of the legend: an optional swatch and a text.
struct LegendItem {
    swatch: Option<[u8; 3]>,
    text: &'static str,
    /// starts a new line
    new_line: bool,
}

fn legend_items(labels: LabelSet) -> Vec<LegendItem> {
    let classes = labels.classes();
    let mut items = vec![LegendItem {
        swatch: None,
        text: LEGEND_STUFF,
        new_line: false,
    }];
    let entry = |c: &crate::data::labels::ClassInfo| LegendItem {
        swatch: Some(c.color),
        text: c.name,
        new_line: false,
    };
    items.extend(classes.iter().filter(|c| !c.thing).map(entry));
    items.push(LegendItem {
        swatch: Some([0, 0, 0]),
        text: "void",
        new_line: false,
    });
    items.push(LegendItem {
        swatch: None,
        text: LEGEND_THINGS,
        new_line: true,
    });
    items.extend(classes.iter().filter(|c| c.thing).map(entry));
    items
}

/// Where the parts of the picture lie (for the tests).
#[derive(Debug, Clone)]
pub struct Layout {
    pub height: i64,
    pub width: i64,
    /// the cell size after upscaling
    pub cell: (i64, i64),
    /// (x, y) of the colour bar's top-left corner
    pub bar_origin: (i64, i64),
    /// the bar's ticks (metres, x within the bar)
    pub bar_ticks: Vec<(f64, i64)>,
    /// first and one-past-last row of the legend
    pub legend_rows: (i64, i64),
}

/// The labelled forecast picture of one sample, `[3, H', W']` u8 on the CPU.
///
/// Layout, top to bottom, on a near-black background with light text:
/// - the past frames `inputs` (oldest first) in one row labelled "input", each headed "t−k"
///   (… "t−1", "t");
/// - one column per entry of `cols`, headed "t+Δ", with the rows "frame t+Δ" (when any column
///   has `gt_image`), "GT panoptic" (any `gt_panoptic`), "panoptic", "GT depth" (any
///   `gt_depth`), "depth", each named at its left; a column without the GT of a row that
///   another column has shows a dark grey cell marked "n/a";
/// - a depth colour bar "depth (m)", near (bright) on the left to far on the right, with ticks
///   in metres (1-2-5 steps and 80 m, within the range);
/// - the class legend: a swatch and the name of each class of `labels`, stuff first (with
///   void, black), then things on a new line, wrapped to the picture's width.
///
/// Cells have the size of the first input (or of the first column's panoptic map); any cell of
/// another size is resized to it (nearest). Feeds lower than 128 px are upscaled ×2 (nearest) so
/// that the 13 px labels stay in proportion. Depth (predicted and GT) and the bar use one fixed
/// colour map, `depth_colormap_range(d, near, far)` with `(near, far) =
/// display_range(depth_range_m)` (log inverse depth; not normalised per image), so frames of a
/// video compare; GT depth pixels without a value take the nearest depth of their 3×3
/// neighbourhood so that sparse LiDAR stays visible.
///
/// The size depends only on the cell size, the numbers of inputs and columns, which GT rows
/// appear and the label set, so the pictures of a video with the same structure have one size
/// (as [`crate::viz::write_gif`] needs).
pub fn labelled_grid(
    inputs: &[Tensor],
    cols: &[Column],
    labels: LabelSet,
    depth_range_m: (f64, f64),
) -> Tensor {
    labelled_grid_layout(inputs, cols, labels, depth_range_m).0
}

/// [`labelled_grid`] of inputs `frames_per_step` video frames apart: headed `t−3s` … `t`
/// (`stream` of a `data.frame_stride` model; the columns' `horizon` is in video frames too).
pub fn labelled_grid_every(
    inputs: &[Tensor],
    frames_per_step: i64,
    cols: &[Column],
    labels: LabelSet,
    depth_range_m: (f64, f64),
) -> Tensor {
    grid(inputs, frames_per_step, cols, labels, depth_range_m).0
}

/// [`labelled_grid`] and where its parts lie ([`Layout`], for tests and callers that crop).
pub fn labelled_grid_layout(
    inputs: &[Tensor],
    cols: &[Column],
    labels: LabelSet,
    depth_range_m: (f64, f64),
) -> (Tensor, Layout) {
    grid(inputs, 1, cols, labels, depth_range_m)
}

fn grid(
    inputs: &[Tensor],
    frames_per_step: i64,
    cols: &[Column],
    labels: LabelSet,
    depth_range_m: (f64, f64),
) -> (Tensor, Layout) {
    let _g = tch::no_grad_guard();
    let (h, w) = if let Some(f) = inputs.first() {
        plane_size(f)
    } else if let Some(c) = cols.first() {
        plane_size(&c.panoptic)
    } else {
        (64, 192)
    };
    let scale = if h < UPSCALE_BELOW { 2 } else { 1 };
    let (ch, cw) = (h * scale, w * scale);
    let lh = line_height(FONT_PX) as i64;
    let shown = display_range(depth_range_m);

    let mut rows = vec![];
    if cols.iter().any(|c| c.gt_image.is_some()) {
        rows.push(Row::Frame);
    }
    if cols.iter().any(|c| c.gt_panoptic.is_some()) {
        rows.push(Row::GtPanoptic);
    }
    if !cols.is_empty() {
        rows.push(Row::Panoptic);
    }
    if cols.iter().any(|c| c.gt_depth.is_some()) {
        rows.push(Row::GtDepth);
    }
    if !cols.is_empty() {
        rows.push(Row::Depth);
    }

    // horizontal layout: a label column, then the cells
    let label_w = rows
        .iter()
        .map(|r| r.label(cols))
        .chain([INPUT_LABEL, BAR_LABEL])
        .map(|t| text_width(t, FONT_PX) as i64)
        .max()
        .unwrap_or(0)
        + 2 * GAP;
    let x0 = MARGIN + label_w;
    let n_cells = inputs.len().max(cols.len()) as i64;
    let cells_w = (n_cells * (cw + GAP) - GAP).max(0);
    let bar_w = (cols.len() as i64 * (cw + GAP) - GAP).max(MIN_BAR);
    let width = x0 + cells_w.max(bar_w) + MARGIN;
    let cell_x = |i: usize| x0 + i as i64 * (cw + GAP);

    // vertical layout
    let mut y = MARGIN;
    let input_y = if inputs.is_empty() {
        None
    } else {
        let heading = y;
        y += lh + 2 + ch + SECTION_GAP;
        Some(heading)
    };
    let cols_y = if cols.is_empty() {
        None
    } else {
        let heading = y;
        y += lh + 2 + rows.len() as i64 * (ch + GAP) - GAP + SECTION_GAP;
        Some(heading)
    };
    let bar_y = y;
    y += BAR_HEIGHT + TICK + lh + SECTION_GAP;
    // the legend, wrapped
    let items = legend_items(labels);
    let legend_y = y;
    let right = width - MARGIN;
    let line_h = lh + 4;
    let mut placed = vec![]; // (item, x, y)
    let (mut lx, mut ly) = (MARGIN, legend_y);
    for it in &items {
        let iw = it.swatch.map_or(0, |_| SWATCH + 4) + text_width(it.text, FONT_PX) as i64;
        if lx > MARGIN && (it.new_line || lx + iw > right) {
            lx = MARGIN;
            ly += line_h;
        }
        placed.push((it, lx, ly));
        lx += iw + 14;
    }
    let legend_end = ly + line_h;
    let height = legend_end + MARGIN - 4;

    let canvas = solid(BG, height, width);
    let text_dy = (ch - lh) / 2; // a row label's offset from its row's top

    if let Some(hy) = input_y {
        let n = inputs.len();
        for (i, f) in inputs.iter().enumerate() {
            let back = (n - 1 - i) as i64 * frames_per_step.max(1);
            let head = if back == 0 {
                "t".to_string()
            } else {
                format!("t−{back}")
            };
            draw_centred(&canvas, &head, cell_x(i) + cw / 2, hy, FG);
            paste(&canvas, &frame_u8(f), cell_x(i), hy + lh + 2, ch, cw);
        }
        draw_text(
            &canvas,
            INPUT_LABEL,
            MARGIN,
            hy + lh + 2 + text_dy,
            FONT_PX,
            FG,
        );
    }
    if let Some(hy) = cols_y {
        let top = hy + lh + 2;
        for (r, row) in rows.iter().enumerate() {
            let ry = top + r as i64 * (ch + GAP);
            draw_text(&canvas, row.label(cols), MARGIN, ry + text_dy, FONT_PX, FG);
        }
        for (i, c) in cols.iter().enumerate() {
            let cx = cell_x(i);
            draw_centred(&canvas, &format!("t+{}", c.horizon), cx + cw / 2, hy, FG);
            for (r, row) in rows.iter().enumerate() {
                let ry = top + r as i64 * (ch + GAP);
                let img = match row {
                    Row::Frame => c.gt_image.as_ref().map(frame_u8),
                    Row::GtPanoptic => c.gt_panoptic.as_ref().map(|p| panoptic_u8(p, labels)),
                    Row::Panoptic => Some(panoptic_u8(&c.panoptic, labels)),
                    Row::GtDepth => c.gt_depth.as_ref().map(|d| depth_u8(d, shown, true)),
                    Row::Depth => Some(depth_u8(&c.depth, shown, false)),
                };
                match img {
                    Some(img) => paste(&canvas, &img, cx, ry, ch, cw),
                    None => {
                        fill(&canvas, NA, cx, ry, ch, cw);
                        draw_centred(&canvas, "n/a", cx + cw / 2, ry + text_dy, DIM);
                    }
                }
            }
        }
    }
    // the colour bar
    let bar = depth_bar(bar_w, depth_range_m);
    paste(&canvas, &bar.image, x0, bar_y, BAR_HEIGHT, bar_w);
    draw_text(
        &canvas,
        BAR_LABEL,
        MARGIN,
        bar_y + (BAR_HEIGHT + TICK + lh) / 2 - lh / 2,
        FONT_PX,
        FG,
    );
    for &(d, x) in &bar.ticks {
        fill(&canvas, FG, x0 + x, bar_y + BAR_HEIGHT, TICK, 1);
        let text = tick_text(d);
        let tx = tick_text_x(x, text_width(&text, FONT_PX) as i64, bar_w);
        draw_text(
            &canvas,
            &text,
            x0 + tx,
            bar_y + BAR_HEIGHT + TICK,
            FONT_PX,
            FG,
        );
    }
    // the legend
    for &(it, lx, ly) in &placed {
        let mut tx = lx;
        if let Some(rgb) = it.swatch {
            let sy = ly + (lh - SWATCH) / 2;
            fill(&canvas, DIM, lx, sy, SWATCH, SWATCH);
            fill(&canvas, rgb, lx + 1, sy + 1, SWATCH - 2, SWATCH - 2);
            tx += SWATCH + 4;
        }
        let rgb = if it.swatch.is_some() { FG } else { DIM };
        draw_text(&canvas, it.text, tx, ly, FONT_PX, rgb);
    }
    let layout = Layout {
        height,
        width,
        cell: (ch, cw),
        bar_origin: (x0, bar_y),
        bar_ticks: bar.ticks,
        legend_rows: (legend_y, legend_end),
    };
    (canvas, layout)
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: i64 = 64;
    const W: i64 = 192;

    const F32: (Kind, Device) = (Kind::Float, Device::Cpu);

    /// A synthetic street: sky on top, a building band, road below; two cars, a person.
    fn scene(shift: i64) -> (Tensor, Tensor, Tensor) {
        let y = Tensor::arange(H, F32).view([H, 1]).expand([H, W], false);
        let x = Tensor::arange(W, F32).view([1, W]).expand([H, W], false);
        let sky = y.lt(20);
        let building = y.ge(20).logical_and(&y.lt(34));
        let car = |x0: i64, x1: i64| {
            y.ge(36)
                .logical_and(&y.lt(50))
                .logical_and(&x.ge(x0 + shift))
                .logical_and(&x.lt(x1 + shift))
        };
        let person = y
            .ge(28)
            .logical_and(&y.lt(52))
            .logical_and(&x.ge(150))
            .logical_and(&x.lt(158));
        let p = Tensor::zeros([H, W], (Kind::Int64, Device::Cpu)); // road 0
        let p = p.masked_fill(&sky, 8000).masked_fill(&building, 2000);
        let p = p
            .masked_fill(&car(20, 60), 11001)
            .masked_fill(&car(70, 100), 11002)
            .masked_fill(&person, 9001);
        let p = p.masked_fill(&y.ge(60).logical_and(&x.lt(30)), 32000); // void
                                                                        // depth: 80 m at the horizon row 34, 2.5 m at the bottom; sky none (0)
        let d = (Tensor::from(200.0f32) / (&y - 31.5).clamp_min(2.5)).clamp(2.5, 80.0);
        let d = d.masked_fill(&sky, 0.0);
        let d = d
            .masked_fill(&car(20, 60), 12.0)
            .masked_fill(&car(70, 100), 25.0);
        let img = Tensor::stack(
            &[
                (&y / H as f64) * 0.5 + 0.3,
                (&x / W as f64) * 0.4 + 0.2,
                sky.to_kind(Kind::Float) * 0.6 + 0.2,
            ],
            0,
        );
        (img, p, d.unsqueeze(0))
    }

    fn inputs() -> Vec<Tensor> {
        (0..4).map(|i| scene(i - 3).0).collect()
    }

    fn columns(gt: bool) -> Vec<Column> {
        [1i64, 3, 5]
            .iter()
            .map(|&h| {
                let (img, p, d) = scene(2 * h);
                let sparse = Tensor::rand([1, H, W], F32).lt(0.08).to_kind(Kind::Float);
                Column {
                    horizon: h,
                    panoptic: p.to_kind(Kind::Float), // float input is fine
                    depth: d.clamp_min(0.0).masked_fill(&d.eq(0.0), 100.0),
                    gt_image: gt.then_some(img),
                    gt_panoptic: (gt && h != 5).then(|| scene(2 * h + 1).1),
                    gt_depth: gt.then(|| &d * sparse),
                    median_scaled: false,
                }
            })
            .collect()
    }

    /// Whether `region` `[3, h, w]` u8 holds a pixel of exactly `rgb`.
    fn contains(region: &Tensor, rgb: [u8; 3]) -> bool {
        let c = Tensor::from_slice(&rgb).view([3, 1, 1]);
        region
            .eq_tensor(&c)
            .all_dim(0, false)
            .any()
            .int64_value(&[])
            == 1
    }

    fn pixel(t: &Tensor, x: i64, y: i64) -> [u8; 3] {
        [0, 1, 2].map(|c| t.int64_value(&[c, y, x]) as u8)
    }

    #[test]
    fn grid_sizes_with_and_without_gt_rows() {
        let range = (0.1, 100.0);
        let (a, la) = labelled_grid_layout(&inputs(), &columns(false), LabelSet::Codeps14, range);
        let (b, lb) = labelled_grid_layout(&inputs(), &columns(true), LabelSet::Codeps14, range);
        assert_eq!(a.kind(), Kind::Uint8);
        assert_eq!(a.size(), vec![3, la.height, la.width]);
        assert_eq!(b.size(), vec![3, lb.height, lb.width]);
        assert_eq!(la.cell, (2 * H, 2 * W), "64-px feeds are upscaled x2");
        // 4 input cells set the width: label column + 4 cells + gaps + margins
        let cells = 4 * (2 * W + GAP) - GAP;
        assert!(la.width > cells + 2 * MARGIN && la.width < cells + 2 * MARGIN + 120);
        assert!(
            la.width <= lb.width,
            "only the label column grows (\"GT panoptic\")"
        );
        assert!(lb.width < la.width + 40);
        // without GT: input row, panoptic and depth rows; GT adds three rows of one cell each
        assert_eq!(lb.height - la.height, 3 * (2 * H + GAP));
        let lh = line_height(FONT_PX) as i64;
        assert!(la.height > 2 * lh + 3 * 2 * H + BAR_HEIGHT + 2 * lh);
        assert_eq!(
            labelled_grid(&inputs(), &columns(true), LabelSet::Codeps14, range).size(),
            b.size()
        );
        // the oldest input sits below its heading, upscaled (nearest)
        let x0 = la.bar_origin.0;
        let f = frame_u8(&inputs()[0]);
        let cell = a.narrow(1, MARGIN + lh + 2, 2 * H).narrow(2, x0, 2 * W);
        let up = f
            .repeat_interleave_self_int(2, Some(1), None)
            .repeat_interleave_self_int(2, Some(2), None);
        assert!(cell.equal(&up));
        // rows with GT: frame, GT panoptic, panoptic, GT depth, depth; t+5 has no GT panoptic,
        // so its cell is the dark grey "n/a"
        let first_row = MARGIN + lh + 2 + 2 * H + SECTION_GAP + lh + 2;
        let gt_pan_y = first_row + (2 * H + GAP);
        let xb = lb.bar_origin.0;
        assert_eq!(pixel(&b, xb + 2 * (2 * W + GAP) + 1, gt_pan_y + 1), NA);
        assert_ne!(pixel(&b, xb + 1, gt_pan_y + 1), NA);
        // 128-px feeds are not upscaled; [1, H, W] maps are accepted too
        let tall = Column {
            horizon: 1,
            panoptic: Tensor::zeros([1, 128, 40], (Kind::Int64, Device::Cpu)),
            depth: Tensor::ones([128, 40], F32),
            gt_image: None,
            gt_panoptic: None,
            gt_depth: None,
            median_scaled: false,
        };
        let (_, lt) = labelled_grid_layout(&[], &[tall], LabelSet::Codeps14, range);
        assert_eq!(lt.cell, (128, 40));
        // no columns, no inputs: still a picture (bar and legend)
        let (e, le) = labelled_grid_layout(&[], &[], LabelSet::Cityscapes19, range);
        assert_eq!(e.size(), vec![3, le.height, le.width]);
    }

    #[test]
    fn legend_holds_every_class_colour() {
        for labels in [LabelSet::Codeps14, LabelSet::Cityscapes19] {
            let (g, l) = labelled_grid_layout(&inputs(), &columns(false), labels, (0.1, 80.0));
            let (y0, y1) = l.legend_rows;
            assert!(y1 <= l.height);
            let legend = g.narrow(1, y0, y1 - y0);
            for c in labels.classes() {
                assert!(
                    contains(&legend, c.color),
                    "{}: {} {:?}",
                    labels.name(),
                    c.name,
                    c.color
                );
            }
            // a narrow picture wraps the legend onto more lines
            let one: Vec<Column> = columns(false).into_iter().take(1).collect();
            let (_, ln) = labelled_grid_layout(&inputs()[..1], &one, labels, (0.1, 80.0));
            assert!(ln.legend_rows.1 - ln.legend_rows.0 > y1 - y0);
        }
    }

    #[test]
    fn colour_bar_matches_the_depth_colour_map_at_its_ticks() {
        for range in [(0.1, 100.0), (1.0, 80.0), (0.5, 8.0)] {
            let (near, far) = display_range(range);
            let bar = depth_bar(640, range);
            assert_eq!(bar.image.size(), vec![3, BAR_HEIGHT, 640]);
            let ticks: Vec<f64> = bar.ticks.iter().map(|t| t.0).collect();
            assert!(
                ticks.iter().all(|&d| d >= near * 0.999 && d <= far * 1.001),
                "{ticks:?}"
            );
            assert!(
                bar.ticks.windows(2).all(|w| w[0].1 < w[1].1),
                "near to far, left to right"
            );
            for &(d, x) in &bar.ticks {
                let one = Tensor::from_slice(&[d as f32]).view([1, 1, 1, 1]);
                let want = depth_colormap_range(&one, near, far).get(0);
                let got = bar.image.narrow(2, x, 1).narrow(1, 0, 1);
                assert!(got.equal(&want), "{range:?}: tick {d} m at x {x}");
            }
        }
        // no two tick numbers overlap, none overhangs the bar (80 m beside the 100 m end)
        for width in [320, 640, 1151, 1536] {
            let bar = depth_bar(width, (0.1, 100.0));
            let spans: Vec<(i64, i64)> = bar
                .ticks
                .iter()
                .map(|&(d, x)| {
                    let tw = text_width(&tick_text(d), FONT_PX) as i64;
                    let l = tick_text_x(x, tw, width);
                    (l, l + tw)
                })
                .collect();
            assert!(
                spans.iter().all(|&(l, r)| l >= 0 && r <= width),
                "{spans:?}"
            );
            assert!(
                spans.windows(2).all(|w| w[1].0 >= w[0].1 + 6),
                "{width}: {spans:?}"
            );
            assert!(bar.ticks.iter().any(|t| t.0 == 80.0), "{:?}", bar.ticks);
        }
        let bar = depth_bar(640, (0.1, 100.0));
        let ticks: Vec<f64> = bar.ticks.iter().map(|t| t.0).collect();
        for d in [1.0, 2.0, 5.0, 10.0, 20.0, 50.0] {
            assert!(ticks.contains(&d), "{ticks:?}");
        }
        // the 10 m pixel inside the picture itself
        let (g, l) =
            labelled_grid_layout(&inputs(), &columns(true), LabelSet::Codeps14, (0.1, 100.0));
        let &(_, x10) = l.bar_ticks.iter().find(|t| t.0 == 10.0).unwrap();
        let (bx, by) = l.bar_origin;
        let ten = Tensor::from_slice(&[10.0f32]).view([1, 1, 1, 1]);
        let want = depth_colormap_range(&ten, 1.0, 100.0).get(0);
        let want = [0, 1, 2].map(|c| want.int64_value(&[c, 0, 0]) as u8);
        assert_eq!(pixel(&g, bx + x10, by + BAR_HEIGHT / 2), want);
        assert_eq!(display_range((0.1, 100.0)), (1.0, 100.0));
        // a depth cell of 10 m gets that colour too (the same fixed map)
        let cell = depth_u8(&Tensor::full([1, 2, 2], 10.0, F32), (1.0, 100.0), false);
        assert_eq!(pixel(&cell, 1, 1), want);
    }

    #[test]
    fn sample_picture_renders() {
        let mut cols = columns(true);
        cols[2].gt_image = None;
        let g = labelled_grid(&inputs(), &cols, LabelSet::Codeps14, (0.1, 100.0));
        // PDCAST_VIZ_PNG=/tmp/labelled_grid.png writes it for a look
        if let Ok(p) = std::env::var("PDCAST_VIZ_PNG") {
            let pic = super::super::to_picture("grid", &g).unwrap();
            let png = crate::metrics::score::encode_rgb8(pic.height, pic.width, &pic.rgb).unwrap();
            crate::util::atomic_write(std::path::Path::new(&p), &png).unwrap();
        }
    }
}
