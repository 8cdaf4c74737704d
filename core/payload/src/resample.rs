//! A camera frame made into a policy's image input: the crop or resize rule of model contract 2
//! ([`Fit`]) applied to an [`Rgb8`] frame, and the result laid out channel-first (`[3, H, W]`,
//! what the model's `image.<camera>` input takes).
//!
//! [`Rgb8::resize`] is Pillow's `Image.resize(size, Image.BILINEAR)` (a triangle filter widened by
//! the scale when shrinking, so it antialiases like torchvision's `Resize(antialias=True)`), in
//! Pillow's own 8-bit fixed-point arithmetic: horizontal pass, then vertical, each rounded to 8
//! bits. The fixtures (`tests/fixtures/gen_resize.py`) check it byte for byte against Pillow.
//! [`Rgb8::center_crop`] takes the offsets torchvision's `CenterCrop` takes.

use crate::pixels::{PixelError, Rgb8};

/// How a frame becomes the size a model takes (`resize` in a camera of `mulligan.cameras`,
/// `fit` in a campaign's `[[train.cameras]]`; the same names through serde).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fit {
    /// The frame must already be the model's size.
    Exact,
    /// The central part of the model's size is cut out (Diffusion Policy's evaluation crop); the
    /// frame must be at least that large.
    CenterCrop,
    /// The whole frame is resized to the model's size (bilinear, antialiased; the aspect ratio
    /// is not kept).
    Resize,
}

impl Fit {
    /// The rule named `s` (`exact`, `center_crop`, `resize`).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "exact" => Some(Self::Exact),
            "center_crop" => Some(Self::CenterCrop),
            "resize" => Some(Self::Resize),
            _ => None,
        }
    }

    /// Its name in the metadata.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Exact => "exact",
            Self::CenterCrop => "center_crop",
            Self::Resize => "resize",
        }
    }
}

/// Bits of the fixed-point filter weights (Pillow's `PRECISION_BITS` for 8-bit images).
const PRECISION_BITS: u32 = 32 - 8 - 2;

/// Pillow's `precompute_coeffs` with the bilinear filter, then `normalize_coeffs_8bpc`: for each
/// output index its first input index, its number of taps and the fixed-point weights
/// (`ksize` per output, zero-padded).
fn coefficients(in_size: u32, out_size: u32) -> (Vec<(usize, usize)>, Vec<i32>, usize) {
    let scale = f64::from(in_size) / f64::from(out_size);
    let filterscale = scale.max(1.0);
    let support = filterscale; // the bilinear filter's support is 1
    let ksize = support.ceil() as usize * 2 + 1;
    let mut bounds = Vec::with_capacity(out_size as usize);
    let mut weights = vec![0i32; out_size as usize * ksize];
    let mut k = vec![0.0f64; ksize];
    for xx in 0..out_size as usize {
        let center = (xx as f64 + 0.5) * scale;
        let ss = 1.0 / filterscale;
        // Truncation toward zero, as C's (int) cast.
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64).min(i64::from(in_size)) as usize;
        let taps = xmax.saturating_sub(xmin).min(ksize);
        let mut ww = 0.0;
        for (x, kx) in k.iter_mut().enumerate().take(taps) {
            let t = ((x + xmin) as f64 - center + 0.5) * ss;
            let w = (1.0 - t.abs()).max(0.0);
            *kx = w;
            ww += w;
        }
        for (x, &kx) in k.iter().enumerate().take(taps) {
            let w = if ww != 0.0 { kx / ww } else { kx };
            let fixed = w * f64::from(1u32 << PRECISION_BITS);
            weights[xx * ksize + x] = if w < 0.0 { (-0.5 + fixed) as i32 } else { (0.5 + fixed) as i32 };
        }
        bounds.push((xmin, taps));
    }
    (bounds, weights, ksize)
}

fn clip8(acc: i64) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

impl Rgb8 {
    /// The central `width × height` of the frame, at torchvision `CenterCrop`'s offsets
    /// (`round((size − crop) / 2)`, halves to even). The frame must be at least that large.
    pub fn center_crop(&self, width: u32, height: u32) -> Result<Self, PixelError> {
        if width == 0 || height == 0 || width > self.width || height > self.height {
            return Err(PixelError {
                field: "width",
                problem: format!("cannot crop {width}×{height} out of a {}×{} frame", self.width, self.height),
            });
        }
        let offset = |size: u32, crop: u32| ((f64::from(size - crop)) / 2.0).round_ties_even() as usize;
        let (top, left) = (offset(self.height, height), offset(self.width, width));
        let row = self.width as usize * 3;
        let mut data = Vec::with_capacity(width as usize * height as usize * 3);
        for r in self.data.chunks_exact(row).skip(top).take(height as usize) {
            data.extend_from_slice(&r[left * 3..(left + width as usize) * 3]);
        }
        Ok(Self { width, height, data })
    }

    /// The frame resized to `width × height` as Pillow's bilinear `resize` does.
    pub fn resize(&self, width: u32, height: u32) -> Result<Self, PixelError> {
        if width == 0 || height == 0 || u64::from(width) * u64::from(height) > crate::pixels::MAX_PIXELS {
            return Err(PixelError { field: "width", problem: format!("cannot resize to {width}×{height}") });
        }
        let mut im = self.clone();
        if width != im.width {
            let (bounds, weights, ksize) = coefficients(im.width, width);
            let src_row = im.width as usize * 3;
            let mut data = Vec::with_capacity(width as usize * im.height as usize * 3);
            for row in im.data.chunks_exact(src_row) {
                for (xx, &(xmin, taps)) in bounds.iter().enumerate() {
                    let k = &weights[xx * ksize..xx * ksize + taps];
                    for c in 0..3 {
                        let mut acc: i64 = 1 << (PRECISION_BITS - 1);
                        for (x, &w) in k.iter().enumerate() {
                            acc += i64::from(row[(xmin + x) * 3 + c]) * i64::from(w);
                        }
                        data.push(clip8(acc));
                    }
                }
            }
            im = Self { width, height: im.height, data };
        }
        if height != im.height {
            let (bounds, weights, ksize) = coefficients(im.height, height);
            let row = im.width as usize * 3;
            let mut data = Vec::with_capacity(row * height as usize);
            for &(ymin, taps) in &bounds {
                let yy = data.len() / row;
                let k = &weights[yy * ksize..yy * ksize + taps];
                for i in 0..row {
                    let mut acc: i64 = 1 << (PRECISION_BITS - 1);
                    for (y, &w) in k.iter().enumerate() {
                        acc += i64::from(im.data[(ymin + y) * row + i]) * i64::from(w);
                    }
                    data.push(clip8(acc));
                }
            }
            im = Self { width: im.width, height, data };
        }
        Ok(im)
    }

    /// The frame made `width × height` by `fit`.
    pub fn fit(&self, fit: Fit, width: u32, height: u32) -> Result<Self, PixelError> {
        match fit {
            Fit::Exact if (self.width, self.height) == (width, height) => Ok(self.clone()),
            Fit::Exact => Err(PixelError {
                field: "width",
                problem: format!(
                    "the frame is {}×{}, the model takes {width}×{height} exactly (resize \"exact\")",
                    self.width, self.height
                ),
            }),
            Fit::CenterCrop => self.center_crop(width, height),
            Fit::Resize => self.resize(width, height),
        }
    }

    /// The pixels channel first: `[3, height, width]` (all red, then green, then blue).
    pub fn to_chw(&self) -> Vec<u8> {
        let n = self.width as usize * self.height as usize;
        let mut out = vec![0; n * 3];
        for (i, px) in self.data.chunks_exact(3).enumerate() {
            out[i] = px[0];
            out[n + i] = px[1];
            out[2 * n + i] = px[2];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(width: u32, height: u32) -> Rgb8 {
        let data = (0..width * height * 3).map(|i| (i * 7 % 251) as u8).collect();
        Rgb8 { width, height, data }
    }

    #[test]
    fn the_same_size_is_the_same_frame_and_chw_splits_the_channels() {
        let f = frame(5, 4);
        assert_eq!(f.resize(5, 4).unwrap(), f);
        assert_eq!(f.fit(Fit::Exact, 5, 4).unwrap(), f);
        assert_eq!(f.fit(Fit::Exact, 4, 4).unwrap_err().field, "width");
        let chw = Rgb8 { width: 2, height: 1, data: vec![1, 2, 3, 4, 5, 6] }.to_chw();
        assert_eq!(chw, [1, 4, 2, 5, 3, 6]);
    }

    #[test]
    fn center_crop_takes_torchvisions_offsets() {
        let f = frame(6, 5);
        // (6 − 3) / 2 = 1.5 → 2 (halves to even); (5 − 2) / 2 = 1.5 → 2.
        let c = f.center_crop(3, 2).unwrap();
        let row = 6 * 3;
        assert_eq!(&c.data[..9], &f.data[2 * row + 6..2 * row + 15]);
        // (5 − 4) / 2 = 0.5 → 0.
        assert_eq!(f.center_crop(6, 4).unwrap().data, f.data[..4 * row]);
        assert_eq!(f.center_crop(7, 2).unwrap_err().field, "width");
        assert_eq!(f.fit(Fit::CenterCrop, 0, 2).unwrap_err().field, "width");
    }

    #[test]
    fn names_round_trip() {
        for f in [Fit::Exact, Fit::CenterCrop, Fit::Resize] {
            assert_eq!(Fit::parse(f.as_str()), Some(f));
        }
        assert_eq!(Fit::parse("stretch"), None);
    }
}
