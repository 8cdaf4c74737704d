//! [`Rgb8::resize`] against Pillow 12.0.0's bilinear `Image.resize` on the same frames
//! (`fixtures/gen_resize.py`): the same bytes, shrinking, enlarging and one axis only.
#![cfg(feature = "pixels")]

use mulligan_payload::pixels::Rgb8;

/// The frame a fixture case names (the rule `gen_resize.py` writes it by).
fn frame(kind: &str, w: u32, h: u32) -> Rgb8 {
    let data = if kind == "noise" {
        (0..u64::from(w * h * 3)).map(|i| ((i * 2_654_435_761) >> 7) as u8).collect()
    } else {
        let mut d = Vec::new();
        for y in 0..h {
            for x in 0..w {
                d.extend([
                    (x * 255 / (w - 1).max(1)) as u8,
                    (y * 255 / (h - 1).max(1)) as u8,
                    (((x + y) * 7) & 255) as u8,
                ]);
            }
        }
        d
    };
    Rgb8 { width: w, height: h, data }
}

fn base64(s: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let mut out = Vec::new();
    for quad in s.trim_end_matches('=').as_bytes().chunks(4) {
        let v: Vec<u32> = quad.iter().map(|&c| u32::from(value(c))).collect();
        let n = v.iter().enumerate().fold(0u32, |acc, (i, &x)| acc | x << (18 - 6 * i));
        out.extend(n.to_be_bytes()[1..].iter().take(v.len() - 1));
    }
    out
}

#[test]
fn bilinear_resize_gives_pillows_bytes() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/resize.json");
    let fixture: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cases = fixture["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 8);
    for c in cases {
        let n = |k: &str| c[k].as_u64().unwrap() as u32;
        let (w, h, ow, oh) = (n("width"), n("height"), n("out_width"), n("out_height"));
        let got = frame(c["input"].as_str().unwrap(), w, h).resize(ow, oh).unwrap();
        let want = base64(c["rgb"].as_str().unwrap());
        assert_eq!((got.width, got.height), (ow, oh));
        assert_eq!(want.len(), got.data.len(), "{w}×{h} → {ow}×{oh}");
        let differing = got.data.iter().zip(&want).filter(|(a, b)| a != b).count();
        assert_eq!(differing, 0, "{w}×{h} → {ow}×{oh}: {differing} of {} bytes differ from Pillow", want.len());
    }
}
