//! `loss.png`: the loss curves of a run, the total and one colour per term, each relative to
//! its first epoch on a log scale (the plot itself is `imface_geometry::picture::plot`).
use crate::metrics::{EpochMetrics, TERMS};
use imface_geometry::picture::image::Image;
use imface_geometry::picture::plot::{Series, relative_log_plot};
use imface_run::error::Result;
use std::path::Path;

/// The total and every term of `history`, in the order of [`TERMS`].
pub fn series(history: &[EpochMetrics]) -> Vec<Series> {
    let total = Series {
        name: "total".into(),
        values: history.iter().map(|m| m.total).collect(),
    };
    let terms = TERMS.iter().enumerate().map(|(k, name)| Series {
        name: (*name).into(),
        values: history.iter().map(|m| m.terms[k]).collect(),
    });
    std::iter::once(total).chain(terms).collect()
}

/// The loss plot of `history`.
pub fn render(history: &[EpochMetrics]) -> Image {
    relative_log_plot("each term relative to epoch 1", &series(history))
}

/// Writes `loss.png` atomically.
pub fn write(path: &Path, history: &[EpochMetrics]) -> Result<()> {
    let bytes = render(history).png_bytes()?;
    imface_data::io::atomic::write_bytes(path, &bytes)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use imface_geometry::picture::plot::{COLORS, ZERO_SERIES};

    #[test]
    fn the_total_and_every_term_are_plotted_and_an_unused_term_is_only_named() {
        let history: Vec<EpochMetrics> = (1..=30)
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
            .collect();
        let names: Vec<String> = series(&history).into_iter().map(|s| s.name).collect();
        assert_eq!(names[0], "total");
        assert_eq!(&names[1..], TERMS);
        assert!(
            COLORS.len() > TERMS.len(),
            "a colour for the total and each term"
        );
        let image = render(&history);
        let count = |c: [u8; 3]| image.pixels.iter().filter(|p| **p == c).count();
        for (s, c) in COLORS.iter().enumerate().take(TERMS.len()) {
            assert!(count(*c) > 20, "series {s} is not drawn");
        }
        assert_eq!(count(COLORS[TERMS.len()]), 0);
        assert!(count(ZERO_SERIES) > 0);
    }
}
