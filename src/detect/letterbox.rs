//! How a camera's image goes into the network's input, and how the network's coordinates come
//! back to image pixels: the image scaled (each axis by scaled / image, so the whole image fills
//! `scaled` exactly) into the input's top-left corner, the rest of the input black.

use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Letterbox {
    /// Image and network input sizes (width, height), pixels.
    pub image: (usize, usize),
    pub input: (usize, usize),
    /// The scaled image inside the input.
    pub scaled: (usize, usize),
}

/// Network inputs are multiples of this (MoveNet's stride 32).
pub const INPUT_MULTIPLE: usize = 32;

impl Letterbox {
    /// The image's long side scaled to `long_side` (a multiple of 32), the short side to its
    /// share of it, the input the next multiple of 32 around both.
    pub fn new(image: (usize, usize), long_side: usize) -> Result<Letterbox> {
        if long_side == 0 || long_side % INPUT_MULTIPLE != 0 {
            return Err(Error::Config(format!("--input-size must be a positive multiple of {INPUT_MULTIPLE}, got {long_side}")));
        }
        if image.0 == 0 || image.1 == 0 {
            return Err(Error::Config(format!("an image of {}x{} pixels", image.0, image.1)));
        }
        let long = image.0.max(image.1) as f64;
        let s = long_side as f64 / long;
        let scaled = (((image.0 as f64 * s).round() as usize).max(1), ((image.1 as f64 * s).round() as usize).max(1));
        let up = |n: usize| n.div_ceil(INPUT_MULTIPLE) * INPUT_MULTIPLE;
        Ok(Letterbox { image, input: (up(scaled.0), up(scaled.1)), scaled })
    }

    /// Input pixels per image pixel, per axis.
    pub fn scale(&self) -> (f64, f64) {
        (self.scaled.0 as f64 / self.image.0 as f64, self.scaled.1 as f64 / self.image.1 as f64)
    }

    /// A point in input pixel coordinates (continuous: pixel k spans [k, k + 1)) in image pixels.
    pub fn to_image(&self, x: f64, y: f64) -> (f64, f64) {
        let (sx, sy) = self.scale();
        (x / sx, y / sy)
    }

    /// The scaled image's RGB rows placed into a black input.
    pub fn pad(&self, scaled_rgb: &[u8]) -> Vec<u8> {
        let (w, h) = self.scaled;
        let mut out = vec![0u8; self.input.0 * self.input.1 * 3];
        for (row, src) in scaled_rgb.chunks_exact(w * 3).take(h).enumerate() {
            out[row * self.input.0 * 3..row * self.input.0 * 3 + w * 3].copy_from_slice(src);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_portrait_hd_frame_fills_the_input_and_maps_back() {
        let lb = Letterbox::new((1080, 1920), 448).unwrap();
        assert_eq!((lb.scaled, lb.input), ((252, 448), (256, 448)));
        // The image's corners and centre come back where they were.
        for (x, y) in [(0.0, 0.0), (1080.0, 1920.0), (540.0, 960.0)] {
            let (sx, sy) = lb.scale();
            let back = lb.to_image(x * sx, y * sy);
            assert!((back.0 - x).abs() < 1e-9 && (back.1 - y).abs() < 1e-9);
        }
        let lb = Letterbox::new((1088, 1920), 448).unwrap();
        assert_eq!(lb.scaled, (254, 448));
        assert!(Letterbox::new((1080, 1920), 450).is_err());
        let padded = lb.pad(&vec![7u8; 254 * 448 * 3]);
        assert_eq!(padded.len(), 256 * 448 * 3);
        assert_eq!((padded[0], padded[253 * 3], padded[254 * 3]), (7, 7, 0));
    }
}
