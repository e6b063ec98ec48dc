//! `report.md`: the paper's tables for one or more rows (a model, its last-seen-frame baseline).
//!
//! Tables: PDC-Q / PQ / RMSE per horizon (the paper's combined-results layout); PDC-Q per
//! threshold (its Tab. "metric"); PQ / SQ / RQ for All / Things / Stuff per horizon (its
//! panoptic-forecasting table); depth metrics per horizon (its depth-forecasting table);
//! per-class PQ of the first row. PQ-family values in percent. [`Layout`] picks which table of
//! the paper leads (Tab. I for panoptic-depth forecasting, Tab. II for Cityscapes panoptic
//! forecasting, Tab. III for KITTI Eigen depth forecasting) and how horizons are named.
use super::forecast::{ForecastReport, HorizonReport};
use crate::data::config::{DataConfig, DatasetKind};
use std::fmt::Write;

/// The paper table a report leads with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperTable {
    /// Tab. I: PDC-Q / PQ / RMSE per horizon (KITTI-360, Cityscapes-DVPS)
    PanopticDepth,
    /// Tab. II: PQ / SQ / RQ of All / Things / Stuff per horizon (Cityscapes)
    Panoptic,
    /// Tab. III: Abs Rel, Sq Rel, RMSE, RMSE log, δ per horizon (KITTI Eigen)
    Depth,
}

/// How a report is laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub table: PaperTable,
    /// video frames per horizon step (Cityscapes' `frame_stride`); 1 names horizons t+Δ
    pub frames_per_step: i64,
}

impl Default for Layout {
    fn default() -> Self {
        Self {
            table: PaperTable::PanopticDepth,
            frames_per_step: 1,
        }
    }
}

impl Layout {
    /// The layout of a config's primary dataset: cityscapes → Tab. II, kitti-raw → Tab. III.
    pub fn for_data(d: &DataConfig) -> Self {
        let table = match d.kind {
            DatasetKind::Cityscapes => PaperTable::Panoptic,
            DatasetKind::KittiRaw => PaperTable::Depth,
            _ => PaperTable::PanopticDepth,
        };
        Self {
            table,
            frames_per_step: d.frame_stride.max(1) as i64,
        }
    }

    /// `t+Δ`, or with a stride `Δt=Δ·stride` (video frames ahead, as Tab. II names them).
    pub fn name(&self, h: i64) -> String {
        if self.frames_per_step == 1 {
            format!("t+{h}")
        } else {
            format!("Δt={}", h * self.frames_per_step)
        }
    }
}

fn f2(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{v:.2}"))
}

fn f3(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{v:.3}"))
}

fn header(out: &mut String, first: &str, cols: &[String]) {
    let _ = writeln!(out, "| {first} | {} |", cols.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(cols.len()));
}

fn line(out: &mut String, name: &str, cells: Vec<String>) {
    let _ = writeln!(out, "| {name} | {} |", cells.join(" | "));
}

/// Markdown tables for `rows` (name, report) in the default layout (Tab. I first).
pub fn markdown(title: &str, rows: &[(&str, &ForecastReport)], notes: &[String]) -> String {
    markdown_with(title, rows, notes, Layout::default())
}

const DEPTH_COLS: [&str; 7] = [
    "Abs Rel",
    "Sq Rel",
    "RMSE",
    "RMSE log",
    "δ<1.25",
    "δ<1.25²",
    "δ<1.25³",
];

fn depth_cells(h: &Option<HorizonReport>) -> Vec<String> {
    let e: [fn(&super::depth::DepthErrors) -> f64; 7] = [
        |d| d.abs_rel,
        |d| d.sq_rel,
        |d| d.rmse,
        |d| d.rmse_log,
        |d| d.a1,
        |d| d.a2,
        |d| d.a3,
    ];
    e.iter()
        .map(|f| f3(h.as_ref().and_then(|h| h.depth.as_ref()).map(f)))
        .collect()
}

/// PQ, SQ, RQ of All, Things, Stuff (percent; "–" for a group without a counted class).
fn pq_cells(h: &Option<HorizonReport>) -> Vec<String> {
    let mut cells = vec![];
    for g in 0..3 {
        let pick = |p: &super::pdcq::PdcqResult| match g {
            0 => p.pq.all,
            1 => p.pq.things,
            _ => p.pq.stuff,
        };
        let sum = h.as_ref().and_then(|h| h.panoptic.as_ref()).map(pick);
        let counted = sum.filter(|s| s.n > 0);
        let metrics: [fn(super::pq::PqSummary) -> f64; 3] = [|s| s.pq, |s| s.sq, |s| s.rq];
        for m in metrics {
            cells.push(f2(counted.map(|s| 100.0 * m(s))));
        }
    }
    cells
}

/// Markdown tables for `rows` (name, report); horizons are those of the first row.
pub fn markdown_with(
    title: &str,
    rows: &[(&str, &ForecastReport)],
    notes: &[String],
    layout: Layout,
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# {title}\n");
    let Some((_, first)) = rows.first() else {
        return out;
    };
    let hs: Vec<i64> = first.horizons.iter().map(|h| h.horizon).collect();
    let get = |r: &ForecastReport, h: i64| r.horizon(h).cloned();
    let hn = |h: i64| layout.name(h);
    let ahead: Vec<i64> = hs.iter().copied().filter(|&h| h > 0).collect();
    match layout.table {
        PaperTable::PanopticDepth => {}
        PaperTable::Panoptic => {
            let _ = writeln!(
                out,
                "## Panoptic forecasting (the paper's Tab. II layout)\n"
            );
            let cols: Vec<String> = ahead
                .iter()
                .flat_map(|&h| {
                    ["All", "Things", "Stuff"].into_iter().flat_map(move |g| {
                        ["PQ", "SQ", "RQ"].map(|m| format!("{} {m} {g}", layout.name(h)))
                    })
                })
                .collect();
            header(&mut out, "Network", &cols);
            for (name, r) in rows {
                let cells = ahead.iter().flat_map(|&h| pq_cells(&get(r, h))).collect();
                line(&mut out, name, cells);
            }
            let _ = writeln!(out);
        }
        PaperTable::Depth => {
            let _ = writeln!(out, "## Depth forecasting (the paper's Tab. III layout)\n");
            let cols: Vec<String> = ahead
                .iter()
                .flat_map(|&h| DEPTH_COLS.map(|c| format!("{} {c}", layout.name(h))))
                .collect();
            header(&mut out, "Network", &cols);
            for (name, r) in rows {
                let cells = ahead
                    .iter()
                    .flat_map(|&h| depth_cells(&get(r, h)))
                    .collect();
                line(&mut out, name, cells);
            }
            let _ = writeln!(out);
        }
    }
    if layout.table != PaperTable::Depth {
        panoptic_sections(&mut out, rows, &hs, &hn);
    }
    depth_and_protocol(&mut out, rows, &hs, &hn, notes);
    out
}

fn panoptic_sections(
    out: &mut String,
    rows: &[(&str, &ForecastReport)],
    hs: &[i64],
    hn: &dyn Fn(i64) -> String,
) {
    let first = rows[0].1;
    let get = |r: &ForecastReport, h: i64| r.horizon(h).cloned();
    let pan = |h: &Option<HorizonReport>, f: &dyn Fn(&super::pdcq::PdcqResult) -> f64| {
        h.as_ref()
            .and_then(|h| h.panoptic.as_ref())
            .map(|p| 100.0 * f(p))
    };
    let _ = writeln!(out, "## PDC-Q, PQ and RMSE per horizon\n");
    let mut cols = vec!["PDC-Q (mean)".to_string()];
    for &h in hs {
        cols.extend([
            format!("PDC-Q {}", hn(h)),
            format!("PQ {}", hn(h)),
            format!("RMSE {}", hn(h)),
        ]);
    }
    header(out, "Network", &cols);
    for (name, r) in rows {
        let mut cells = vec![f2(r.pdcq_mean().map(|v| 100.0 * v))];
        for &h in hs {
            let x = get(r, h);
            cells.extend([
                f2(pan(&x, &|p| p.pdcq)),
                f2(pan(&x, &|p| p.pq.all.pq)),
                f3(x.as_ref().and_then(|h| h.depth.as_ref()).map(|d| d.rmse)),
            ]);
        }
        line(out, name, cells);
    }

    let _ = writeln!(out, "\n## PDC-Q per depth threshold u\n");
    let us: Vec<f64> = first.cfg.thresholds.clone();
    let mut cols = vec![];
    for &h in hs {
        cols.push(format!("{} avg", hn(h)));
        cols.extend(us.iter().map(|u| format!("{} {u}", hn(h))));
    }
    header(out, "Network", &cols);
    for (name, r) in rows {
        let mut cells = vec![];
        for &h in hs {
            let x = get(r, h);
            cells.push(f2(pan(&x, &|p| p.pdcq)));
            for i in 0..us.len() {
                cells.push(f2(pan(&x, &|p| {
                    p.per_threshold.get(i).map_or(f64::NAN, |(_, q)| q.all.pq)
                })));
            }
        }
        line(out, name, cells);
    }

    let _ = writeln!(out, "\n## Panoptic quality (All / Things / Stuff)\n");
    for &h in hs {
        let _ = writeln!(out, "### {}\n", hn(h));
        let cols: Vec<String> = ["All", "Things", "Stuff"]
            .iter()
            .flat_map(|g| ["PQ", "SQ", "RQ"].map(|m| format!("{m} {g}")))
            .collect();
        header(out, "Network", &cols);
        for (name, r) in rows {
            line(out, name, pq_cells(&get(r, h)));
        }
        let _ = writeln!(out);
    }

    let (name0, r0) = rows[0];
    let _ = writeln!(out, "## Per-class PQ ({name0})\n");
    header(
        out,
        "Class",
        &hs.iter()
            .map(|&h| format!("PQ {} (TP/FP/FN)", hn(h)))
            .collect::<Vec<_>>(),
    );
    for (c, info) in r0.cfg.labels.classes().iter().enumerate() {
        let cells: Vec<String> = hs
            .iter()
            .map(|&h| {
                r0.horizon(h)
                    .and_then(|x| x.panoptic.as_ref())
                    .and_then(|p| p.pq.per_class.iter().find(|k| k.class == c))
                    .map_or("–".into(), |k| {
                        format!("{:.2} ({}/{}/{})", 100.0 * k.pq, k.tp, k.fp, k.fn_)
                    })
            })
            .collect();
        line(
            out,
            format!("{} {}", info.name, if info.thing { "(thing)" } else { "" }).trim(),
            cells,
        );
    }
    let _ = writeln!(out);
}

fn depth_and_protocol(
    out: &mut String,
    rows: &[(&str, &ForecastReport)],
    hs: &[i64],
    hn: &dyn Fn(i64) -> String,
    notes: &[String],
) {
    let first = rows[0].1;
    let _ = writeln!(out, "## Depth (Monodepth2 errors)\n");
    let mut cols = vec!["Horizon".to_string()];
    cols.extend(DEPTH_COLS.map(String::from));
    header(out, "Network", &cols);
    for (name, r) in rows {
        for &h in hs {
            let mut cells = vec![hn(h)];
            cells.extend(depth_cells(&r.horizon(h).cloned()));
            line(out, name, cells);
        }
    }

    let _ = writeln!(out, "\n## Protocol\n");
    let d = first.cfg.depth;
    let frames: Vec<String> = first
        .horizons
        .iter()
        .map(|h| {
            format!(
                "{}: {} frames ({} with depth)",
                hn(h.horizon),
                h.frames,
                h.depth_frames
            )
        })
        .collect();
    let _ = writeln!(
        out,
        "- label set: {}; {}",
        first.cfg.labels.name(),
        frames.join(", ")
    );
    let _ = writeln!(
        out,
        "- depth: GT in [{}, {}] m{}, prediction clamped to that range, per-image median scaling {}; PDC-Q masks predicted pixels with GT depth > 0 and |d̂−d|/d > u, on the {}prediction (not clamped)",
        d.min_depth,
        d.max_depth,
        if d.garg_crop { " inside the Garg crop" } else { "" },
        if d.median_scaling { "on" } else { "off" },
        if d.median_scaling { "median-scaled " } else { "" }
    );
    let _ = writeln!(out, "- PQ: panopticapi semantics (docs/metrics.md); PDC-Q (mean) is the mean over horizons; values in percent");
    for n in notes {
        let _ = writeln!(out, "- {n}");
    }
}
