//! Operator reset cards: for one initial state, a to-scale top view of the table (grid and
//! rulers in cm, the robot's side marked) with each object's outline at its pose and its
//! position and angle written beside it, the episode's id and index, the reason it was chosen,
//! and what changed since the previous card (moved objects also drawn dashed where they were).
//! SVG is the source; PNG is rendered from it with resvg, and a round's cards go into one
//! multi-page PDF (pages rendered at [`PDF_DPI`]) to print.
//!
//! Page geometry: A4 landscape (297 × 210 mm). The table frame's `+x` (away from the robot)
//! points up the page and `+y` (the robot's left) points left, as an operator standing at the
//! robot sees the table. The scale is the first of 1:2, 1:4, 1:5, 1:8, 1:10, 1:20 at which the
//! table fits the drawing area, and is printed on the card.

use std::fmt::Write as _;

use mulligan_core::task::{Placement, Pose, TaskInfo};

/// Page width (mm).
pub const PAGE_W: f64 = 297.0;
/// Page height (mm).
pub const PAGE_H: f64 = 210.0;
/// The drawing area for the table: left, top, width, height (mm).
pub const AREA: (f64, f64, f64, f64) = (12.0, 30.0, 180.0, 170.0);
/// Scales tried, as 1:N.
pub const SCALES: [f64; 6] = [2.0, 4.0, 5.0, 8.0, 10.0, 20.0];
/// Resolution of the PDF's pages (dots per inch).
pub const PDF_DPI: f64 = 200.0;

/// Fill colours of the objects, in placement order (repeating).
pub const PALETTE: [&str; 6] = ["#e4572e", "#2e86ab", "#76b041", "#f3a712", "#8e6c8a", "#17bebb"];

/// One card to draw.
pub struct Card<'a> {
    /// The task (name, stages, table, space).
    pub info: &'a TaskInfo,
    /// The initial state.
    pub state: &'a [f64],
    /// Where the objects go for it.
    pub placement: &'a Placement,
    /// The episode's id, e.g. `r2-e03`.
    pub id: String,
    /// Its 1-based index in the plan, and the plan's size.
    pub index: (usize, usize),
    /// Why the planner chose it, if known (e.g. `promoted failure`).
    pub reason: Option<String>,
    /// The previous card's placement and id, to say what is new.
    pub previous: Option<(&'a Placement, String)>,
}

/// The scale denominator N (1:N) at which `info`'s table fits the drawing area.
pub fn scale(info: &TaskInfo) -> f64 {
    let (_, _, w, h) = AREA;
    // x runs up the page, y across it.
    SCALES
        .iter()
        .copied()
        .find(|n| info.table.depth * 1000.0 / n <= w && info.table.width * 1000.0 / n <= h)
        .unwrap_or(SCALES[SCALES.len() - 1])
}

/// The page position (mm) of the table's centre.
pub fn table_centre() -> (f64, f64) {
    let (l, t, w, h) = AREA;
    (l + w / 2.0, t + h / 2.0)
}

/// Page position (mm) of the table-frame point `(x, y)` (m) at scale 1:`n`.
pub fn to_page(x: f64, y: f64, n: f64) -> (f64, f64) {
    let (cx, cy) = table_centre();
    (cx - y * 1000.0 / n, cy - x * 1000.0 / n)
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// An angle in degrees in [0, 360).
fn degrees(rad: f64) -> f64 {
    rad.to_degrees().rem_euclid(360.0)
}

/// The signed smallest turn from `a` to `b`, in degrees in (−180, 180].
fn turn(a: f64, b: f64) -> f64 {
    let d = (degrees(b) - degrees(a)).rem_euclid(360.0);
    if d > 180.0 { d - 360.0 } else { d }
}

/// How `state`'s value of dimension `i` is written: metres as cm, radians as degrees.
fn value_text(info: &TaskInfo, i: usize, v: f64) -> String {
    let d = &info.space.dimensions()[i];
    match d.unit.as_str() {
        "m" => format!("{} = {:.1} cm", d.name, v * 100.0),
        "rad" => format!("{} = {:.1}°", d.name, v.to_degrees()),
        u => format!("{} = {v:.4} {u}", d.name),
    }
}

fn polygon(points: &[(f64, f64)]) -> String {
    points.iter().map(|(x, y)| format!("{x:.3},{y:.3}")).collect::<Vec<_>>().join(" ")
}

fn outline_on_page(pose: &Pose, outline: &[mulligan_core::task::Point], n: f64) -> Vec<(f64, f64)> {
    outline
        .iter()
        .map(|p| {
            let q = pose.apply(*p);
            to_page(q.x, q.y, n)
        })
        .collect()
}

/// What is new compared with the previous placement, one line per object.
pub fn changes(placement: &Placement, previous: &Placement) -> Vec<String> {
    placement
        .objects
        .iter()
        .map(|o| match previous.objects.iter().find(|p| p.name == o.name) {
            None => format!("{}: new", o.name),
            Some(p) => {
                let moved = (o.pose.x - p.pose.x).hypot(o.pose.y - p.pose.y) * 100.0;
                let turned = turn(p.pose.yaw, o.pose.yaw);
                let mut parts = Vec::new();
                if moved >= 0.05 {
                    parts.push(format!("moved {moved:.1} cm"));
                }
                if turned.abs() >= 0.05 {
                    parts.push(format!("turned {turned:+.1}°"));
                }
                if parts.is_empty() {
                    format!("{}: unchanged", o.name)
                } else {
                    format!("{}: {}", o.name, parts.join(", "))
                }
            }
        })
        .collect()
}

/// The card as an SVG document (mm units).
pub fn svg(card: &Card) -> String {
    let info = card.info;
    let n = scale(info);
    let mut s = String::new();
    let font = "font-family=\"DejaVu Sans, Arial, sans-serif\"";
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{PAGE_W}mm\" height=\"{PAGE_H}mm\" viewBox=\"0 0 {PAGE_W} {PAGE_H}\">"
    );
    let _ = writeln!(s, "<rect x=\"0\" y=\"0\" width=\"{PAGE_W}\" height=\"{PAGE_H}\" fill=\"#ffffff\"/>");
    // Header.
    let _ = writeln!(
        s,
        "<text x=\"12\" y=\"13\" font-size=\"6\" font-weight=\"bold\" {font}>{} · episode {} of {} · {}</text>",
        esc(&info.name),
        card.index.0,
        card.index.1,
        esc(&card.id)
    );
    let values: Vec<String> = card.state.iter().enumerate().map(|(i, v)| value_text(info, i, *v)).collect();
    let reason = card.reason.as_deref().map(|r| format!("{r} · ")).unwrap_or_default();
    let _ = writeln!(
        s,
        "<text x=\"12\" y=\"20\" font-size=\"3.2\" {font}>{}{}</text>",
        esc(&reason),
        esc(&values.join(", "))
    );
    let _ = writeln!(
        s,
        "<text x=\"12\" y=\"25.5\" font-size=\"3\" fill=\"#555555\" {font}>top view, scale 1:{n} (1 cm on the table = {:.1} mm here) · task {} {}</text>",
        10.0 / n,
        esc(&info.id),
        esc(&info.version)
    );

    // The table, its grid (every 5 cm) and rulers (every 10 cm, labelled in cm).
    let (hx, hy) = (info.table.width / 2.0, info.table.depth / 2.0);
    let (left, top) = to_page(hx, hy, n);
    let (right, bottom) = to_page(-hx, -hy, n);
    let _ = writeln!(
        s,
        "<rect x=\"{left:.3}\" y=\"{top:.3}\" width=\"{:.3}\" height=\"{:.3}\" fill=\"#f4f1ea\" stroke=\"#333333\" stroke-width=\"0.4\"/>",
        right - left,
        bottom - top
    );
    let steps = |half: f64| {
        let k = (half * 20.0 + 1e-9).floor() as i64;
        (-k..=k).map(|i| i as f64 * 0.05)
    };
    for x in steps(hx) {
        let (_, py) = to_page(x, 0.0, n);
        let major = ((x * 100.0).round() as i64) % 10 == 0;
        let (w, c) = if major { (0.25, "#b9b2a3") } else { (0.12, "#d8d2c4") };
        let _ = writeln!(
            s,
            "<line x1=\"{left:.3}\" y1=\"{py:.3}\" x2=\"{right:.3}\" y2=\"{py:.3}\" stroke=\"{c}\" stroke-width=\"{w}\"/>"
        );
        if major {
            let _ = writeln!(
                s,
                "<text x=\"{:.3}\" y=\"{:.3}\" font-size=\"2.4\" text-anchor=\"end\" {font}>{:.0}</text>",
                left - 1.2,
                py + 0.8,
                x * 100.0
            );
        }
    }
    for y in steps(hy) {
        let (px, _) = to_page(0.0, y, n);
        let major = ((y * 100.0).round() as i64) % 10 == 0;
        let (w, c) = if major { (0.25, "#b9b2a3") } else { (0.12, "#d8d2c4") };
        let _ = writeln!(
            s,
            "<line x1=\"{px:.3}\" y1=\"{top:.3}\" x2=\"{px:.3}\" y2=\"{bottom:.3}\" stroke=\"{c}\" stroke-width=\"{w}\"/>"
        );
        if major {
            let _ = writeln!(
                s,
                "<text x=\"{px:.3}\" y=\"{:.3}\" font-size=\"2.4\" text-anchor=\"middle\" {font}>{:.0}</text>",
                bottom + 3.2,
                y * 100.0
            );
        }
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.3}\" y=\"{:.3}\" font-size=\"2.6\" {font} transform=\"rotate(-90 {:.3} {:.3})\" text-anchor=\"middle\">x (cm), away from the robot</text>",
        left - 7.0,
        (top + bottom) / 2.0,
        left - 7.0,
        (top + bottom) / 2.0
    );
    let _ = writeln!(
        s,
        "<text x=\"{:.3}\" y=\"{:.3}\" font-size=\"2.6\" text-anchor=\"middle\" {font}>y (cm), to the robot's left · ▼ robot base this side ▼</text>",
        (left + right) / 2.0,
        bottom + 7.5
    );

    // Where moved objects were, dashed.
    if let Some((prev, _)) = &card.previous {
        for o in &prev.objects {
            let same = card.placement.objects.iter().find(|c| c.name == o.name);
            if same.is_some_and(|c| c.pose == o.pose) {
                continue;
            }
            let pts = outline_on_page(&o.pose, &o.outlines[0], n);
            let _ = writeln!(
                s,
                "<polygon points=\"{}\" fill=\"none\" stroke=\"#777777\" stroke-width=\"0.3\" stroke-dasharray=\"1.2 0.8\"/>",
                polygon(&pts)
            );
        }
    }

    // The objects: outline filled, inner outlines (holes) white, the pose marked with an arrow
    // along the object's +x, and its position and angle beside it.
    for (i, o) in card.placement.objects.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        for (j, outline) in o.outlines.iter().enumerate() {
            let pts = outline_on_page(&o.pose, outline, n);
            let (fill, width) = if j == 0 { (colour, 0.3) } else { ("#ffffff", 0.2) };
            let _ = writeln!(
                s,
                "<polygon points=\"{}\" fill=\"{fill}\" stroke=\"#222222\" stroke-width=\"{width}\" stroke-linejoin=\"round\"/>",
                polygon(&pts)
            );
        }
        let (ox, oy) = to_page(o.pose.x, o.pose.y, n);
        let reach = o.outlines[0].iter().map(|p| p.x.hypot(p.y)).fold(0.0, f64::max);
        let arrow = (reach * 1000.0 / n).max(3.0) * 0.75;
        // +x of the object is the page direction of (cos yaw, sin yaw) in the table frame.
        let (ax, ay) = to_page(
            o.pose.x + o.pose.yaw.cos() * arrow * n / 1000.0,
            o.pose.y + o.pose.yaw.sin() * arrow * n / 1000.0,
            n,
        );
        let _ = writeln!(
            s,
            "<line x1=\"{ox:.3}\" y1=\"{oy:.3}\" x2=\"{ax:.3}\" y2=\"{ay:.3}\" stroke=\"#111111\" stroke-width=\"0.35\"/>"
        );
        let _ = writeln!(s, "<circle cx=\"{ax:.3}\" cy=\"{ay:.3}\" r=\"0.6\" fill=\"#111111\"/>");
        let _ = writeln!(
            s,
            "<circle cx=\"{ox:.3}\" cy=\"{oy:.3}\" r=\"0.7\" fill=\"#111111\" stroke=\"#ffffff\" stroke-width=\"0.2\"/>"
        );
        // The label sits right of the object's outline, level with its pose.
        let right_edge = outline_on_page(&o.pose, &o.outlines[0], n).iter().map(|p| p.0).fold(ox, f64::max);
        let lx = right_edge + 1.5;
        let _ = writeln!(
            s,
            "<text x=\"{lx:.3}\" y=\"{:.3}\" font-size=\"2.6\" font-weight=\"bold\" {font}>{}</text>",
            oy - 0.6,
            esc(&o.name)
        );
        let _ = writeln!(
            s,
            "<text x=\"{lx:.3}\" y=\"{:.3}\" font-size=\"2.3\" {font}>x {:.1}, y {:.1} cm, {:.0}°</text>",
            oy + 2.4,
            o.pose.x * 100.0,
            o.pose.y * 100.0,
            degrees(o.pose.yaw)
        );
    }

    // The side panel: the objects' exact poses, the stages, what is new.
    let px = AREA.0 + AREA.2 + 8.0;
    let mut y = 36.0;
    line(&mut s, px, &mut y, "Place", 3.6, true);
    for (i, o) in card.placement.objects.iter().enumerate() {
        let _ = writeln!(
            s,
            "<rect x=\"{}\" y=\"{:.2}\" width=\"3\" height=\"3\" fill=\"{}\" stroke=\"#222222\" stroke-width=\"0.2\"/>",
            px - 4.5,
            y - 2.6,
            PALETTE[i % PALETTE.len()]
        );
        let text = format!(
            "{} ({}): x {:.1} cm, y {:.1} cm, {:.1}°",
            o.name,
            o.kind,
            o.pose.x * 100.0,
            o.pose.y * 100.0,
            degrees(o.pose.yaw)
        );
        line(&mut s, px, &mut y, &text, 2.6, false);
    }
    y += 2.0;
    line(&mut s, px, &mut y, "Stages", 3.6, true);
    for (i, st) in info.stages.iter().enumerate() {
        line(&mut s, px, &mut y, &format!("{i}. {}", st.name), 2.6, false);
    }
    y += 2.0;
    match &card.previous {
        None => line(&mut s, px, &mut y, "First card of the plan", 3.6, true),
        Some((prev, id)) => {
            line(&mut s, px, &mut y, &format!("New since {id}"), 3.6, true);
            for c in changes(card.placement, prev) {
                line(&mut s, px, &mut y, &c, 2.6, false);
            }
        }
    }
    y += 2.0;
    line(&mut s, px, &mut y, "Angles: counter-clockwise from +x (up the page);", 2.3, false);
    line(&mut s, px, &mut y, "the arrow points along each object's own +x.", 2.3, false);
    s.push_str("</svg>\n");
    s
}

/// One line of the side panel at (`x`, `y`); moves `y` down.
fn line(s: &mut String, x: f64, y: &mut f64, text: &str, size: f64, bold: bool) {
    let weight = if bold { " font-weight=\"bold\"" } else { "" };
    let _ = writeln!(
        s,
        "<text x=\"{x}\" y=\"{:.2}\" font-size=\"{size}\"{weight} font-family=\"DejaVu Sans, Arial, sans-serif\">{}</text>",
        *y,
        esc(text)
    );
    *y += size * 1.45;
}

/// Renders an SVG card to pixels at `dpi`.
pub fn render(
    svg: &str,
    dpi: f64,
    fonts: &std::sync::Arc<resvg::usvg::fontdb::Database>,
) -> Result<resvg::tiny_skia::Pixmap, String> {
    rasterize(svg, dpi, 1.0, fonts)
}

/// Renders an SVG in pixel units (a report's plot) scaled by `zoom`.
pub fn render_at(
    svg: &str,
    zoom: f32,
    fonts: &std::sync::Arc<resvg::usvg::fontdb::Database>,
) -> Result<resvg::tiny_skia::Pixmap, String> {
    rasterize(svg, 96.0, zoom, fonts)
}

fn rasterize(
    svg: &str,
    dpi: f64,
    zoom: f32,
    fonts: &std::sync::Arc<resvg::usvg::fontdb::Database>,
) -> Result<resvg::tiny_skia::Pixmap, String> {
    let options = resvg::usvg::Options { dpi: dpi as f32, fontdb: fonts.clone(), ..Default::default() };
    let tree = resvg::usvg::Tree::from_str(svg, &options).map_err(|e| format!("parsing the SVG: {e}"))?;
    // usvg has already turned physical units (the cards' millimetres) into pixels at `dpi`.
    let size = tree.size().to_int_size().scale_by(zoom).ok_or_else(|| "the image is empty".to_string())?;
    let (w, h) = (size.width(), size.height());
    let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h).ok_or_else(|| format!("cannot allocate a {w}x{h} image"))?;
    resvg::render(&tree, resvg::tiny_skia::Transform::from_scale(zoom, zoom), &mut pixmap.as_mut());
    Ok(pixmap)
}

/// The system's fonts, for the cards' text (a card without fonts still draws every object).
pub fn fonts() -> std::sync::Arc<resvg::usvg::fontdb::Database> {
    let mut db = resvg::usvg::fontdb::Database::new();
    db.load_system_fonts();
    std::sync::Arc::new(db)
}

/// A multi-page PDF, one A4-landscape page per image (each `PAGE_W` × `PAGE_H` mm), the
/// images Flate-compressed RGB.
pub fn pdf(pages: &[resvg::tiny_skia::Pixmap]) -> Vec<u8> {
    use pdf_writer::{Filter, Finish, Name, Pdf, Rect, Ref};
    let mut pdf = Pdf::new();
    let catalog = Ref::new(1);
    let tree = Ref::new(2);
    let mut next = 3;
    let mut alloc = || {
        let r = Ref::new(next);
        next += 1;
        r
    };
    let ids: Vec<(Ref, Ref, Ref)> = pages.iter().map(|_| (alloc(), alloc(), alloc())).collect();
    pdf.catalog(catalog).pages(tree);
    pdf.pages(tree).kids(ids.iter().map(|(page, _, _)| *page)).count(pages.len() as i32);
    let (w, h) = ((PAGE_W / 25.4 * 72.0) as f32, (PAGE_H / 25.4 * 72.0) as f32);
    for (pixmap, (page_id, image_id, content_id)) in pages.iter().zip(&ids) {
        let name = Name(b"Im0");
        let mut page = pdf.page(*page_id);
        page.media_box(Rect::new(0.0, 0.0, w, h));
        page.parent(tree);
        page.contents(*content_id);
        page.resources().x_objects().pair(name, *image_id);
        page.finish();
        // The cards are opaque (a white background), so the premultiplied RGBA is plain RGB.
        let rgb: Vec<u8> = pixmap.data().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        let data = miniz_oxide::deflate::compress_to_vec_zlib(&rgb, 6);
        let mut image = pdf.image_xobject(*image_id, &data);
        image.filter(Filter::FlateDecode);
        image.width(pixmap.width() as i32);
        image.height(pixmap.height() as i32);
        image.color_space().device_rgb();
        image.bits_per_component(8);
        image.finish();
        let mut content = pdf_writer::Content::new();
        content.save_state();
        content.transform([w, 0.0, 0.0, h, 0.0, 0.0]);
        content.x_object(name);
        content.restore_state();
        pdf.stream(*content_id, &content.finish());
    }
    pdf.finish()
}
