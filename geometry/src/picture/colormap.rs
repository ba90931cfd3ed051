//! Viridis (matplotlib's default): perceptually uniform and readable in
//! grey and by colour-blind readers, which an error heatmap should be.
//! Nine stops of the published table, linearly interpolated (the largest
//! difference from the 256-entry table is a few 8-bit levels).
const STOPS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [72, 40, 120],
    [62, 73, 137],
    [49, 104, 142],
    [38, 130, 142],
    [31, 158, 137],
    [53, 183, 121],
    [110, 206, 88],
    [253, 231, 37],
];

/// The colour of `t` in [0, 1] (clamped; NaN maps to 0).
pub fn viridis(t: f64) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    [0, 1, 2].map(|k| (a[k] as f64 + (b[k] as f64 - a[k] as f64) * f).round() as u8)
}

/// Colours of values over [lo, hi].
pub fn colorize(values: &[f64], lo: f64, hi: f64) -> Vec<[u8; 3]> {
    let span = (hi - lo).max(1e-300);
    values.iter().map(|v| viridis((v - lo) / span)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_middle_and_clamping() {
        assert_eq!(viridis(0.0), [68, 1, 84]);
        assert_eq!(viridis(1.0), [253, 231, 37]);
        assert_eq!(viridis(0.5), [38, 130, 142]);
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(7.0), viridis(1.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
        // Brightness (the green channel here) increases monotonically.
        let g: Vec<u8> = (0..=100).map(|i| viridis(i as f64 / 100.0)[1]).collect();
        assert!(g.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(
            colorize(&[1.0, 3.0], 1.0, 3.0),
            vec![viridis(0.0), viridis(1.0)]
        );
    }
}
