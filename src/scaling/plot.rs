//! The report's plots (plotters, drawn into RGB buffers saved as PNG):
//! the phases of each run stacked, speed-up and efficiency against cores
//! with the ideal, and the total time over a ranks x threads sweep.

use super::analysis::{Analysis, Hybrid, Series};
use super::format::secs;
use super::records::io_err;
use super::{BUILD, LOAD, RENDER, WRITE};
use crate::error::Result;
use std::path::Path;

/// The plots' font (DejaVu Sans, registered once for all plots).
fn font() -> bool {
    crate::tfhelper::font()
}

fn save_png(tmp: &Path, buf: &[u8], w: u32, h: u32) -> Result<()> {
    image::save_buffer_with_format(tmp, buf, w, h, image::ExtendedColorType::Rgb8, image::ImageFormat::Png)
        .map_err(|e| io_err(tmp, format!("plot: {e}")))
}

/// The last index of `n` segments (plotters' integer ranges include their end).
fn last(n: usize) -> i32 {
    (n as i32 - 1).max(0)
}

/// An axis tick: no trailing zeros.
fn tick(v: f64) -> String {
    let t = if v >= 10.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    };
    if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

const SERIES_COLORS: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
];

pub(super) fn plot_phases(tmp: &Path, a: &Analysis) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| io_err(tmp, format!("phases plot: {e}"));
    let text = font();
    let n = a.runs.len();
    let (pw, ph) = ((160 + 64 * n).clamp(720, 4000) as u32, 560u32);
    let mut buf = vec![255u8; (pw * ph * 3) as usize];
    let stacks: Vec<[f64; 5]> = a
        .runs
        .iter()
        .map(|r| [r.phase(LOAD), r.phase(BUILD), r.phase(RENDER), r.composite_path(), r.phase(WRITE)])
        .collect();
    let ymax =
        stacks.iter().zip(&a.runs).map(|(s, r)| s.iter().sum::<f64>().max(r.total())).fold(0.0, f64::max).max(1e-9)
            * 1.25;
    let labels: Vec<String> = a
        .runs
        .iter()
        .map(|r| {
            let (w, h) = r.image();
            let img = if w == h { w.to_string() } else { format!("{w}x{h}") };
            let mark = if r.excluded() { " (oversub.)" } else { "" };
            format!("{}x{} {img}{mark}", r.ranks(), r.threads())
        })
        .collect();
    let names = ["load", "read+build", "render", "composite (critical path)", "write"];
    let colors = [
        RGBColor(160, 160, 160),
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
    ];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root);
        chart.margin(14);
        if text {
            chart
                .caption("Phase times per run (slowest rank; oversub. = cores oversubscribed)", ("sans-serif", 20))
                .x_label_area_size(44)
                .y_label_area_size(64);
        }
        let mut chart =
            chart.build_cartesian_2d((0..last(n)).into_segmented(), 0.0..ymax).map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(n + 1)
                .x_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                    _ => String::new(),
                })
                .x_desc("run: ranks x threads, image")
                .y_desc("seconds")
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        for (k, name) in names.iter().enumerate() {
            let c = colors[k];
            let s = chart
                .draw_series(stacks.iter().enumerate().map(|(i, st)| {
                    let lo: f64 = st[..k].iter().sum();
                    let mut r = Rectangle::new(
                        [(SegmentValue::Exact(i as i32), lo), (SegmentValue::Exact(i as i32 + 1), lo + st[k])],
                        c.filled(),
                    );
                    r.set_margin(0, 0, 8, 8);
                    r
                }))
                .map_err(|e| err(e.to_string()))?;
            if text {
                s.label(*name).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
            }
        }
        let s = chart
            .draw_series(a.runs.iter().enumerate().map(|(i, r)| {
                PathElement::new(
                    vec![(SegmentValue::Exact(i as i32), r.total()), (SegmentValue::Exact(i as i32 + 1), r.total())],
                    BLACK.stroke_width(2),
                )
            }))
            .map_err(|e| err(e.to_string()))?;
        if text {
            s.label("total (wall)").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], BLACK.stroke_width(2)));
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    save_png(tmp, &buf, pw, ph)
}

pub(super) fn plot_speedup(tmp: &Path, a: &Analysis) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| io_err(tmp, format!("speed-up plot: {e}"));
    let text = font();
    let (pw, ph) = (1200u32, 540u32);
    let mut buf = vec![255u8; (pw * ph * 3) as usize];
    // Strong series with several core counts (or all, when none has).
    let mut strong: Vec<&Series> = a.strong.iter().filter(|s| s.points.len() >= 2).collect();
    if strong.is_empty() {
        strong = a.strong.iter().collect();
    }
    let all_cores: Vec<f64> =
        strong.iter().copied().chain(a.weak.iter()).flat_map(|s| s.points.iter().map(|p| p.0 as f64)).collect();
    let cmin = all_cores.iter().cloned().fold(f64::MAX, f64::min);
    let cmax = all_cores.iter().cloned().fold(0.0, f64::max);
    let (x0, x1) = (cmin / 1.5, (cmax * 1.5).max(cmin * 3.0));
    let sp = |s: &Series| -> Vec<(f64, f64)> {
        let t0 = s.reference().1;
        s.points.iter().map(|p| (p.0 as f64, (t0 / p.1).max(1e-9))).collect()
    };
    let eff = |s: &Series, weak: bool| -> Vec<(f64, f64)> {
        let (c0, t0) = s.reference();
        s.points.iter().map(|p| (p.0 as f64, if weak { t0 / p.1 } else { t0 / p.1 * c0 as f64 / p.0 as f64 })).collect()
    };
    let mut ys: Vec<f64> = strong.iter().flat_map(|s| sp(s).into_iter().map(|p| p.1)).collect();
    for s in &strong {
        let c0 = s.reference().0 as f64;
        ys.push(x1 / c0);
        ys.push(x0 / c0);
    }
    let ymin = ys.iter().cloned().fold(f64::MAX, f64::min).max(1e-6);
    let ymax = ys.iter().cloned().fold(0.0, f64::max).max(ymin * 2.0);
    let emax = strong
        .iter()
        .flat_map(|s| eff(s, false))
        .chain(a.weak.iter().flat_map(|s| eff(s, true)))
        .map(|p| p.1)
        .fold(1.0, f64::max)
        * 1.1;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (left, right) = root.split_horizontally(pw / 2);
        // Speed-up, log-log, with the ideal (cores / cores_ref).
        let mut cb = ChartBuilder::on(&left);
        cb.margin(14);
        if text {
            cb.caption("Strong scaling: speed-up", ("sans-serif", 20)).x_label_area_size(40).y_label_area_size(56);
        }
        let mut chart = cb
            .build_cartesian_2d((x0..x1).log_scale(), (ymin / 1.3..ymax * 1.3).log_scale())
            .map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .x_desc("cores (ranks x threads)")
                .y_desc("speed-up T_ref / T")
                .x_label_formatter(&|x| tick(*x))
                .y_label_formatter(&|y| tick(*y))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        for (k, s) in strong.iter().enumerate() {
            let (r, g, b) = SERIES_COLORS[k % SERIES_COLORS.len()];
            let c = RGBColor(r, g, b);
            let c0 = s.reference().0 as f64;
            let ideal = chart
                .draw_series(DashedLineSeries::new(vec![(c0, 1.0), (x1, x1 / c0)], 6, 4, c.mix(0.6).stroke_width(1)))
                .map_err(|e| err(e.to_string()))?;
            if text && k == 0 {
                ideal
                    .label("ideal (cores / cores_ref), dashed")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.mix(0.6).stroke_width(1)));
            }
            let series = chart
                .draw_series(LineSeries::new(sp(s), c.stroke_width(2)).point_size(4))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
            }
        }
        // Oversubscribed runs: grey crosses, not joined (left out of the series).
        let over: Vec<(f64, f64)> = a
            .runs
            .iter()
            .filter(|r| r.excluded())
            .filter_map(|r| {
                let s = strong.iter().find(|s| {
                    a.runs[s.points[0].2].config().0 == r.command()
                        && a.runs[s.points[0].2].dataset() == r.dataset()
                        && a.runs[s.points[0].2].image() == r.image()
                })?;
                Some((r.cores() as f64, (s.reference().1 / r.total()).max(1e-9)))
            })
            .filter(|p| p.0 > x0 && p.0 < x1 && p.1 > ymin / 1.3 && p.1 < ymax * 1.3)
            .collect();
        if !over.is_empty() {
            let grey = RGBColor(128, 128, 128);
            let series = chart
                .draw_series(over.iter().map(|&p| Cross::new(p, 6, grey.stroke_width(2))))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label("oversubscribed (left out)")
                    .legend(move |(x, y)| Cross::new((x + 8, y), 5, grey.stroke_width(2)));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        // Efficiency, with the ideal 1; weak series dashed.
        let mut cb = ChartBuilder::on(&right);
        cb.margin(14);
        if text {
            cb.caption("Parallel efficiency", ("sans-serif", 20)).x_label_area_size(40).y_label_area_size(56);
        }
        let mut chart = cb.build_cartesian_2d((x0..x1).log_scale(), 0.0..emax).map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .x_desc("cores (ranks x threads)")
                .y_desc("efficiency (strong: S cores_ref / cores; weak: T_ref / T)")
                .x_label_formatter(&|x| tick(*x))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        let ideal = chart
            .draw_series(DashedLineSeries::new(vec![(x0, 1.0), (x1, 1.0)], 6, 4, BLACK.stroke_width(1)))
            .map_err(|e| err(e.to_string()))?;
        if text {
            ideal.label("ideal").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(1)));
        }
        for (k, s) in strong.iter().enumerate() {
            let (r, g, b) = SERIES_COLORS[k % SERIES_COLORS.len()];
            let c = RGBColor(r, g, b);
            let series = chart
                .draw_series(LineSeries::new(eff(s, false), c.stroke_width(2)).point_size(4))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
            }
        }
        for (k, s) in a.weak.iter().enumerate() {
            let (r, g, b) = SERIES_COLORS[(strong.len() + k) % SERIES_COLORS.len()];
            let c = RGBColor(r, g, b);
            let pts = eff(s, true);
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled()))).map_err(|e| err(e.to_string()))?;
            let series = chart
                .draw_series(DashedLineSeries::new(pts, 8, 4, c.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?;
            if text {
                series
                    .label(s.label.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    save_png(tmp, &buf, pw, ph)
}

pub(super) fn plot_hybrid(tmp: &Path, h: &Hybrid) -> Result<()> {
    use plotters::prelude::*;
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    let err = |e: String| io_err(tmp, format!("hybrid plot: {e}"));
    let text = font();
    let (nr, nt) = (h.ranks.len(), h.threads.len());
    let (pw, ph) = ((220 + 110 * nt).clamp(640, 2400) as u32, (180 + 70 * nr).clamp(480, 2000) as u32);
    let mut buf = vec![255u8; (pw * ph * 3) as usize];
    let vals: Vec<f64> = h.cells.iter().flatten().flatten().cloned().collect();
    let (lo, hi) = (vals.iter().cloned().fold(f64::MAX, f64::min), vals.iter().cloned().fold(0.0, f64::max));
    let best = lo;
    let viridis = crate::transfer::Colormap::by_name("viridis")?;
    let shade = |t: f64| {
        let u = if hi > lo { (t.ln() - lo.ln()) / (hi.ln() - lo.ln()) } else { 0.0 };
        // Fast is bright (yellow), slow dark (purple).
        let c = viridis.rgb(1.0 - u).map(|x| (255.0 * x).round() as u8);
        RGBColor(c[0], c[1], c[2])
    };
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut cb = ChartBuilder::on(&root);
        cb.margin(14);
        if text {
            let note = if h.over.iter().flatten().any(|&o| o) { ", * oversubscribed" } else { "" };
            cb.caption(format!("Total time, s: {} (ranks x threads{note})", h.label), ("sans-serif", 20))
                .x_label_area_size(44)
                .y_label_area_size(64);
        }
        let mut chart = cb
            .build_cartesian_2d((0..last(nt)).into_segmented(), (0..last(nr)).into_segmented())
            .map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .configure_mesh()
                .disable_mesh()
                .x_labels(nt + 1)
                .y_labels(nr + 1)
                .x_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => h.threads.get(*i as usize).map(|t| t.to_string()).unwrap_or_default(),
                    _ => String::new(),
                })
                .y_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => h.ranks.get(*i as usize).map(|t| t.to_string()).unwrap_or_default(),
                    _ => String::new(),
                })
                .x_desc("threads per rank")
                .y_desc("MPI ranks")
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        let mut cells = Vec::new();
        for (i, row) in h.cells.iter().enumerate() {
            for (j, c) in row.iter().enumerate() {
                cells.push((i as i32, j as i32, *c));
            }
        }
        chart
            .draw_series(cells.iter().map(|&(i, j, c)| {
                let color = c.map(shade).unwrap_or(RGBColor(235, 235, 235));
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(j), SegmentValue::Exact(i)),
                        (SegmentValue::Exact(j + 1), SegmentValue::Exact(i + 1)),
                    ],
                    color.filled(),
                );
                r.set_margin(1, 1, 1, 1);
                r
            }))
            .map_err(|e| err(e.to_string()))?;
        // The fastest cell, outlined.
        chart
            .draw_series(cells.iter().filter(|c| c.2 == Some(best)).map(|&(i, j, _)| {
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(j), SegmentValue::Exact(i)),
                        (SegmentValue::Exact(j + 1), SegmentValue::Exact(i + 1)),
                    ],
                    RED.stroke_width(3),
                );
                r.set_margin(3, 3, 3, 3);
                r
            }))
            .map_err(|e| err(e.to_string()))?;
        if text {
            chart
                .draw_series(cells.iter().map(|&(i, j, c)| {
                    let (label, dark) = match c {
                        Some(t) => {
                            let col = shade(t);
                            let lum = 0.299 * col.0 as f64 + 0.587 * col.1 as f64 + 0.114 * col.2 as f64;
                            let mark = if h.over[i as usize][j as usize] { " *" } else { "" };
                            (format!("{}{mark}", secs(t)), lum > 140.0)
                        }
                        None => ("-".to_string(), true),
                    };
                    let color = if dark { BLACK } else { WHITE };
                    Text::new(
                        label,
                        (SegmentValue::CenterOf(j), SegmentValue::CenterOf(i)),
                        ("sans-serif", 16).into_font().color(&color).pos(Pos::new(HPos::Center, VPos::Center)),
                    )
                }))
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    save_png(tmp, &buf, pw, ph)
}
