//! `loss.png`: the loss curves of a run, the total (black) and each term in its colour of the
//! term table (`imface_model::losses::TERM_TABLE`), each relative to its first epoch on a log
//! scale (the plot itself is `imface_geometry::picture::plot`).
use crate::metrics::{EpochMetrics, TERMS};
use imface_geometry::picture::image::Image;
use imface_geometry::picture::plot::{Series, relative_log_plot};
use imface_model::losses::TERM_TABLE;
use imface_run::error::Result;
use std::path::Path;

/// The total's colour.
const TOTAL_COLOUR: [u8; 3] = [0, 0, 0];

/// The total and every term of `history`, in the order of [`TERMS`].
pub fn series(history: &[EpochMetrics]) -> Vec<Series> {
    let total = Series {
        name: "total".into(),
        colour: TOTAL_COLOUR,
        values: history.iter().map(|m| m.total).collect(),
    };
    let terms = TERMS.iter().enumerate().map(|(k, name)| Series {
        name: (*name).into(),
        colour: TERM_TABLE[k].colour,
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
    use imface_geometry::picture::plot::ZERO_SERIES;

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
        // One colour per series: the total's and each term's of the table, all distinct.
        let mut colours: Vec<[u8; 3]> = series(&history).iter().map(|s| s.colour).collect();
        colours.sort();
        colours.dedup();
        assert_eq!(
            colours.len(),
            TERMS.len() + 1,
            "a colour of its own for every series"
        );
        let image = render(&history);
        let count = |c: [u8; 3]| image.pixels.iter().filter(|p| **p == c).count();
        assert!(count(TOTAL_COLOUR) > 20, "the total is not drawn");
        for (k, spec) in TERM_TABLE.iter().enumerate().take(TERMS.len() - 1) {
            assert!(
                count(spec.colour) > 20,
                "term {k} ({}) is not drawn",
                spec.name
            );
        }
        assert_eq!(count(TERM_TABLE[TERMS.len() - 1].colour), 0);
        assert!(count(ZERO_SERIES) > 0);
    }
}
