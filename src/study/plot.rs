//! The two plots of a study report, drawn with plotters into PNG files: RMSE against median
//! GPU time, and RMSE against step. Text uses the DejaVu Sans font committed under `assets/`
//! (Bitstream Vera licence, `assets/DejaVuSans-LICENSE.txt`), registered with ab_glyph.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::error::{Error, Result};
use crate::study::metrics::{Metric, HALF_LEVEL};
use crate::study::plan::step_label;
use crate::study::runner::{StudyPoint, StudyReport};

/// The font embedded for plot text.
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// The family name plot text asks for.
const FAMILY: &str = "sans-serif";

/// Plot size in pixels: the chart on the left, the legend beside it on the right.
pub const SIZE: (u32, u32) = (1500, 800);

/// Width of the chart part of a plot; the rest is the legend.
const CHART_WIDTH: u32 = 1080;

/// Errors at or below this are drawn at this value (log axes cannot show 0).
const PLOT_FLOOR: f64 = 1e-12;

fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(Error::Unsupported("the embedded plot font is not a valid TrueType font".into()))
    }
}

/// Distinct colours for polylines: Tableau 10, then six darker or more saturated ones.
const PALETTE: [RGBColor; 16] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 128),
    RGBColor(128, 0, 0),
    RGBColor(0, 100, 80),
    RGBColor(200, 150, 0),
    RGBColor(90, 0, 140),
    RGBColor(0, 0, 0),
];

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// How a polyline's points are marked: circles for the ray caster, squares for slices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Marker {
    Circle,
    Square,
}

fn marker_of(points: &[&StudyPoint]) -> Marker {
    if points.first().is_some_and(|p| p.method == "slice") {
        Marker::Square
    } else {
        Marker::Circle
    }
}

/// One legend row: a line sample in `style`, a marker (or none) and the text.
struct LegendEntry {
    text: String,
    colour: RGBColor,
    marker: Option<Marker>,
    dashed: bool,
    open_circle: bool,
}

/// Draws `entries` top-down into `area` (the right-hand part of a plot).
fn draw_legend(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    entries: &[LegendEntry],
    path: &Path,
) -> Result<()> {
    let f = fail(path);
    let (x0, mut y) = (8i32, 60i32);
    let row = 22i32;
    for e in entries {
        let style = e.colour.stroke_width(if e.dashed { 1 } else { 3 });
        if e.dashed {
            for k in 0..3 {
                area.draw(&PathElement::new([(x0 + k * 10, y), (x0 + k * 10 + 6, y)], style))
                    .map_err(|err| f(err.to_string()))?;
            }
        } else {
            area.draw(&PathElement::new([(x0, y), (x0 + 28, y)], style)).map_err(|err| f(err.to_string()))?;
        }
        match e.marker {
            Some(Marker::Circle) => area.draw(&Circle::new((x0 + 14, y), 4, e.colour.filled())),
            Some(Marker::Square) => area.draw(&Rectangle::new([(x0 + 10, y - 4), (x0 + 18, y + 4)], e.colour.filled())),
            None => Ok(()),
        }
        .map_err(|err| f(err.to_string()))?;
        if e.open_circle {
            area.draw(&Circle::new((x0 + 14, y), 8, e.colour.stroke_width(2))).map_err(|err| f(err.to_string()))?;
        }
        area.draw(&Text::new(e.text.clone(), (x0 + 38, y - 8), (FAMILY, 14))).map_err(|err| f(err.to_string()))?;
        y += row;
    }
    Ok(())
}

fn floor(e: f64) -> f64 {
    if e.is_finite() {
        e.max(PLOT_FLOOR)
    } else {
        PLOT_FLOOR
    }
}

/// A log range covering `values` with a margin, at least one decade wide.
fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !(lo.is_finite() && hi > 0.0) {
        return 1e-6..1.0;
    }
    let (mut lo, mut hi) = (lo / 2.0, hi * 2.0);
    if hi / lo < 10.0 {
        let mid = (hi * lo).sqrt();
        lo = mid / 3.2;
        hi = mid * 3.2;
    }
    lo..hi
}

/// Encodes an RGB plot buffer as PNG.
fn save_png(pixels: Vec<u8>, path: &Path) -> Result<()> {
    let f = fail(path);
    let image = image::RgbImage::from_raw(SIZE.0, SIZE.1, pixels).ok_or_else(|| f("plot buffer size".into()))?;
    image.save(path).map_err(|e| f(e.to_string()))
}

fn fail(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |problem| Error::ImageOutput { path: path.to_path_buf(), problem }
}

/// Draws the markers of one polyline.
macro_rules! draw_markers {
    ($chart:expr, $coords:expr, $marker:expr, $c:expr, $f:expr) => {
        match $marker {
            Marker::Circle => $chart.draw_series($coords.iter().map(|&xy| Circle::new(xy, 4, $c.filled()))).map(|_| ()),
            Marker::Square => $chart
                .draw_series(
                    $coords.iter().map(|&xy| EmptyElement::at(xy) + Rectangle::new([(-4, -4), (4, 4)], $c.filled())),
                )
                .map(|_| ()),
        }
        .map_err(|e| $f(e.to_string()))
    };
}

/// Plot (a): RMSE against median GPU time, log-log; one polyline per method and setting (ray
/// caster: circles, slices: squares), each point labelled with its step in voxels (or, in the K
/// sweep, its K); the non-dominated RMSE front over both paths as large open circles joined by
/// a dashed black line; horizontal lines at half an 8-bit level (1/510) and 1e-4. The legend is
/// beside the chart.
pub fn plot_error_against_time(report: &StudyReport, path: &Path) -> Result<()> {
    ensure_font()?;
    let f = fail(path);
    let series = report.series();
    let x_range = log_range(report.points.iter().map(|p| p.timing.time_ms()));
    let y_range = log_range(report.points.iter().map(|p| floor(p.error.rmse)).chain([HALF_LEVEL, 1e-4]));
    // Drawn into memory and encoded by `image` (plotters' own encoder would pull a second
    // copy of the image crate into the build).
    let mut pixels = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| f(e.to_string()))?;
        let (left, right) = root.split_horizontally(CHART_WIDTH);
        let time_axis = if report.points.iter().all(|p| p.timing.gpu_ms.is_some()) {
            "median GPU time per frame (ms, timestamps)"
        } else {
            "median wall time per frame (ms)"
        };
        let mut chart = ChartBuilder::on(&left)
            .caption(
                format!(
                    "{}: RMSE against time ({}x{}, {})",
                    report.scene.name, report.scene.width, report.scene.height, report.device.name
                ),
                (FAMILY, 22),
            )
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(x_range.clone().log_scale(), y_range.clone().log_scale())
            .map_err(|e| f(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(time_axis)
            .y_desc("RMSE against the f64 reference (linear RGB)")
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 17))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .x_label_formatter(&|v| format!("{v}"))
            .draw()
            .map_err(|e| f(e.to_string()))?;
        for (level, name) in [(HALF_LEVEL, "1/510 (half an 8-bit level)"), (1e-4, "1e-4")] {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x_range.start, level), (x_range.end, level)],
                    8,
                    6,
                    BLACK.mix(0.5).stroke_width(1),
                ))
                .map_err(|e| f(e.to_string()))?;
            chart
                .draw_series([Text::new(name.to_string(), (x_range.start * 1.05, level * 1.15), (FAMILY, 14))])
                .map_err(|e| f(e.to_string()))?;
        }
        let mut legend = Vec::new();
        for (i, s) in series.iter().enumerate() {
            let pts: Vec<&StudyPoint> = report.series_points(s);
            let c = colour(i);
            let marker = marker_of(&pts);
            let coords: Vec<(f64, f64)> = pts.iter().map(|p| (p.timing.time_ms(), floor(p.error.rmse))).collect();
            chart.draw_series(LineSeries::new(coords.clone(), c.stroke_width(2))).map_err(|e| f(e.to_string()))?;
            draw_markers!(chart, coords, marker, c, f)?;
            chart
                .draw_series(pts.iter().zip(&coords).map(|(p, &xy)| {
                    EmptyElement::at(xy) + Text::new(p.label.clone(), (5, -16), (FAMILY, 12).into_font().color(&c))
                }))
                .map_err(|e| f(e.to_string()))?;
            legend.push(LegendEntry {
                text: s.clone(),
                colour: c,
                marker: Some(marker),
                dashed: false,
                open_circle: false,
            });
        }
        if let Some(front) = report.fronts.iter().find(|fr| fr.metric == Metric::Rmse) {
            let coords: Vec<(f64, f64)> = front
                .points
                .iter()
                .map(|&i| (report.points[i].timing.time_ms(), floor(report.points[i].error.rmse)))
                .collect();
            chart
                .draw_series(DashedLineSeries::new(coords.clone(), 5, 4, BLACK.stroke_width(1)))
                .map_err(|e| f(e.to_string()))?;
            chart
                .draw_series(coords.iter().map(|&xy| Circle::new(xy, 9, BLACK.stroke_width(2))))
                .map_err(|e| f(e.to_string()))?;
            legend.push(LegendEntry {
                text: "non-dominated front (RMSE, both paths)".into(),
                colour: BLACK,
                marker: None,
                dashed: true,
                open_circle: true,
            });
        }
        draw_legend(&right, &legend, path)?;
        root.present().map_err(|e| f(e.to_string()))?;
    }
    save_png(pixels, path)
}

/// Plot (b): RMSE against step in voxels (for slices the slab thickness; object-step: the
/// step), log-log; solid lines are the GPU against the reference (ray caster: circles, slices:
/// squares), dashed lines the f64 replay of the same scheme against the reference (the
/// discretization error alone), so where they part is the round-off / sampler floor; slope-1
/// and slope-2 guides through the coarsest point of the first polyline. Polylines at a single
/// step (the K sweep) are left out.
pub fn plot_error_against_step(report: &StudyReport, path: &Path) -> Result<()> {
    ensure_font()?;
    let f = fail(path);
    let series: Vec<String> =
        report.series().into_iter().filter(|s| report.series_points(s).iter().all(|p| p.labelled_by_step())).collect();
    let shown: Vec<&StudyPoint> = series.iter().flat_map(|s| report.series_points(s)).collect();
    let x_range = log_range(shown.iter().map(|p| p.step_voxels));
    let replay_errors = shown.iter().filter_map(|p| p.replay.as_ref().map(|r| floor(r.discretization.rmse)));
    let y_range = log_range(shown.iter().map(|p| floor(p.error.rmse)).chain(replay_errors));
    // Drawn into memory and encoded by `image` (plotters' own encoder would pull a second
    // copy of the image crate into the build).
    let mut pixels = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| f(e.to_string()))?;
        let (left, right) = root.split_horizontally(CHART_WIDTH);
        let mut chart = ChartBuilder::on(&left)
            .caption(
                format!("{}: RMSE against step ({}x{})", report.scene.name, report.scene.width, report.scene.height),
                (FAMILY, 22),
            )
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(x_range.clone().log_scale(), y_range.clone().log_scale())
            .map_err(|e| f(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("step Δ (voxels of the smallest spacing; slices: slab thickness)")
            .y_desc("RMSE against the f64 reference (linear RGB)")
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 17))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .x_label_formatter(&|v| step_label(*v))
            .draw()
            .map_err(|e| f(e.to_string()))?;
        // Guides through the coarsest point of the first polyline.
        if let Some(anchor) = series.first().and_then(|s| report.series_points(s).first().copied()) {
            let (x0, y0) = (anchor.step_voxels, floor(anchor.error.rmse));
            for (slope, name) in [(1.0, "slope 1"), (2.0, "slope 2")] {
                let at = |x: f64| y0 * (x / x0).powf(slope);
                let x_lo = x_range.start.max(x0 * (y_range.start / y0).powf(1.0 / slope));
                chart
                    .draw_series(DashedLineSeries::new(
                        [(x0 * 1.0, at(x0)), (x_lo, at(x_lo))],
                        10,
                        6,
                        BLACK.mix(0.45).stroke_width(1),
                    ))
                    .map_err(|e| f(e.to_string()))?;
                let xm = (x0 * x_lo).sqrt();
                chart
                    .draw_series([Text::new(name.to_string(), (xm, at(xm) * 0.6), (FAMILY, 14))])
                    .map_err(|e| f(e.to_string()))?;
            }
        }
        let mut legend = Vec::new();
        let mut any_replay = false;
        let all_series = report.series();
        for s in &series {
            // The colour of a polyline is the same in both plots.
            let i = all_series.iter().position(|x| x == s).unwrap_or(0);
            let pts = report.series_points(s);
            let c = colour(i);
            let marker = marker_of(&pts);
            let gpu: Vec<(f64, f64)> = pts.iter().map(|p| (p.step_voxels, floor(p.error.rmse))).collect();
            chart.draw_series(LineSeries::new(gpu.clone(), c.stroke_width(2))).map_err(|e| f(e.to_string()))?;
            draw_markers!(chart, gpu, marker, c, f)?;
            legend.push(LegendEntry {
                text: s.clone(),
                colour: c,
                marker: Some(marker),
                dashed: false,
                open_circle: false,
            });
            let replay: Vec<(f64, f64)> = pts
                .iter()
                .filter_map(|p| p.replay.as_ref().map(|r| (p.step_voxels, floor(r.discretization.rmse))))
                .collect();
            if replay.len() >= 2 {
                any_replay = true;
                chart
                    .draw_series(DashedLineSeries::new(replay.clone(), 6, 4, c.stroke_width(1)))
                    .map_err(|e| f(e.to_string()))?;
                chart
                    .draw_series(replay.iter().map(|&xy| TriangleMarker::new(xy, 4, c.stroke_width(1))))
                    .map_err(|e| f(e.to_string()))?;
            }
        }
        if any_replay {
            legend.push(LegendEntry {
                text: "dashed, triangles: f64 replay of the same scheme".into(),
                colour: RGBColor(100, 100, 100),
                marker: None,
                dashed: true,
                open_circle: false,
            });
            legend.push(LegendEntry {
                text: "   (no f32, no sampler; ray caster only)".into(),
                colour: WHITE,
                marker: None,
                dashed: false,
                open_circle: false,
            });
        }
        draw_legend(&right, &legend, path)?;
        root.present().map_err(|e| f(e.to_string()))?;
    }
    save_png(pixels, path)
}
