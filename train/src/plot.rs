//! `loss.png`: the loss curves of a run, one line and colour per term (each divided by
//! its first value, log scale, so terms of any size share one axis), with a
//! legend. Drawn by hand into an RGB buffer and written with `png`: a
//! plotting crate would cost far more build time than these few lines.
use crate::metrics::{EpochMetrics, TERMS};
use anyhow::Result;
use std::path::Path;

const W: usize = 720;
const H: usize = 420;
const LEFT: usize = 50;
const RIGHT: usize = 240;
const TOP: usize = 20;
const BOTTOM: usize = 30;
/// One colour per series: the total (black) and the nine terms.
const COLORS: [[u8; 3]; 10] = [
    [0, 0, 0],
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
];

struct Canvas(Vec<u8>);

impl Canvas {
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = 3 * (y as usize * W + x as usize);
            self.0[i..i + 3].copy_from_slice(&c);
        }
    }
    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            self.set(x.round() as i64, y.round() as i64, c);
            self.set(x.round() as i64, y.round() as i64 + 1, c);
        }
    }
    fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            for (r, bits) in imface_data::font::glyph(ch)
                .unwrap_or([0; 5])
                .iter()
                .enumerate()
            {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            self.set(
                                (x + 8 * k + 2 * col + dx) as i64,
                                (y + 2 * r + dy) as i64,
                                c,
                            );
                        }
                    }
                }
            }
        }
    }
}

/// Renders the curves of `history` (total and every term) to RGB pixels.
pub fn render(history: &[EpochMetrics]) -> Vec<u8> {
    let mut cv = Canvas(vec![255; W * H * 3]);
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let mut series: Vec<(&str, Vec<f64>)> =
        vec![("total", history.iter().map(|m| m.total).collect())];
    for (k, t) in TERMS.iter().enumerate() {
        series.push((t, history.iter().map(|m| m.terms[k]).collect()));
    }
    // Relative to the first epoch, log10.
    let rel: Vec<Vec<f64>> = series
        .iter()
        .map(|(_, v)| {
            let first = v.first().copied().unwrap_or(1.0).abs().max(1e-30);
            v.iter()
                .map(|x| (x.abs().max(1e-30) / first).log10())
                .collect()
        })
        .collect();
    let lo = rel.iter().flatten().copied().fold(0.0f64, f64::min).floor();
    let hi = rel
        .iter()
        .flatten()
        .copied()
        .fold(0.0f64, f64::max)
        .ceil()
        .max(lo + 1.0);
    // A term that is zero at every epoch (a weight of 0, the neutral bypass) has no relative
    // curve: it is named in the legend, not drawn at 1.
    let always_zero: Vec<bool> = series
        .iter()
        .map(|(_, v)| v.iter().all(|x| *x == 0.0))
        .collect();
    let rel: Vec<Vec<f64>> = rel
        .into_iter()
        .zip(&always_zero)
        .map(|(r, &z)| if z { vec![] } else { r })
        .collect();
    let n = history.len().max(2) - 1;
    let px = |i: usize| LEFT as f64 + pw * i as f64 / n as f64;
    let py = |v: f64| TOP as f64 + ph * (hi - v) / (hi - lo);
    let grey = [200, 200, 200];
    for d in (lo as i64)..=(hi as i64) {
        cv.line(
            (LEFT as f64, py(d as f64)),
            ((W - RIGHT) as f64, py(d as f64)),
            grey,
        );
        cv.text(4, py(d as f64) as usize - 5, &format!("1e{d}"), [0, 0, 0]);
    }
    cv.line(
        (LEFT as f64, TOP as f64),
        (LEFT as f64, (H - BOTTOM) as f64),
        [0, 0, 0],
    );
    cv.line(
        (LEFT as f64, (H - BOTTOM) as f64),
        ((W - RIGHT) as f64, (H - BOTTOM) as f64),
        [0, 0, 0],
    );
    // Epoch ticks at a round step giving at most ~8 labels (epoch k sits at x of index k - 1).
    let epochs = history.len().max(1);
    let step = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000]
        .into_iter()
        .find(|s| epochs / s <= 8)
        .unwrap_or(10_000);
    let mut ticks: Vec<usize> = std::iter::once(1)
        .chain((step..=epochs).step_by(step))
        .collect();
    ticks.dedup();
    for e in ticks {
        let x = px(e - 1);
        cv.line(
            (x, (H - BOTTOM) as f64),
            (x, (H - BOTTOM + 4) as f64),
            [0, 0, 0],
        );
        let label = e.to_string();
        let left = (x as usize).saturating_sub(4 * label.len());
        cv.text(left, H - BOTTOM + 8, &label, [0, 0, 0]);
    }
    cv.text(W - RIGHT + 24, H - BOTTOM + 8, "epoch", [0, 0, 0]);
    cv.text(LEFT + 8, 4, "each term relative to epoch 1", [0, 0, 0]);
    for (s, (name, _)) in series.iter().enumerate() {
        let c = COLORS[s % COLORS.len()];
        if always_zero[s] {
            let y = TOP + 14 * s;
            cv.text(W - RIGHT + 36, y, &format!("{name}: 0"), [150, 150, 150]);
            continue;
        }
        for i in 1..rel[s].len() {
            cv.line((px(i - 1), py(rel[s][i - 1])), (px(i), py(rel[s][i])), c);
        }
        let y = TOP + 14 * s;
        cv.line(
            ((W - RIGHT + 10) as f64, (y + 4) as f64),
            ((W - RIGHT + 30) as f64, (y + 4) as f64),
            c,
        );
        cv.text(W - RIGHT + 36, y, name, [0, 0, 0]);
    }
    cv.0
}

/// Writes `loss.png` atomically.
pub fn write(path: &Path, history: &[EpochMetrics]) -> Result<()> {
    let pixels = render(history);
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, W as u32, H as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        w.write_image_data(&pixels)?;
    }
    imface_data::io::atomic::write_bytes(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn history(epochs: usize) -> Vec<EpochMetrics> {
        (1..=epochs)
            .map(|e| EpochMetrics {
                epoch: e,
                lr: 1e-3,
                total: 100.0 / e as f64,
                // Every term falls, but the last (neutral_deformation) is always 0.
                terms: (0..TERMS.len())
                    .map(|k| {
                        if k + 1 == TERMS.len() {
                            0.0
                        } else {
                            (k + 1) as f64 / e as f64
                        }
                    })
                    .collect(),
                seconds: 1.0,
                points_per_second: 1.0,
            })
            .collect()
    }

    fn pixels_of(image: &[u8], c: [u8; 3]) -> usize {
        image.chunks(3).filter(|p| *p == c).count()
    }

    #[test]
    fn every_series_has_its_own_colour_and_a_zero_term_is_not_drawn() {
        let mut seen = COLORS.to_vec();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), 1 + TERMS.len(), "one colour per series");
        let image = render(&history(30));
        // The total and each falling term are drawn in their colour ...
        for (s, c) in COLORS.iter().enumerate().take(TERMS.len()) {
            assert!(pixels_of(&image, *c) > 20, "series {s} is not drawn");
        }
        // ... the always-zero term only named, in grey.
        assert_eq!(pixels_of(&image, COLORS[TERMS.len()]), 0);
        assert!(pixels_of(&image, [150, 150, 150]) > 0);
    }
}
