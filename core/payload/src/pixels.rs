//! Camera frames as 8-bit RGB pixels ([`Rgb8`]): a raw `sensor_msgs/Image` (`rgb8`, `bgr8`,
//! `rgba8`, `bgra8`, `mono8`) converted, a `CompressedImage` (PNG or JPEG) decoded. Every size
//! is checked before anything is allocated: a frame larger than [`MAX_PIXELS`] or whose bytes do
//! not match its size is an error naming what is wrong, never a panic.

use crate::cdr::{CompressedImage, Image};

/// The most pixels a frame may have (16 megapixels: far past any robot camera).
pub const MAX_PIXELS: u64 = 1 << 24;

/// An 8-bit RGB picture: rows top to bottom, `width * 3` bytes a row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rgb8 {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub data: Vec<u8>,
}

/// Why a frame has no pixels.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct PixelError {
    /// The message field at fault (`encoding`, `data`, `format`, …).
    pub field: &'static str,
    /// What is wrong.
    pub problem: String,
}

fn bad(field: &'static str, problem: impl Into<String>) -> PixelError {
    PixelError { field, problem: problem.into() }
}

fn check_size(width: u64, height: u64) -> Result<(), PixelError> {
    if width == 0 || height == 0 || width * height > MAX_PIXELS {
        return Err(bad("width", format!("{width}×{height} is not a camera frame (1 to {MAX_PIXELS} pixels)")));
    }
    Ok(())
}

impl Rgb8 {
    /// The pixels of a recorded camera message: a CDR `CompressedImage` if `compressed`, else a
    /// raw `Image`.
    pub fn from_cdr(compressed: bool, data: &[u8]) -> Result<Self, PixelError> {
        let cdr = |e: crate::cdr::CdrError| PixelError { field: e.field, problem: e.problem };
        if compressed {
            Self::from_compressed(&CompressedImage::decode(data).map_err(cdr)?)
        } else {
            Self::from_image(&Image::decode(data).map_err(cdr)?)
        }
    }

    /// The pixels of a raw frame.
    pub fn from_image(im: &Image) -> Result<Self, PixelError> {
        let (w, h) = (u64::from(im.width), u64::from(im.height));
        check_size(w, h)?;
        // Channels, and where red, green and blue sit in a pixel.
        let (channels, order): (u64, [usize; 3]) = match im.encoding.as_str() {
            "rgb8" => (3, [0, 1, 2]),
            "bgr8" => (3, [2, 1, 0]),
            "rgba8" => (4, [0, 1, 2]),
            "bgra8" => (4, [2, 1, 0]),
            "mono8" => (1, [0, 0, 0]),
            other => {
                return Err(bad(
                    "encoding",
                    format!("{other:?} is not an 8-bit encoding read here (rgb8, bgr8, rgba8, bgra8, mono8)"),
                ));
            }
        };
        let row = w * channels;
        if u64::from(im.step) < row || u64::from(im.step) * h != im.data.len() as u64 {
            return Err(bad(
                "data",
                format!(
                    "{} bytes with step {} for {w}×{h} {} (rows of at least {row} bytes)",
                    im.data.len(),
                    im.step,
                    im.encoding
                ),
            ));
        }
        let mut data = Vec::with_capacity((w * h * 3) as usize);
        for r in im.data.chunks_exact(im.step as usize) {
            for px in r[..row as usize].chunks_exact(channels as usize) {
                data.extend(order.iter().map(|&c| px[c]));
            }
        }
        Ok(Self { width: im.width, height: im.height, data })
    }

    /// The pixels of a compressed frame (`format` names PNG or JPEG, as ROS 2 image transport
    /// writes it: `png`, `jpeg`, `rgb8; jpeg compressed bgr8`, …).
    pub fn from_compressed(im: &CompressedImage) -> Result<Self, PixelError> {
        let format = im.format.to_ascii_lowercase();
        if format.contains("png") {
            Self::from_png(&im.data)
        } else if format.contains("jpeg") || format.contains("jpg") {
            Self::from_jpeg(&im.data)
        } else {
            Err(bad("format", format!("{:?} is neither PNG nor JPEG", im.format)))
        }
    }

    /// The pixels of a PNG file (8-bit; grey, grey + alpha, RGB, RGBA or palette).
    pub fn from_png(bytes: &[u8]) -> Result<Self, PixelError> {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().map_err(|e| bad("data", format!("PNG: {e}")))?;
        let (w, h) = (reader.info().width, reader.info().height);
        check_size(u64::from(w), u64::from(h))?;
        let mut buf = vec![0; reader.output_buffer_size()];
        let frame = reader.next_frame(&mut buf).map_err(|e| bad("data", format!("PNG: {e}")))?;
        let channels = match frame.color_type {
            png::ColorType::Grayscale => 1,
            png::ColorType::GrayscaleAlpha => 2,
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            png::ColorType::Indexed => return Err(bad("data", "PNG: a palette left unexpanded")),
        };
        let mut data = Vec::with_capacity(w as usize * h as usize * 3);
        for r in buf[..frame.buffer_size()].chunks_exact(frame.line_size) {
            for px in r[..w as usize * channels].chunks_exact(channels) {
                match channels {
                    1 | 2 => data.extend([px[0]; 3]),
                    _ => data.extend_from_slice(&px[..3]),
                }
            }
        }
        Ok(Self { width: w, height: h, data })
    }

    /// The pixels of a baseline or progressive JPEG file (colour or grey).
    pub fn from_jpeg(bytes: &[u8]) -> Result<Self, PixelError> {
        let options = zune_core::options::DecoderOptions::default()
            .set_max_width(1 << 14)
            .set_max_height(1 << 14)
            .jpeg_set_out_colorspace(zune_core::colorspace::ColorSpace::RGB);
        let mut decoder = zune_jpeg::JpegDecoder::new_with_options(bytes, options);
        decoder.decode_headers().map_err(|e| bad("data", format!("JPEG: {e:?}")))?;
        let info = decoder.info().ok_or_else(|| bad("data", "JPEG: no frame header"))?;
        let (w, h) = (u32::from(info.width), u32::from(info.height));
        check_size(u64::from(w), u64::from(h))?;
        let pixels = decoder.decode().map_err(|e| bad("data", format!("JPEG: {e:?}")))?;
        let n = w as usize * h as usize;
        let data = if pixels.len() == n * 3 {
            pixels
        } else if pixels.len() == n {
            pixels.iter().flat_map(|&v| [v; 3]).collect()
        } else {
            return Err(bad("data", format!("JPEG: {} bytes decoded for {w}×{h}", pixels.len())));
        };
        Ok(Self { width: w, height: h, data })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image { encoding: encoding.into(), width, height, step, data, ..Image::default() }
    }

    #[test]
    fn raw_encodings_give_rgb_rows_and_padding_is_dropped() {
        // 2×1 pixels, rows padded to 8 bytes.
        let bgr = raw("bgr8", 2, 1, 8, vec![1, 2, 3, 4, 5, 6, 9, 9]);
        assert_eq!(Rgb8::from_image(&bgr).unwrap().data, [3, 2, 1, 6, 5, 4]);
        let rgba = raw("rgba8", 1, 2, 4, vec![1, 2, 3, 255, 4, 5, 6, 255]);
        assert_eq!(Rgb8::from_image(&rgba).unwrap(), Rgb8 { width: 1, height: 2, data: vec![1, 2, 3, 4, 5, 6] });
        let mono = raw("mono8", 2, 1, 2, vec![7, 8]);
        assert_eq!(Rgb8::from_image(&mono).unwrap().data, [7, 7, 7, 8, 8, 8]);
    }

    #[test]
    fn bad_frames_are_errors_naming_the_field() {
        assert_eq!(Rgb8::from_image(&raw("rgb16", 1, 1, 6, vec![0; 6])).unwrap_err().field, "encoding");
        assert_eq!(Rgb8::from_image(&raw("rgb8", 2, 1, 6, vec![0; 5])).unwrap_err().field, "data");
        assert_eq!(Rgb8::from_image(&raw("rgb8", 2, 1, 5, vec![0; 5])).unwrap_err().field, "data");
        assert_eq!(Rgb8::from_image(&raw("rgb8", 0, 1, 0, vec![])).unwrap_err().field, "width");
        assert_eq!(Rgb8::from_image(&raw("rgb8", 1 << 13, 1 << 13, 3 << 13, vec![])).unwrap_err().field, "width");
        let c = |format: &str, data: &[u8]| CompressedImage {
            format: format.into(),
            data: data.to_vec(),
            ..Default::default()
        };
        assert_eq!(Rgb8::from_compressed(&c("tiff", b"II*")).unwrap_err().field, "format");
        let e = Rgb8::from_compressed(&c("jpeg", b"\xff\xd8\xff not a jpeg")).unwrap_err();
        assert!(e.field == "data" && e.problem.starts_with("JPEG"), "{e}");
        assert!(Rgb8::from_compressed(&c("png", b"\x89PNG\r\n\x1a\n")).unwrap_err().problem.starts_with("PNG"));
    }

    #[test]
    fn png_decodes_to_the_pixels_written() {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 2, 2);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&(0..12).collect::<Vec<u8>>()).unwrap();
        }
        let im = Rgb8::from_compressed(&CompressedImage { format: "png".into(), data: bytes, ..Default::default() });
        assert_eq!(im.unwrap(), Rgb8 { width: 2, height: 2, data: (0..12).collect() });
    }
}
