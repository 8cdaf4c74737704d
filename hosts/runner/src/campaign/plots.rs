//! The report's plots, drawn with `plotters` into SVG (its SVG backend only: no font files are
//! read, text goes into the SVG as text and is laid out by whoever renders it; the report
//! renders PNG copies with resvg and the system fonts, like the reset cards).
//!
//! - [`chart`]: a value per round per arm with whiskers (success with Wilson or t intervals,
//!   failure rate on a log scale);
//! - [`scatter`]: initial states over two reset dimensions, coloured by outcome;
//! - [`rates`]: the same, coloured by a failure rate (`campaign diagnose`'s maps).

use plotters::prelude::*;

use crate::Context;
use crate::Failure;

/// One colour per arm, in arm order (ColorBrewer Dark2).
const COLOURS: [RGBColor; 8] = [
    RGBColor(0x1b, 0x9e, 0x77),
    RGBColor(0xd9, 0x5f, 0x02),
    RGBColor(0x75, 0x70, 0xb3),
    RGBColor(0xe7, 0x29, 0x8a),
    RGBColor(0x66, 0xa6, 0x1e),
    RGBColor(0xe6, 0xab, 0x02),
    RGBColor(0xa6, 0x76, 0x1d),
    RGBColor(0x66, 0x66, 0x66),
];

/// The font family of every text: the one the reset cards use first, then the generic family
/// (resvg maps a bare `sans-serif` to a family that may not be installed, and draws no text).
const FONT: &str = "DejaVu Sans, Arial, sans-serif";

/// Writes a chart as `out/NAME.svg` and `out/NAME.png` (each whole or not at all).
pub fn save(
    out: &std::path::Path,
    name: &str,
    svg: &str,
    fonts: &std::sync::Arc<resvg::usvg::fontdb::Database>,
) -> Result<(), Failure> {
    let write = |file: String, bytes: &[u8]| {
        mulligan_host::fs::write_atomically(&out.join(&file), bytes).or_other(|| format!("writing {file}"))
    };
    write(format!("{name}.svg"), svg.as_bytes())?;
    let png = crate::card::render_at(svg, 1.5, fonts).map_err(Failure::other)?;
    let bytes = png.encode_png().or_other(|| format!("encoding {name}.png"))?;
    write(format!("{name}.png"), &bytes)
}

fn failed(e: impl std::fmt::Display) -> Failure {
    Failure::other(format!("drawing a plot: {e}"))
}

/// A series: its name and `(round, value, low, high)` points.
pub type Series = (String, Vec<(u32, f64, f64, f64)>);

/// A line chart over rounds `1..=rounds`, one series per arm with its whiskers; `log` draws the
/// y axis as log10 over `[floor, 1]` (values below `floor` are drawn at it).
pub fn chart(
    title: &str,
    ylabel: &str,
    rounds: u32,
    series: &[Series],
    log: bool,
    floor: f64,
) -> Result<String, Failure> {
    // A log axis is a linear axis over log10 of the values, labelled with the values.
    let (lo, floor) = if log { (floor.max(1e-12).log10(), floor.max(1e-12)) } else { (0.0, 0.0) };
    let y = move |v: f64| if log { v.max(floor).log10() } else { v };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(failed)?;
        let mut c = ChartBuilder::on(&root)
            .caption(title, (FONT, 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .right_y_label_area_size(0)
            .build_cartesian_2d(0.5f64..f64::from(rounds.max(1)) + 0.5, lo..(if log { 0.0 } else { 1.0 }))
            .map_err(failed)?;
        let ylab = move |v: &f64| if log { format!("{}", 10f64.powf(*v)) } else { format!("{:.0}%", v * 100.0) };
        c.configure_mesh()
            .x_desc("round")
            .y_desc(ylabel)
            .x_labels(rounds.max(1) as usize + 1)
            .x_label_formatter(&|v| if v.fract().abs() < 1e-9 && *v >= 1.0 { format!("{v:.0}") } else { String::new() })
            .y_labels(if log { (-lo).ceil() as usize + 1 } else { 6 })
            .y_label_formatter(&ylab)
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .light_line_style(WHITE)
            .draw()
            .map_err(failed)?;
        for (i, (name, points)) in series.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            let offset = (i as f64 - (series.len() as f64 - 1.0) / 2.0) * 0.03;
            let at = |r: u32| f64::from(r) + offset;
            c.draw_series(LineSeries::new(points.iter().map(|&(r, v, _, _)| (at(r), y(v))), colour.stroke_width(2)))
                .map_err(failed)?
                .label(name.as_str())
                .legend(move |(x, yy)| Rectangle::new([(x, yy - 5), (x + 12, yy + 5)], colour.filled()));
            c.draw_series(
                points.iter().map(|&(r, v, l, h)| ErrorBar::new_vertical(at(r), y(l), y(v), y(h), colour.filled(), 8)),
            )
            .map_err(failed)?;
            c.draw_series(points.iter().map(|&(r, v, _, _)| Circle::new((at(r), y(v)), 4, colour.filled())))
                .map_err(failed)?;
        }
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font((FONT, 13))
            .draw()
            .map_err(failed)?;
        root.present().map_err(failed)?;
    }
    Ok(svg)
}

/// A scatter of states over two dimensions `(name, low, high)`, coloured by outcome
/// (`Some(true)` success, `Some(false)` failure, `None` a collected state).
pub fn scatter(
    title: &str,
    dx: &(String, f64, f64),
    dy: &(String, f64, f64),
    points: &[(f64, f64, Option<bool>)],
) -> Result<String, Failure> {
    let dots: Vec<(f64, f64, RGBColor, i32)> = points
        .iter()
        .map(|&(a, b, ok)| match ok {
            Some(true) => (a, b, SUCCESS, 4),
            Some(false) => (a, b, FAILURE, 4),
            None => (a, b, RGBColor(0x3b, 0x6f, 0xb6), 3),
        })
        .collect();
    dots_over(title, dx, dy, &dots)
}

const SUCCESS: RGBColor = RGBColor(0x1b, 0x9e, 0x77);
const FAILURE: RGBColor = RGBColor(0xd7, 0x30, 0x1f);

/// A scatter of states over two dimensions coloured by a failure rate in [0, 1], from the
/// success colour (0) to the failure colour (1).
pub fn rates(
    title: &str,
    dx: &(String, f64, f64),
    dy: &(String, f64, f64),
    points: &[(f64, f64, f64)],
) -> Result<String, Failure> {
    let mix = |a: u8, b: u8, t: f64| (f64::from(a) + (f64::from(b) - f64::from(a)) * t.clamp(0.0, 1.0)).round() as u8;
    let dots: Vec<(f64, f64, RGBColor, i32)> = points
        .iter()
        .map(|&(a, b, r)| {
            (
                a,
                b,
                RGBColor(mix(SUCCESS.0, FAILURE.0, r), mix(SUCCESS.1, FAILURE.1, r), mix(SUCCESS.2, FAILURE.2, r)),
                4,
            )
        })
        .collect();
    dots_over(title, dx, dy, &dots)
}

/// Dots `(x, y, colour, radius)` over two dimensions `(name, low, high)`.
fn dots_over(
    title: &str,
    dx: &(String, f64, f64),
    dy: &(String, f64, f64),
    dots: &[(f64, f64, RGBColor, i32)],
) -> Result<String, Failure> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (380, 400)).into_drawing_area();
        root.fill(&WHITE).map_err(failed)?;
        let mut c = ChartBuilder::on(&root)
            .caption(title, (FONT, 14))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(dx.1..dx.2, dy.1..dy.2)
            .map_err(failed)?;
        c.configure_mesh()
            .x_desc(dx.0.as_str())
            .y_desc(dy.0.as_str())
            .x_labels(5)
            .y_labels(5)
            .x_label_formatter(&|v| tick(*v, decimals(dx.2 - dx.1)))
            .y_label_formatter(&|v| tick(*v, decimals(dy.2 - dy.1)))
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 12))
            .light_line_style(WHITE)
            .draw()
            .map_err(failed)?;
        c.draw_series(dots.iter().map(|&(a, b, colour, r)| Circle::new((a, b), r, colour.mix(0.8).filled())))
            .map_err(failed)?;
        root.present().map_err(failed)?;
    }
    Ok(svg)
}

/// A reset-space axis tick with `decimals` decimals, with no `-0.00` for a tick that rounds to
/// zero.
fn tick(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') { "0".into() } else { s }
}

/// Decimals that tell an axis's five ticks apart: two, or more on a narrow range (SQUARE-NARROW's
/// nut `x` spans 5 mm), at most six.
fn decimals(span: f64) -> usize {
    let step = span.abs() / 5.0;
    if step.is_finite() && step > 0.0 { ((-step.log10()).ceil() as i64).clamp(2, 6) as usize } else { 2 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The texts of an SVG's `<text>` elements.
    fn texts(svg: &str) -> Vec<String> {
        svg.split("</text>").filter_map(|t| t.rsplit('>').next()).map(|t| t.trim().to_owned()).collect()
    }

    #[test]
    fn charts_and_scatters_are_svg_with_their_labels() {
        let series = vec![
            ("hg-dagger".to_owned(), vec![(1, 0.2, 0.1, 0.3), (2, 0.5, 0.4, 0.6)]),
            ("hg-dagger+mulligan".to_owned(), vec![(1, 0.3, 0.2, 0.4), (2, 0.7, 0.6, 0.8)]),
        ];
        let s = chart("Success", "success rate", 2, &series, false, 0.0).unwrap();
        let t = texts(&s);
        assert!(s.starts_with("<svg"), "{s}");
        for want in
            ["Success", "success rate", "round", "0%", "40%", "100%", "1", "2", "hg-dagger", "hg-dagger+mulligan"]
        {
            assert!(t.iter().any(|x| x == want), "{want} not in {t:?}");
        }
        assert!(s.matches("<circle").count() >= 4, "a marker per point");
        let f = texts(&chart("Failure", "failure rate", 2, &series, true, 0.01).unwrap());
        for want in ["0.01", "0.1", "1"] {
            assert!(f.iter().any(|x| x == want), "{want} not in {f:?}");
        }
        let d = ("x".to_owned(), -0.1, 0.1);
        let p = scatter("map", &d, &d, &[(0.0, 0.0, Some(true)), (0.05, -0.05, None)]).unwrap();
        assert_eq!(p.matches("<circle").count(), 2, "{p}");
        let ticks = texts(&p);
        assert!(ticks.iter().any(|x| x == "0") && ticks.iter().any(|x| x == "-0.05"), "{ticks:?}");
        assert!(!ticks.iter().any(|x| x.starts_with("-0") && x.parse::<f64>() == Ok(0.0)), "{ticks:?}");
        // A 5 mm range gets the decimals to tell its ticks apart.
        let narrow = ("nut_x".to_owned(), -0.115, -0.11);
        let n = texts(&scatter("map", &narrow, &d, &[(-0.112, 0.0, Some(true))]).unwrap());
        let xs: Vec<&String> = n.iter().filter(|t| t.starts_with("-0.11")).collect();
        assert!(xs.len() >= 3 && xs.iter().all(|t| t.len() == "-0.112".len()), "{n:?}");
        let distinct: std::collections::BTreeSet<&&String> = xs.iter().collect();
        assert_eq!(distinct.len(), xs.len(), "{xs:?}");
        // Every text names a font family resvg finds (a bare `sans-serif` renders as nothing).
        for svg in [&s, &p] {
            assert!(!svg.contains("font-family=\"sans-serif\""), "{svg}");
        }
        // The PNG copy has the title's ink: dark pixels in the caption band.
        let png = crate::card::render_at(&s, 1.0, &crate::card::fonts()).unwrap();
        let (w, data) = (png.width() as usize, png.data());
        let dark = (0..30 * w).filter(|i| data[4 * i] < 100 && data[4 * i + 3] > 0).count();
        assert!(dark > 20, "no text drawn in the title band ({dark} dark pixels)");
    }
}
