//! JPEG frames decoded by [`Rgb8::from_jpeg`] against Pillow's decoding of the same files
//! (`fixtures/gen_jpeg.py`, Pillow 12.0.0). JPEG decoders may round the inverse DCT and the
//! chroma upsampling differently, so values may differ by a few levels (the fixtures are smooth
//! gradients, as camera frames mostly are; at sharp colour edges the upsamplers differ more).
#![cfg(feature = "pixels")]

use mulligan_payload::cdr::CompressedImage;
use mulligan_payload::pixels::Rgb8;

#[test]
fn jpeg_frames_decode_as_pillow_decodes_them() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("jpeg.json")).unwrap()).unwrap();
    for name in ["colour.jpg", "grey.jpg"] {
        let w = &want[name];
        let bytes = std::fs::read(dir.join(name)).unwrap();
        let im = Rgb8::from_compressed(&CompressedImage { format: "jpeg".into(), data: bytes, ..Default::default() })
            .unwrap();
        assert_eq!(
            (u64::from(im.width), u64::from(im.height)),
            (w["width"].as_u64().unwrap(), w["height"].as_u64().unwrap())
        );
        let pillow: Vec<i32> = w["rgb"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap() as i32).collect();
        assert_eq!(im.data.len(), pillow.len(), "{name}");
        let diffs: Vec<i32> = im.data.iter().zip(&pillow).map(|(&a, &b)| (i32::from(a) - b).abs()).collect();
        let mut sorted = diffs.clone();
        sorted.sort_unstable();
        let p95 = sorted[sorted.len() * 95 / 100];
        let mean = diffs.iter().sum::<i32>() as f64 / diffs.len() as f64;
        eprintln!("{name}: p95 {p95}, worst {}, mean {mean}", sorted[sorted.len() - 1]);
        assert!(p95 <= 4 && mean < 1.5, "{name}: 95% of values within {p95} levels, mean {mean}");
    }
}
