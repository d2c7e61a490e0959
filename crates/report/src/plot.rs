//! SVG panels drawn with plotters' SVG backend: time-series panels (lines, filled bands, a logarithmic y
//! axis on request) and the status-flag lanes. Each panel is one `<svg class="plot" data-panel="…">`
//! element; the legend and title are HTML around it (see `html.rs`).

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::ReportError;

/// Plot size, px (the page scales it to its column width).
pub const WIDTH_PX: u32 = 480;
/// Plot height, px.
pub const HEIGHT_PX: u32 = 250;
const FONT: &str = "sans-serif";

/// A line (possibly broken into segments by gaps).
#[derive(Clone, Debug)]
pub struct Line {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Dashed (bounds) or solid.
    pub dashed: bool,
    /// Stroke width, px.
    pub width: u32,
    /// Runs of points `(t_s, value)`.
    pub segments: Vec<Vec<(f64, f64)>>,
}

/// A filled band (e.g. ±2σ).
#[derive(Clone, Debug)]
pub struct Band {
    /// Legend text.
    pub label: String,
    /// Colour (drawn translucent).
    pub color: RGBColor,
    /// Closed polygons.
    pub polygons: Vec<Vec<(f64, f64)>>,
}

/// A time-series panel.
#[derive(Clone, Debug)]
pub struct Panel {
    /// `data-panel` kind (`q`, `qd`, `tau`, `innovation`, `nis`, `nis-total`).
    pub kind: &'static str,
    /// Title (HTML caption and the SVG's accessible name).
    pub title: String,
    /// y-axis description with its unit.
    pub y_desc: String,
    /// Values are log₁₀ of the quantity; tick labels show the quantity.
    pub log_y: bool,
    /// Time span of the run, s.
    pub x_range: (f64, f64),
    /// Bands, drawn first.
    pub bands: Vec<Band>,
    /// Lines, drawn over the bands in order.
    pub lines: Vec<Line>,
}

fn plot_err(title: &str, e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot { panel: title.to_string(), message: e.to_string() }
}

/// The `q` quantile of `v` (sorted in place; `v` non-empty).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A padded y range covering every finite line value and the bands between their 1 % and 99 % quantiles
/// (so that a wide start-up band, e.g. from a large initial covariance, does not flatten the rest; the
/// band is cut at the panel's edge). A flat or empty panel gets ±1 around it.
fn y_range(p: &Panel) -> (f64, f64) {
    let lines = p.lines.iter().flat_map(|l| l.segments.iter().flatten()).map(|pt| pt.1).filter(|v| v.is_finite());
    let (mut lo, mut hi) = lines.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let mut band: Vec<f64> =
        p.bands.iter().flat_map(|b| b.polygons.iter().flatten()).map(|pt| pt.1).filter(|v| v.is_finite()).collect();
    if !band.is_empty() {
        lo = lo.min(quantile(&mut band, 0.01));
        hi = hi.max(quantile(&mut band, 0.99));
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        return (lo - pad, hi + pad);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// A time span that plotters can draw (non-empty, finite).
fn x_range(p: &Panel) -> (f64, f64) {
    let (a, b) = p.x_range;
    if a.is_finite() && b.is_finite() && b > a { (a, b) } else { (0.0, 1.0) }
}

/// Tick label of a linear axis spanning `span`: rounded to a thousandth of the span, without trailing
/// zeros or `-0`.
fn lin_tick(y: f64, span: f64) -> String {
    let decimals = (3.0 - span.abs().max(1e-300).log10().floor()).clamp(0.0, 12.0) as usize;
    let mut s = format!("{y:.decimals$}");
    if s.contains('.') {
        s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    }
    if s == "-0" { "0".to_string() } else { s }
}

/// Tick label of a log₁₀ value: the quantity with two significant digits.
fn log_tick(y: f64) -> String {
    let v = 10f64.powf(y);
    if (1e-3..1e4).contains(&v) { format!("{}", format_sig(v, 2)) } else { format!("{v:.0e}") }
}

/// `v` rounded to `digits` significant digits, without trailing zeros.
fn format_sig(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

/// Renders a time-series panel as an SVG element.
pub fn render(p: &Panel) -> Result<String, ReportError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH_PX, HEIGHT_PX)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&p.title, e))?;
        let (x0, x1) = x_range(p);
        let (y0, y1) = y_range(p);
        let clamp = |q: &(f64, f64)| (q.0, q.1.clamp(y0, y1));
        let mut chart = ChartBuilder::on(&root)
            .margin(8)
            .margin_right(18)
            .x_label_area_size(40)
            .y_label_area_size(68)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err(&p.title, e))?;
        let log_fmt = |y: &f64| log_tick(*y);
        let lin_fmt = |y: &f64| lin_tick(*y, y1 - y0);
        let fmt: &dyn Fn(&f64) -> String = if p.log_y { &log_fmt } else { &lin_fmt };
        let x_fmt = |x: &f64| lin_tick(*x, x1 - x0);
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .x_label_formatter(&x_fmt)
            .y_desc(p.y_desc.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .max_light_lines(2)
            .light_line_style(RGBColor(242, 242, 242))
            .bold_line_style(RGBColor(215, 215, 215))
            .y_label_formatter(fmt)
            .draw()
            .map_err(|e| plot_err(&p.title, e))?;
        for b in &p.bands {
            let style = b.color.mix(0.22).filled();
            let polys = b
                .polygons
                .iter()
                .filter(|q| q.len() >= 3)
                .map(|q| Polygon::new(q.iter().map(clamp).collect::<Vec<_>>(), style));
            chart.draw_series(polys).map_err(|e| plot_err(&p.title, e))?;
        }
        for l in &p.lines {
            let style = l.color.stroke_width(l.width);
            for seg in l.segments.iter().filter(|s| !s.is_empty()) {
                let points = seg.iter().map(clamp);
                if l.dashed {
                    chart.draw_series(DashedLineSeries::new(points, 8, 5, style)).map_err(|e| plot_err(&p.title, e))?;
                } else {
                    chart.draw_series(LineSeries::new(points, style)).map_err(|e| plot_err(&p.title, e))?;
                }
            }
        }
        root.present().map_err(|e| plot_err(&p.title, e))?;
    }
    Ok(tag_svg(&svg, p.kind, &p.title, WIDTH_PX))
}

/// One lane of the status panel: a flag's name, its colour and the time intervals where it was set.
#[derive(Clone, Debug)]
pub struct Lane {
    /// Flag name.
    pub name: String,
    /// Colour.
    pub color: RGBColor,
    /// `(from_s, to_s)` intervals.
    pub spans: Vec<(f64, f64)>,
}

/// Width of the status panel, px (it spans the page).
pub const STATUS_WIDTH_PX: u32 = 960;

/// Renders the status lanes (first lane on top) as an SVG element.
pub fn render_status(title: &str, lanes: &[Lane], span: (f64, f64)) -> Result<String, ReportError> {
    let mut svg = String::new();
    let n = lanes.len().max(1) as i32;
    let height = (70 + 26 * n as u32).max(110);
    {
        let root = SVGBackend::with_string(&mut svg, (STATUS_WIDTH_PX, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(title, e))?;
        let (x0, x1) = if span.0.is_finite() && span.1 > span.0 { span } else { (0.0, 1.0) };
        let mut chart = ChartBuilder::on(&root)
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(165)
            .build_cartesian_2d(x0..x1, 0.0..f64::from(n))
            .map_err(|e| plot_err(title, e))?;
        let x_fmt = |x: &f64| lin_tick(*x, x1 - x0);
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .x_label_formatter(&x_fmt)
            .disable_y_mesh()
            .y_labels(0)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .max_light_lines(2)
            .light_line_style(RGBColor(242, 242, 242))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(|e| plot_err(title, e))?;
        // Lane k (the first on top) is the band [n − 1 − k + 0.15, n − k − 0.15]; its name is written left
        // of the plot area, level with the lane.
        let name_style = TextStyle::from((FONT, 13).into_font()).pos(Pos::new(HPos::Right, VPos::Center));
        let names: Vec<String> = if lanes.is_empty() {
            vec!["(no flags set)".into()]
        } else {
            lanes.iter().map(|l| l.name.clone()).collect()
        };
        for (k, name) in names.iter().enumerate() {
            let y = f64::from(n) - 0.5 - k as f64;
            let (px, py) = chart.backend_coord(&(x0, y));
            root.draw(&Text::new(name.clone(), (px - 8, py), name_style.clone())).map_err(|e| plot_err(title, e))?;
        }
        for (k, lane) in lanes.iter().enumerate() {
            let y = f64::from(n) - 1.0 - k as f64;
            let style = lane.color.filled();
            let rects = lane.spans.iter().map(|&(a, b)| Rectangle::new([(a, y + 0.15), (b, y + 0.85)], style));
            chart.draw_series(rects).map_err(|e| plot_err(title, e))?;
        }
        root.present().map_err(|e| plot_err(title, e))?;
    }
    Ok(tag_svg(&svg, "status", title, STATUS_WIDTH_PX))
}

/// Replaces plotters' `<svg …>` opening tag with one that the page can style and count (`class="plot"`,
/// `data-panel`, an accessible name) and that carries no namespace URL (the page is HTML).
fn tag_svg(svg: &str, kind: &str, title: &str, width: u32) -> String {
    let body = svg.find("<svg").and_then(|a| svg[a..].find('>').map(|b| &svg[a + b + 1..])).unwrap_or(svg);
    let height = svg
        .split("height=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .and_then(|s| s.parse::<u32>().ok())
        .unwrap_or(HEIGHT_PX);
    format!(
        "<svg class=\"plot\" data-panel=\"{kind}\" viewBox=\"0 0 {width} {height}\" width=\"{width}\" height=\"{height}\" role=\"img\" aria-label=\"{}\">{body}",
        crate::html::escape(title)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panel_svg_is_tagged_and_has_no_namespace_url() {
        let p = Panel {
            kind: "q",
            title: "a <joint> & more".into(),
            y_desc: "q (deg)".into(),
            log_y: false,
            x_range: (0.0, 1.0),
            bands: vec![Band {
                label: "±2σ".into(),
                color: BLUE,
                polygons: vec![vec![(0.0, 1.0), (1.0, 1.0), (1.0, -1.0)]],
            }],
            lines: vec![Line {
                label: "q".into(),
                color: BLUE,
                dashed: false,
                width: 1,
                segments: vec![vec![(0.0, 0.0), (1.0, 0.5)]],
            }],
        };
        let s = render(&p).unwrap_or_default();
        assert!(s.starts_with("<svg class=\"plot\" data-panel=\"q\""), "{}", &s[..80.min(s.len())]);
        assert!(s.contains("aria-label=\"a &lt;joint&gt; &amp; more\""));
        assert!(!s.contains("http"));
        assert!(s.contains("<polyline") && s.contains("<polygon"));
        assert!(s.trim_end().ends_with("</svg>"));
    }

    #[test]
    fn empty_and_flat_panels_still_render() {
        let mut p = Panel {
            kind: "nis",
            title: "t".into(),
            y_desc: "NIS".into(),
            log_y: true,
            x_range: (f64::NAN, f64::NAN),
            bands: vec![],
            lines: vec![],
        };
        assert!(render(&p).is_ok());
        p.lines.push(Line {
            label: "c".into(),
            color: RED,
            dashed: true,
            width: 1,
            segments: vec![vec![(0.0, 2.0), (1.0, 2.0)]],
        });
        assert!(render(&p).is_ok());
        assert!(render_status("s", &[], (0.0, 1.0)).is_ok());
    }

    #[test]
    fn log_ticks_show_the_quantity() {
        assert_eq!(log_tick(2.0), "100");
        assert_eq!(log_tick(-1.0), "0.1");
        assert_eq!(log_tick(0.5), "3.2");
    }

    #[test]
    fn linear_ticks_have_the_decimals_the_span_needs() {
        assert_eq!(lin_tick(-5.551e-17, 1.2), "0");
        assert_eq!(lin_tick(0.25, 1.2), "0.25");
        assert_eq!(lin_tick(150.0, 400.0), "150");
        assert_eq!(lin_tick(-0.11, 0.08), "-0.11");
        assert_eq!(lin_tick(0.5, 0.5), "0.5");
        assert_eq!(lin_tick(0.0012, 0.004), "0.0012");
    }
}
