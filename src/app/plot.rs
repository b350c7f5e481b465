//! The figures, drawn with plotters into an RGB buffer and written as PNG (atomically):
//! samples on the first two discriminant axes (the thesis's figures 5.1-5.7), the behaviours'
//! activations over time (figure 6.3) and a stream's distances to each class with the stable
//! class (the low-pass stabilisation of §6.3). Every figure has a title, axis labels, tick
//! values and a legend; text is set in DejaVu Sans, shipped in `assets/fonts` (licence there).

use crate::error::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// Class colours (repeating after ten): the "tab10" palette.
pub const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// The font every figure uses.
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");
const FAMILY: &str = "vctx-sans";

fn colour(k: usize) -> RGBColor {
    let [r, g, b] = PALETTE[k % PALETTE.len()];
    RGBColor(r, g, b)
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bundled font parses (a test pins it); nothing else can fail here.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

fn drawing(e: impl std::fmt::Display) -> Error {
    Error::invalid("plot", e, "a figure plotters can draw")
}

/// Draws `draw` onto a white `width` x `height` canvas and writes it to `path` as PNG: a
/// temporary file beside it, then a rename, so a failed write leaves no partial file.
fn render(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<()>,
) -> Result<()> {
    register_font();
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(drawing)?;
    }
    let img = image::RgbImage::from_raw(width, height, buf)
        .ok_or_else(|| drawing("the canvas has the wrong size"))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| Error::io(path, std::io::Error::other(e.to_string())))?;
    crate::write_atomic(path, &png)
}

/// A legend entry's mark.
#[derive(Clone, Copy)]
enum Mark {
    Filled(RGBColor),
    Hollow(RGBColor),
    Cross,
    Line(RGBColor, u32),
    Band(RGBColor),
}

/// Width of the legend panel right of a chart: the legend never covers data.
const LEGEND_W: u32 = 210;

/// Draws `entries` top-down in `area` (a panel beside the chart), under a `heading`.
fn legend_panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    heading: &str,
    entries: &[(String, Mark)],
) -> Result<()> {
    let text = (FAMILY, 14).into_font().color(&BLACK);
    let mut y = 48;
    area.draw(&Text::new(
        heading.to_string(),
        (8, y - 20),
        (FAMILY, 15).into_font(),
    ))
    .map_err(drawing)?;
    for (label, mark) in entries {
        let (x, cy) = (18, y + 7);
        match *mark {
            Mark::Filled(c) => area.draw(&Circle::new((x, cy), 5, c.filled())),
            Mark::Hollow(c) => area.draw(&Circle::new((x, cy), 5, c.stroke_width(2))),
            Mark::Cross => area.draw(&Cross::new((x, cy), 6, BLACK.stroke_width(2))),
            Mark::Line(c, w) => area.draw(&PathElement::new(
                vec![(x - 10, cy), (x + 10, cy)],
                c.stroke_width(w),
            )),
            Mark::Band(c) => area.draw(&Rectangle::new(
                [(x - 8, cy - 5), (x + 8, cy + 5)],
                c.filled(),
            )),
        }
        .map_err(drawing)?;
        // Long class names are cut (the panel has a fixed width).
        let shown: String = label.chars().take(26).collect();
        area.draw(&Text::new(shown, (36, y), text.clone()))
            .map_err(drawing)?;
        y += 22;
    }
    Ok(())
}

/// Lower and upper bounds of finite values with 5% padding (−1..1 when there are none).
fn bounds(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// A sample of a scatter plot: its position, class (index into the names) and whether it is
/// held out (drawn hollow) rather than a training sample (filled).
#[derive(Clone, Copy, Debug)]
pub struct Point {
    /// First discriminant axis.
    pub x: f64,
    /// Second discriminant axis (0 for a one-axis transform).
    pub y: f64,
    /// Class index into the names.
    pub class: usize,
    /// Held-out sample (hollow) rather than a training sample (filled).
    pub hollow: bool,
}

/// Projects labelled samples onto the first two discriminant axes of `lda` and plots them:
/// each sample is (features, class index into `names`, held out); the prototypes are crosses.
/// A class index past `names` is drawn grey as "other".
pub fn lda_scatter_png(
    path: &Path,
    title: &str,
    lda: &crate::classify::Lda,
    names: &[String],
    samples: &[(&[f64], usize, bool)],
) -> Result<()> {
    let mut points = Vec::with_capacity(samples.len());
    for &(v, class, hollow) in samples {
        let z = lda.transform(v)?;
        points.push(Point {
            x: z[0],
            y: z.get(1).copied().unwrap_or(0.0),
            class,
            hollow,
        });
    }
    let protos: Vec<(f64, f64, usize)> = lda
        .prototypes()
        .iter()
        .zip(lda.classes())
        .map(|(p, &k)| (p[0], p.get(1).copied().unwrap_or(0.0), k))
        .collect();
    scatter_png(path, title, names, &points, &protos)
}

/// Writes the scatter plot of `points` with `prototypes` ((x, y, class)) as a PNG.
pub fn scatter_png(
    path: &Path,
    title: &str,
    names: &[String],
    points: &[Point],
    prototypes: &[(f64, f64, usize)],
) -> Result<()> {
    let xs = points
        .iter()
        .map(|p| p.x)
        .chain(prototypes.iter().map(|p| p.0));
    let ys = points
        .iter()
        .map(|p| p.y)
        .chain(prototypes.iter().map(|p| p.1));
    let ((x0, x1), (y0, y1)) = (bounds(xs), bounds(ys));
    render(path, (900 + LEGEND_W, 650), |root| {
        root.fill(&WHITE).map_err(drawing)?;
        let (plot, side) = root.split_horizontally(900);
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, (FAMILY, 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(drawing)?;
        chart
            .configure_mesh()
            .x_desc("discriminant axis 1")
            .y_desc("discriminant axis 2")
            .label_style((FAMILY, 14))
            .axis_desc_style((FAMILY, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(drawing)?;
        let classes = names.len() + usize::from(points.iter().any(|p| p.class >= names.len()));
        let mut legend = Vec::new();
        for k in 0..classes {
            let c = if k < names.len() {
                colour(k)
            } else {
                RGBColor(90, 90, 90)
            };
            let mine = |hollow: bool| {
                points
                    .iter()
                    .filter(move |p| p.class.min(names.len()) == k && p.hollow == hollow)
                    .map(|p| (p.x, p.y))
            };
            let label = names.get(k).map_or("other", String::as_str);
            chart
                .draw_series(mine(false).map(|xy| Circle::new(xy, 4, c.filled())))
                .map_err(drawing)?;
            chart
                .draw_series(mine(true).map(|xy| Circle::new(xy, 5, c.stroke_width(2))))
                .map_err(drawing)?;
            legend.push((label.to_string(), Mark::Filled(c)));
        }
        // The marker kinds.
        let grey = RGBColor(60, 60, 60);
        if points.iter().any(|p| !p.hollow) {
            legend.push(("--labels sample (filled)".into(), Mark::Filled(grey)));
        }
        if points.iter().any(|p| p.hollow) {
            legend.push(("--test sample (hollow)".into(), Mark::Hollow(grey)));
        }
        chart
            .draw_series(
                prototypes
                    .iter()
                    .map(|&(x, y, _)| Cross::new((x, y), 9, BLACK.stroke_width(3))),
            )
            .map_err(drawing)?;
        legend.push(("class prototype".into(), Mark::Cross));
        chart
            .draw_series(
                prototypes
                    .iter()
                    .map(|&(x, y, k)| Circle::new((x, y), 3, colour(k).filled())),
            )
            .map_err(drawing)?;
        legend_panel(&side, "class", &legend)
    })
}

/// One strip of a strip chart: a series in [0, 1] drawn solid, a second one as a light band.
#[derive(Clone, Debug)]
pub struct Strip {
    /// The strip's label (a behaviour's name).
    pub label: String,
    /// Drawn as a line (activity).
    pub main: Vec<f64>,
    /// Drawn as a light band from 0 (context).
    pub light: Vec<f64>,
}

/// A strip chart over time [0, t_end]: one labelled strip per series, activities solid in the
/// palette colour, contexts as a light band (the thesis's figure 6.3), time ticks in seconds.
pub fn strips_png(path: &Path, title: &str, strips: &[Strip], t_end: f64) -> Result<()> {
    let n = strips.len().max(1);
    let (strip_h, top, axis, label_w) = (58u32, 44u32, 48u32, 190u32);
    let height = top + strip_h * n as u32 + axis;
    let t_end = t_end.max(1e-9);
    render(path, (1100, height), |root| {
        root.fill(&WHITE).map_err(drawing)?;
        let (head, rest) = root.split_vertically(top);
        head.draw_text(
            title,
            &TextStyle::from((FAMILY, 22)).pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Center,
            )),
            (550, top as i32 / 2),
        )
        .map_err(drawing)?;
        let (body, foot) = rest.split_vertically(strip_h * n as u32);
        let areas = body.split_evenly((n, 1));
        for (s, (strip, area)) in strips.iter().zip(&areas).enumerate() {
            let (label, plot) = area.split_horizontally(label_w);
            label
                .draw_text(
                    &strip.label,
                    &TextStyle::from((FAMILY, 15)).pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Right,
                        plotters::style::text_anchor::VPos::Center,
                    )),
                    (label_w as i32 - 40, strip_h as i32 / 2),
                )
                .map_err(drawing)?;
            let mut chart = ChartBuilder::on(&plot)
                .margin_right(20)
                .margin_top(4)
                .y_label_area_size(0)
                .build_cartesian_2d(0.0..t_end, 0.0..1.25)
                .map_err(drawing)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .disable_y_mesh()
                .x_labels(0)
                .y_labels(0)
                .draw()
                .map_err(drawing)?;
            // The 0 and 1 levels.
            for level in [0.0, 1.0] {
                chart
                    .draw_series(LineSeries::new(
                        [(0.0, level), (t_end, level)],
                        RGBColor(210, 210, 210),
                    ))
                    .map_err(drawing)?;
            }
            let c = colour(s);
            let faint = c.mix(0.25);
            let at = |i: usize, len: usize| t_end * i as f64 / (len.max(2) - 1) as f64;
            let len = strip.light.len();
            chart
                .draw_series(AreaSeries::new(
                    strip
                        .light
                        .iter()
                        .enumerate()
                        .map(|(i, v)| (at(i, len), v.clamp(0.0, 1.0))),
                    0.0,
                    faint,
                ))
                .map_err(drawing)?
                .label("context C")
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 16, y + 5)], faint.filled())
                });
            let len = strip.main.len();
            chart
                .draw_series(LineSeries::new(
                    strip
                        .main
                        .iter()
                        .enumerate()
                        .map(|(i, v)| (at(i, len), v.clamp(0.0, 1.2))),
                    c.stroke_width(2),
                ))
                .map_err(drawing)?
                .label("activity |n|")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            if s == 0 {
                chart
                    .configure_series_labels()
                    .label_font((FAMILY, 12))
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(150, 150, 150))
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()
                    .map_err(drawing)?;
            }
        }
        // The time axis, under the last strip.
        let (_, foot) = foot.split_horizontally(label_w);
        let mut axis_chart = ChartBuilder::on(&foot)
            .margin_right(20)
            .x_label_area_size(axis - 2)
            .build_cartesian_2d(0.0..t_end, 0.0..1.0)
            .map_err(drawing)?;
        axis_chart
            .configure_mesh()
            .disable_mesh()
            .y_labels(0)
            .x_desc("time (s)")
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 14))
            .x_label_formatter(&|t| format!("{t:.0}"))
            .draw()
            .map_err(drawing)?;
        Ok(())
    })
}

/// A stream's distances to each class over its frames (thin: as measured, thick: low-pass
/// filtered, SPEC §6) and, in a band below, the stable class of each frame.
pub fn distances_png(
    path: &Path,
    title: &str,
    names: &[String],
    raw: &[Vec<f64>],
    filtered: &[Vec<f64>],
    stable: &[Option<usize>],
) -> Result<()> {
    let frames = raw.len();
    let (_, y1) = bounds(raw.iter().chain(filtered).flatten().copied());
    let y1 = y1.max(1e-9);
    let x1 = frames.max(2) as f64 - 1.0;
    render(path, (1000 + LEGEND_W, 600), |root| {
        root.fill(&WHITE).map_err(drawing)?;
        let (root, side) = root.split_horizontally(1000);
        let (top, bottom) = root.split_vertically(520);
        let mut chart = ChartBuilder::on(&top)
            .caption(title, (FAMILY, 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x1, 0.0..y1)
            .map_err(drawing)?;
        chart
            .configure_mesh()
            .x_desc("frame")
            .y_desc("distance to class")
            .label_style((FAMILY, 13))
            .axis_desc_style((FAMILY, 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(drawing)?;
        let mut legend = Vec::new();
        for (k, name) in names.iter().enumerate() {
            let c = colour(k);
            let line = |rows: &[Vec<f64>]| {
                rows.iter()
                    .enumerate()
                    .filter_map(move |(t, d)| {
                        d.get(k).filter(|v| v.is_finite()).map(|&v| (t as f64, v))
                    })
                    .collect::<Vec<_>>()
            };
            chart
                .draw_series(LineSeries::new(line(raw), c.mix(0.45).stroke_width(1)))
                .map_err(drawing)?;
            chart
                .draw_series(LineSeries::new(line(filtered), c.stroke_width(3)))
                .map_err(drawing)?;
            legend.push((name.clone(), Mark::Band(c)));
        }
        let grey = RGBColor(60, 60, 60);
        legend.push((
            "per frame (thin)".into(),
            Mark::Line(RGBColor(160, 160, 160), 1),
        ));
        legend.push(("filtered (thick)".into(), Mark::Line(grey, 3)));
        legend.push(("stable class (bottom)".into(), Mark::Band(grey)));
        legend_panel(&side, "class", &legend)?;
        // The stable class of each frame as a coloured band.
        let mut band = ChartBuilder::on(&bottom)
            .margin_left(12)
            .margin_right(12)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x1, 0.0..1.0)
            .map_err(drawing)?;
        band.configure_mesh()
            .disable_mesh()
            .x_labels(0)
            .y_labels(0)
            .y_desc("stable class")
            .axis_desc_style((FAMILY, 13))
            .draw()
            .map_err(drawing)?;
        band.draw_series(stable.iter().enumerate().filter_map(|(t, k)| {
            k.map(|k| {
                let x = t as f64;
                Rectangle::new([(x - 0.5, 0.1), (x + 0.5, 0.9)], colour(k).filled())
            })
        }))
        .map_err(drawing)?;
        Ok(())
    })
}

/// The activities (solid) and contexts (light) of every behaviour of a simulated run, one strip
/// each (the thesis's figure 6.3).
pub fn trace_png(path: &Path, title: &str, trace: &crate::behavior::Trace) -> Result<()> {
    let strips: Vec<Strip> = trace
        .names
        .iter()
        .enumerate()
        .map(|(i, name)| Strip {
            label: name.clone(),
            main: trace.rows.iter().map(|r| r.n[i]).collect(),
            light: trace.rows.iter().map(|r| r.c[i]).collect(),
        })
        .collect();
    let t_end = trace.rows.last().map_or(1.0, |r| r.t);
    strips_png(path, title, &strips, t_end)
}
