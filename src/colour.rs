//! The one home of colour maps and colour ranges: the workbench and the Rerun log colour the
//! same curvature with the same map over the same range.

/// Colour the maps return for a NaN input (a value that could not be computed).
pub const NAN_COLOR: [u8; 3] = [128, 128, 128];

/// Viridis colour map (matplotlib), `t` in `[0, 1]` clamped: dark purple at 0, yellow at 1;
/// perceptually uniform, for unsigned quantities. NaN gives [`NAN_COLOR`].
pub fn colormap_viridis(t: f32) -> [u8; 3] {
    const STOPS: [[u8; 3]; 11] = [
        [68, 1, 84],
        [72, 36, 117],
        [65, 68, 135],
        [53, 95, 141],
        [42, 120, 142],
        [33, 145, 140],
        [34, 168, 132],
        [68, 191, 112],
        [122, 209, 81],
        [189, 223, 38],
        [253, 231, 37],
    ];
    sample_stops(&STOPS, t)
}

/// Diverging blue-white-red colour map (ColorBrewer RdBu, reversed) for signed values such as
/// curvature: `t` in `[0, 1]` clamped, 0 blue (most negative, concave), 0.5 near-white (zero),
/// 1 red (most positive, convex). NaN gives [`NAN_COLOR`]. Map a curvature `k` shown on a
/// symmetric range `±k_max` with `t = 0.5 + 0.5 * k / k_max`.
pub fn colormap_diverging(t: f32) -> [u8; 3] {
    const STOPS: [[u8; 3]; 9] = [
        [33, 102, 172],
        [67, 147, 195],
        [146, 197, 222],
        [209, 229, 240],
        [247, 247, 247],
        [253, 219, 199],
        [244, 165, 130],
        [214, 96, 77],
        [178, 24, 43],
    ];
    sample_stops(&STOPS, t)
}

/// A signed value on the symmetric range `±range`, through [`colormap_diverging`].
pub fn signed_colour(value: f64, range: f64) -> [u8; 3] {
    colormap_diverging((0.5 + 0.5 * value / range) as f32)
}

/// The symmetric colour range of signed values: the 95th percentile of `|value|` over the
/// finite ones (so a few outliers do not wash the map out), or 1 when they all vanish.
pub fn robust_range(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut a: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).map(f64::abs).collect();
    if a.is_empty() {
        return 1.0;
    }
    a.sort_by(f64::total_cmp);
    let s = a[((a.len() - 1) as f64 * 0.95).round() as usize];
    if s > 1e-12 { s } else { 1.0 }
}

fn sample_stops(stops: &[[u8; 3]], t: f32) -> [u8; 3] {
    if t.is_nan() {
        return NAN_COLOR;
    }
    let s = t.clamp(0.0, 1.0) * (stops.len() - 1) as f32;
    let i = (s.floor() as usize).min(stops.len() - 2);
    let f = s - i as f32;
    let (a, b) = (stops[i], stops[i + 1]);
    [0, 1, 2].map(|k| (a[k] as f32 + f * (b[k] as f32 - a[k] as f32)).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colormaps_hit_their_stops() {
        assert_eq!(colormap_viridis(0.0), [68, 1, 84]);
        assert_eq!(colormap_viridis(0.5), [33, 145, 140]);
        assert_eq!(colormap_viridis(1.0), [253, 231, 37]);
        assert_eq!(colormap_viridis(7.0), [253, 231, 37]);
        assert_eq!(colormap_viridis(0.05), [70, 19, 101]);
        assert_eq!(colormap_diverging(0.0), [33, 102, 172]);
        assert_eq!(colormap_diverging(-3.0), [33, 102, 172]);
        assert_eq!(colormap_diverging(0.5), [247, 247, 247]);
        assert_eq!(colormap_diverging(1.0), [178, 24, 43]);
        // Halfway between the stops at 0.5 and 0.625.
        assert_eq!(colormap_diverging(0.5625), [250, 233, 223]);
        assert_eq!(colormap_diverging(f32::NAN), NAN_COLOR);
        assert_eq!(colormap_viridis(f32::NAN), NAN_COLOR);
        // Viridis brightens monotonically (Rec. 601 luma).
        let luma = |c: [u8; 3]| 0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32;
        let l: Vec<f32> = (0..=100).map(|i| luma(colormap_viridis(i as f32 / 100.0))).collect();
        assert!(l.windows(2).all(|w| w[1] >= w[0]));
    }

    #[test]
    fn signed_values_map_blue_to_red_over_their_range() {
        assert_eq!(signed_colour(-2.0, 2.0), [33, 102, 172]);
        assert_eq!(signed_colour(0.0, 2.0), [247, 247, 247]);
        assert_eq!(signed_colour(2.0, 2.0), [178, 24, 43]);
        assert_eq!(signed_colour(9.0, 2.0), signed_colour(2.0, 2.0));
    }

    #[test]
    fn the_range_is_the_95th_percentile_of_magnitudes() {
        let values: Vec<f64> = (0..=100).map(|i| if i % 2 == 0 { i as f64 } else { -(i as f64) }).collect();
        assert_eq!(robust_range(values), 95.0);
        assert_eq!(robust_range([0.0, 0.0]), 1.0);
        assert_eq!(robust_range([f64::NAN, 3.0]), 3.0);
        assert_eq!(robust_range(std::iter::empty()), 1.0);
    }
}
