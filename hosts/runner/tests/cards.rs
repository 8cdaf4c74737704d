//! `mulligan tasks` and `mulligan card` end to end against the installed task plugins
//! (`cargo xtask build-components`; `cargo xtask test` names the folder in `MULLIGAN_PLUGINS`):
//! objects are drawn where the placement says (pixel checks on the PNG, positions computed here
//! from the card's stated geometry, not with the renderer's code), a plan gives one card per
//! episode plus a PDF with one page each, and bad requests exit 2 naming the field.

use std::path::PathBuf;
use std::process::{Command, Output};

use resvg::tiny_skia::Pixmap;

fn plugins() -> PathBuf {
    let dir = std::env::var_os("MULLIGAN_PLUGINS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/plugins"));
    assert!(
        dir.join("square-broad/plugin.toml").exists(),
        "no plugins in {}: run `cargo xtask build-components`",
        dir.display()
    );
    dir
}

fn mulligan(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mulligan"))
        .args(args)
        .env("MULLIGAN_PLUGINS", plugins())
        .env("XDG_CACHE_HOME", std::env::temp_dir().join("mulligan-card-test-cache"))
        .output()
        .expect("mulligan starts")
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The card's stated geometry: A4 landscape, the table's centre at (102, 115) mm on the page,
/// +x up the page, +y to the left, SQUARE's 0.8 m table at 1:5. Returns the pixel at `dpi`.
fn pixel(png: &Pixmap, dpi: f64, x: f64, y: f64) -> [u8; 3] {
    let (mm_x, mm_y) = (102.0 - y * 1000.0 / 5.0, 115.0 - x * 1000.0 / 5.0);
    let (px, py) = ((mm_x * dpi / 25.4) as u32, (mm_y * dpi / 25.4) as u32);
    let c = png.pixel(px, py).expect("inside the page").demultiply();
    [c.red(), c.green(), c.blue()]
}

fn close(a: [u8; 3], hex: &str) -> bool {
    let v = u32::from_str_radix(hex.trim_start_matches('#'), 16).unwrap();
    let b = [(v >> 16) as u8, (v >> 8) as u8, v as u8];
    a.iter().zip(b).all(|(p, q)| p.abs_diff(q) <= 3)
}

/// The table's colour, or a grid line's over it (all light and greyish: no object colour).
fn is_table(p: [u8; 3]) -> bool {
    p.iter().all(|&c| c >= 180) && p.iter().max().unwrap() - p.iter().min().unwrap() <= 24
}

/// A point given in an object's frame, in the table frame.
fn at(pose: (f64, f64, f64), local: (f64, f64)) -> (f64, f64) {
    let (x, y, yaw) = pose;
    (x + yaw.cos() * local.0 - yaw.sin() * local.1, y + yaw.sin() * local.0 + yaw.cos() * local.1)
}

#[test]
fn objects_are_drawn_where_the_placement_says() {
    let tmp = tempfile::tempdir().unwrap();
    let png_path = tmp.path().join("card.png");
    let dpi: f64 = 150.0;
    let (nut, peg) = ((0.05, -0.1, 1.2), (0.2, 0.1, 0.0));
    let state = format!("{},{},{},{},{}", nut.0, nut.1, nut.2, peg.0, peg.1);
    ok(&mulligan(&["card", "--task", "square-broad", "--state", &state, "--out", png_path.to_str().unwrap()]));
    let png = Pixmap::decode_png(&std::fs::read(&png_path).unwrap()).unwrap();
    assert_eq!((png.width(), png.height()), ((297.0 * dpi / 25.4).round() as u32, (210.0 * dpi / 25.4).round() as u32));
    let (nut_colour, peg_colour) = ("#e4572e", "#2e86ab");
    // The nut's wall (22.75–43.75 mm from its centre) on both sides, and its handle.
    for local in [(-0.033, 0.0), (0.0, 0.033), (0.0, -0.033), (0.065, 0.0)] {
        let (x, y) = at(nut, local);
        assert!(close(pixel(&png, dpi, x, y), nut_colour), "nut at {local:?}: {:?}", pixel(&png, dpi, x, y));
    }
    // Its hole is white; beyond its outline (and off the handle's side) is table, not nut.
    let (x, y) = at(nut, (0.0, 0.012));
    assert!(close(pixel(&png, dpi, x, y), "#ffffff"), "hole: {:?}", pixel(&png, dpi, x, y));
    for local in [(-0.052, 0.01), (0.0, 0.052), (0.065, 0.025)] {
        let (x, y) = at(nut, local);
        let p = pixel(&png, dpi, x, y);
        assert!(is_table(p), "outside the nut at {local:?}: {p:?}");
    }
    // The 32 mm peg: inside (off the pose marker) is peg blue, 2 cm away is table.
    assert!(close(pixel(&png, dpi, peg.0 - 0.009, peg.1 - 0.009), peg_colour));
    assert!(is_table(pixel(&png, dpi, peg.0 - 0.025, peg.1 - 0.025)));

    // The SVG says where and how the objects are, and the scale.
    let svg_path = tmp.path().join("card.svg");
    ok(&mulligan(&["card", "--task", "square-broad", "--state", &state, "--out", svg_path.to_str().unwrap()]));
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    for text in ["scale 1:5", "x 5.0, y -10.0 cm, 69°", "x 20.0, y 10.0 cm, 0°", "SQUARE-BROAD · episode 1 of 1"] {
        assert!(svg.contains(text), "{text:?} missing from the card");
    }
}

#[test]
fn a_plan_gives_a_card_per_episode_and_one_pdf() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = tmp.path().join("plan.json");
    std::fs::write(
        &plan,
        r#"[{"state":[0.0,0.1,0.5,0.2,0.0],"reason":"promoted-failure"},
            {"state":[0.0,0.1,1.5,0.2,0.0],"reason":"coverage-fill"},
            [0.1,-0.2,1.5,-0.05,0.15]]"#,
    )
    .unwrap();
    let out = tmp.path().join("cards");
    ok(&mulligan(&[
        "card",
        "--task",
        "square-broad",
        "--plan",
        plan.to_str().unwrap(),
        "--round",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--dpi",
        "60",
    ]));
    for i in 1..=3 {
        assert!(out.join(format!("card-r3-e0{i}.png")).exists() && out.join(format!("card-r3-e0{i}.svg")).exists());
    }
    let second = std::fs::read_to_string(out.join("card-r3-e02.svg")).unwrap();
    assert!(second.contains("promoted") || second.contains("coverage fill"), "the reason is on the card");
    assert!(
        second.contains("New since r3-e01")
            && second.contains("nut: turned +57.3°")
            && second.contains("peg: unchanged")
    );
    let third = std::fs::read_to_string(out.join("card-r3-e03.svg")).unwrap();
    assert!(third.contains("nut: moved 31.6 cm") && third.contains("peg: moved"), "what is new on card 3");
    let first = std::fs::read_to_string(out.join("card-r3-e01.svg")).unwrap();
    assert!(first.contains("First card of the plan") && first.contains("promoted failure"));
    let pdf = std::fs::read(out.join("cards-r3.pdf")).unwrap();
    assert!(pdf.starts_with(b"%PDF-"));
    let text = String::from_utf8_lossy(&pdf);
    let pages = text.matches("/Type /Page").count() - text.matches("/Type /Pages").count();
    assert_eq!(pages, 3, "one page per card");
}

#[test]
fn tasks_lists_every_plugin() {
    let text = ok(&mulligan(&["tasks"]));
    for id in ["square-narrow", "square-broad", "thread-nut", "insert-marker", "route-cable"] {
        assert!(text.contains(&format!("{id} 0.1.0")), "{id} missing:\n{text}");
    }
    assert!(text.contains("nut_yaw") && text.contains("(periodic)") && text.contains("partial credit, 0–2 clips"));
    let json: serde_json::Value = serde_json::from_str(&ok(&mulligan(&["tasks", "--json"]))).unwrap();
    assert_eq!(json.as_array().map(Vec::len), Some(5));
}

#[test]
fn bad_requests_exit_2_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("c.svg");
    let out = out.to_str().unwrap();
    let plan = tmp.path().join("plan.json");
    std::fs::write(&plan, r#"[[0.0,0.1,0.5,0.2,0.0],{"state":[0.0,"x"]}]"#).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["card", "--task", "square-broad", "--state", "0.1,0.2", "--out", out], "has 2 values"),
        (vec!["card", "--task", "square-broad", "--state", "0.5,0,0,0,0", "--out", out], "state[0]"),
        (vec!["card", "--task", "square-broad", "--state", "0,zero,0,0,0", "--out", out], "state[1]"),
        (vec!["card", "--task", "nope", "--state", "0", "--out", out], "installed: insert-marker"),
        (vec!["card", "--task", "square-broad", "--plan", plan.to_str().unwrap(), "--out", out], "plan[1].state[1]"),
        (vec!["card", "--task", "square-broad", "--state", "0,0,0,0.2,0", "--out", "card.gif"], "out:"),
        (vec!["card", "--task", "square-broad", "--state", "0,0,0,0.2,0", "--out", out, "--dpi", "5"], "dpi:"),
    ];
    for (args, expected) in cases {
        let o = mulligan(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(expected) && err.lines().count() == 1, "{args:?}: {expected:?} not in {err:?}");
    }
}
