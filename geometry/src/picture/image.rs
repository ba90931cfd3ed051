//! The one picture type of the project: an RGB image with lines, text in the bitmap font, and
//! PNG encoding through the `png` crate (the `image` crate would cost a minute of build for
//! what these few functions do). Renders, heatmaps and loss plots all draw into it.
use crate::error::{GeometryError, Result};

/// An RGB picture.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGB pixels row by row from the top, `width * height` of them.
    pub pixels: Vec<[u8; 3]>,
}

impl Image {
    /// A `width` x `height` image filled with one colour.
    pub fn new(width: u32, height: u32, fill: [u8; 3]) -> Self {
        Self {
            width,
            height,
            pixels: vec![fill; (width * height) as usize],
        }
    }

    /// The pixel at column `x`, row `y` (panics outside the image).
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        self.pixels[(y * self.width + x) as usize]
    }

    /// Sets the pixel at column `x`, row `y`; nothing outside the image.
    pub fn set(&mut self, x: u32, y: u32, c: [u8; 3]) {
        if x < self.width && y < self.height {
            self.pixels[(y * self.width + x) as usize] = c;
        }
    }

    /// Sets a pixel given in signed coordinates (a line may run off the picture).
    pub fn set_signed(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64 {
            self.set(x as u32, y as u32, c);
        }
    }

    /// A line two pixels thick from (x0, y0) to (x1, y1), in pixel coordinates.
    pub fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            let (x, y) = (x.round() as i64, y.round() as i64);
            self.set_signed(x, y, c);
            self.set_signed(x, y + 1, c);
        }
    }

    /// Copies `other` with its top-left corner at (x0, y0).
    pub fn blit(&mut self, other: &Image, x0: u32, y0: u32) {
        for y in 0..other.height {
            for x in 0..other.width {
                self.set(x0 + x, y0 + y, other.get(x, y));
            }
        }
    }

    /// Encodes as an 8-bit RGB PNG (the caller writes it: atomically, with `imface-data`'s
    /// `io::atomic`, since this crate does no I/O).
    pub fn png_bytes(&self) -> Result<Vec<u8>> {
        let pixels: Vec<u8> = self.pixels.iter().flatten().copied().collect();
        let mut out = Vec::new();
        let png_error = |e: png::EncodingError| GeometryError::Png(e.to_string());
        let mut enc = png::Encoder::new(&mut out, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(png_error)?;
        writer.write_image_data(&pixels).map_err(png_error)?;
        writer.finish().map_err(png_error)?;
        Ok(out)
    }
}

/// Draws `text` with its top-left at (x, y), `px` pixels per font pixel.
pub fn draw_text(img: &mut Image, text: &str, x: u32, y: u32, px: u32, color: [u8; 3]) {
    let mut cx = x;
    for ch in text.chars() {
        if let Some(g) = crate::picture::font::glyph(ch) {
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits >> (2 - col) & 1 == 1 {
                        for dy in 0..px {
                            for dx in 0..px {
                                img.set(cx + col * px + dx, y + row as u32 * px + dy, color);
                            }
                        }
                    }
                }
            }
        }
        cx += 4 * px;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_text_land_where_asked_and_clip_at_the_border() {
        let mut img = Image::new(20, 10, [255; 3]);
        img.line((-5.0, 2.0), (30.0, 2.0), [1, 2, 3]);
        assert!((0..20).all(|x| img.get(x, 2) == [1, 2, 3] && img.get(x, 3) == [1, 2, 3]));
        assert_eq!(img.get(0, 5), [255; 3]);
        // "1" at scale 1: its 3x5 glyph's top row is 0b010.
        draw_text(&mut img, "1", 0, 5, 1, [9, 9, 9]);
        assert_eq!(
            [img.get(0, 5), img.get(1, 5), img.get(2, 5)],
            [[255; 3], [9; 3], [255; 3]]
        );
        let png = img.png_bytes().unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
