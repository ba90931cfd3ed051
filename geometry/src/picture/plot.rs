//! Line plots of series over epochs on a log scale, each series divided by its first value so
//! that terms of any size share one axis: the loss plot of a run (`loss.png`). Decades are
//! labelled (`1e-2`), epochs ticked at a round step, one colour per series with a legend, and a
//! series that is zero at every epoch (a weight of 0, a bypassed term) is named in grey in the
//! legend instead of being drawn at 1. Drawn by hand into an [`Image`]: a plotting crate would
//! cost far more build time than these lines.
use crate::picture::image::{Image, draw_text};

const W: u32 = 720;
const H: u32 = 420;
const LEFT: u32 = 50;
const RIGHT: u32 = 240;
const TOP: u32 = 20;
const BOTTOM: u32 = 30;
/// Font pixels per bitmap pixel of the labels.
const TEXT_PX: u32 = 2;
/// The colour of a series' legend entry when it is zero throughout.
pub const ZERO_SERIES: [u8; 3] = [150, 150, 150];
/// One named curve: its value at each epoch (epoch 1 first).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Its line's and legend entry's colour (RGB; the caller's, e.g. the loss term's).
    pub colour: [u8; 3],
    /// One value per epoch.
    pub values: Vec<f64>,
}

/// The plot of `series` relative to their first values, with `title` above it. Every series
/// should have one value per epoch.
pub fn relative_log_plot(title: &str, series: &[Series]) -> Image {
    let mut img = Image::new(W, H, [255; 3]);
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let always_zero: Vec<bool> = series
        .iter()
        .map(|s| s.values.iter().all(|x| *x == 0.0))
        .collect();
    // Relative to the first epoch, log10; nothing for an always-zero series.
    let rel: Vec<Vec<f64>> = series
        .iter()
        .zip(&always_zero)
        .map(|(s, &zero)| {
            if zero {
                return vec![];
            }
            let first = s.values.first().copied().unwrap_or(1.0).abs().max(1e-30);
            let rel = |x: &f64| (x.abs().max(1e-30) / first).log10();
            s.values.iter().map(rel).collect()
        })
        .collect();
    let lo = rel.iter().flatten().copied().fold(0.0f64, f64::min).floor();
    let hi = rel.iter().flatten().copied().fold(0.0f64, f64::max);
    let hi = hi.ceil().max(lo + 1.0);
    let epochs = series
        .iter()
        .map(|s| s.values.len())
        .max()
        .unwrap_or(0)
        .max(1);
    let n = epochs.max(2) - 1;
    let px = |i: usize| LEFT as f64 + pw * i as f64 / n as f64;
    let py = |v: f64| TOP as f64 + ph * (hi - v) / (hi - lo);
    let (ink, grey) = ([0, 0, 0], [200, 200, 200]);
    let (x_left, x_right, y_bottom) = (LEFT as f64, (W - RIGHT) as f64, (H - BOTTOM) as f64);
    for d in (lo as i64)..=(hi as i64) {
        let y = py(d as f64);
        img.line((x_left, y), (x_right, y), grey);
        draw_text(&mut img, &format!("1e{d}"), 4, y as u32 - 5, TEXT_PX, ink);
    }
    img.line((x_left, TOP as f64), (x_left, y_bottom), ink);
    img.line((x_left, y_bottom), (x_right, y_bottom), ink);
    for e in epoch_ticks(epochs) {
        let x = px(e - 1);
        img.line((x, y_bottom), (x, y_bottom + 4.0), ink);
        let label = e.to_string();
        let left = (x as u32).saturating_sub(4 * label.len() as u32);
        draw_text(&mut img, &label, left, H - BOTTOM + 8, TEXT_PX, ink);
    }
    draw_text(
        &mut img,
        "epoch",
        W - RIGHT + 24,
        H - BOTTOM + 8,
        TEXT_PX,
        ink,
    );
    draw_text(&mut img, title, LEFT + 8, 4, TEXT_PX, ink);
    for (s, series) in series.iter().enumerate() {
        let c = series.colour;
        let y = TOP + 14 * s as u32;
        if always_zero[s] {
            let label = format!("{}: 0", series.name);
            draw_text(&mut img, &label, W - RIGHT + 36, y, TEXT_PX, ZERO_SERIES);
            continue;
        }
        for i in 1..rel[s].len() {
            img.line((px(i - 1), py(rel[s][i - 1])), (px(i), py(rel[s][i])), c);
        }
        let legend_y = (y + 4) as f64;
        let legend_x = (W - RIGHT) as f64;
        img.line((legend_x + 10.0, legend_y), (legend_x + 30.0, legend_y), c);
        draw_text(&mut img, &series.name, W - RIGHT + 36, y, TEXT_PX, ink);
    }
    img
}

/// Epoch 1 and the multiples of a round step that gives at most ~8 labels.
fn epoch_ticks(epochs: usize) -> Vec<usize> {
    let step = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000]
        .into_iter()
        .find(|s| epochs / s <= 8)
        .unwrap_or(10_000);
    let mut ticks: Vec<usize> = std::iter::once(1)
        .chain((step..=epochs).step_by(step))
        .collect();
    ticks.dedup();
    ticks
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pixels_of(image: &Image, c: [u8; 3]) -> usize {
        image.pixels.iter().filter(|p| **p == c).count()
    }

    /// Nine distinct colours (the tab10 palette but grey).
    const COLOURS: [[u8; 3]; 9] = [
        [0, 0, 0],
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [188, 189, 34],
    ];

    #[test]
    fn every_series_is_drawn_in_its_colour_and_a_zero_series_is_only_named() {
        let falling = |k: usize| Series {
            name: format!("s{k}"),
            colour: COLOURS[k],
            values: (1..=30).map(|e| (k + 1) as f64 / e as f64).collect(),
        };
        let mut series: Vec<Series> = (0..COLOURS.len() - 1).map(falling).collect();
        series.push(Series {
            name: "zero".into(),
            colour: COLOURS[COLOURS.len() - 1],
            values: vec![0.0; 30],
        });
        let image = relative_log_plot("t", &series);
        for (s, c) in COLOURS.iter().enumerate().take(COLOURS.len() - 1) {
            assert!(pixels_of(&image, *c) > 20, "series {s} is not drawn");
        }
        assert_eq!(pixels_of(&image, COLOURS[COLOURS.len() - 1]), 0);
        assert!(pixels_of(&image, ZERO_SERIES) > 0);
    }

    #[test]
    fn a_series_falling_a_hundredfold_spans_two_decades() {
        let series = [Series {
            name: "a".into(),
            colour: [0, 0, 0],
            values: vec![100.0, 10.0, 1.0],
        }];
        let image = relative_log_plot("t", &series);
        // The curve starts at the top-left of the plot (1e0) and ends at its bottom-right (1e-2).
        let colour_near = |x: u32, y: u32| {
            (x.saturating_sub(2)..=x + 2)
                .any(|x| (y.saturating_sub(2)..=y + 2).any(|y| image.get(x, y) == [0, 0, 0]))
        };
        assert!(colour_near(LEFT + 3, TOP + 1));
        assert!(colour_near(W - RIGHT - 3, H - BOTTOM - 1));
        assert!(!colour_near((LEFT + W - RIGHT) / 2, TOP + 1));
    }

    #[test]
    fn epoch_ticks_are_round() {
        assert_eq!(epoch_ticks(3), vec![1, 2, 3]);
        assert_eq!(epoch_ticks(36), vec![1, 5, 10, 15, 20, 25, 30, 35]);
        assert_eq!(
            epoch_ticks(1500),
            vec![1, 200, 400, 600, 800, 1000, 1200, 1400]
        );
    }
}
