//! Pictures of grid layers: PNG heat maps for people to look at.
//!
//! Images show the grid as seen from above with x (forward) up the page and
//! y (left) to the left, which is exactly the grid's row-major order: row 0 is
//! the top image row, col 0 the left image column.

use crate::error::{Error, Result};
use std::path::Path;

/// RGB of cells without a value.
pub const NO_DATA_RGB: [u8; 3] = [40, 40, 40];

/// The turbo colour map (Mikhailov 2019, polynomial fit) at `t` in [0, 1].
pub fn turbo(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let (t2, t3, t4, t5) = (t * t, t * t * t, t * t * t * t, t * t * t * t * t);
    let r = 0.135_721_4 + 4.615_392_6 * t - 42.660_324 * t2 + 132.131_08 * t3 - 152.942_4 * t4
        + 59.286_38 * t5;
    let g = 0.091_402_6 + 2.194_188_4 * t + 4.842_966_6 * t2 - 14.185_033 * t3
        + 4.277_298_6 * t4
        + 2.829_566 * t5;
    let b = 0.106_673_3 + 12.641_946 * t - 60.582_05 * t2 + 110.362_77 * t3 - 89.903_11 * t4
        + 27.348_25 * t5;
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// Scales a layer of `side x side` values into RGB pixels, each cell drawn
/// as a `scale x scale` block; values map linearly from `range` onto turbo,
/// NaN cells are dark grey.
pub fn heat_map_rgb(layer: &[f32], side: usize, range: (f32, f32), scale: usize) -> Vec<u8> {
    let (lo, hi) = range;
    let span = if hi > lo { hi - lo } else { 1.0 };
    let w = side * scale;
    let mut rgb = vec![0u8; w * w * 3];
    for r in 0..side {
        for c in 0..side {
            let v = layer[r * side + c];
            let px = if v.is_finite() {
                turbo((v - lo) / span)
            } else {
                NO_DATA_RGB
            };
            for dy in 0..scale {
                let row = (r * scale + dy) * w;
                for dx in 0..scale {
                    let i = (row + c * scale + dx) * 3;
                    rgb[i..i + 3].copy_from_slice(&px);
                }
            }
        }
    }
    rgb
}

/// The finite minimum and maximum of a layer, `(0, 1)` if it has none.
pub fn finite_range(layer: &[f32]) -> (f32, f32) {
    let (lo, hi) = layer
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if lo <= hi { (lo, hi) } else { (0.0, 1.0) }
}

/// A pixel scale that draws a grid at least ~400 px wide.
pub fn scale_for(side: usize) -> usize {
    (420 / side.max(1)).clamp(1, 8)
}

/// Encodes an 8-bit RGB PNG in memory.
pub fn encode_png_rgb(width: usize, height: usize, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let bad = |e: png::EncodingError| Error::internal("png", e);
    let mut writer = enc.write_header().map_err(bad)?;
    writer.write_image_data(rgb).map_err(bad)?;
    writer.finish().map_err(bad)?;
    Ok(out)
}

/// Writes an 8-bit RGB PNG.
pub fn write_png_rgb(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    let bytes = encode_png_rgb(width, height, rgb)?;
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

/// Colour of a Nav2 cost: green (free) to red (graded), purple inscribed,
/// black lethal, grey unknown.
pub fn nav2_rgb(c: u8) -> [u8; 3] {
    use crate::traversability::{NAV2_INSCRIBED, NAV2_LETHAL, NAV2_MAX_GRADED, NAV2_UNKNOWN};
    match c {
        NAV2_UNKNOWN => [110, 110, 110],
        NAV2_LETHAL => [0, 0, 0],
        NAV2_INSCRIBED => [120, 40, 160],
        g => {
            let t = f32::from(g) / f32::from(NAV2_MAX_GRADED);
            [(255.0 * t) as u8, (200.0 * (1.0 - t) + 30.0) as u8, 40]
        }
    }
}

/// A Nav2 cost layer as RGB pixels, each cell `scale` x `scale`.
pub fn nav2_map_rgb(costs: &[u8], side: usize, scale: usize) -> Vec<u8> {
    let w = side * scale;
    let mut rgb = vec![0u8; w * w * 3];
    for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
        let (y, x) = (i / w / scale, (i % w) / scale);
        px.copy_from_slice(&nav2_rgb(costs[y * side + x]));
    }
    rgb
}

/// Writes a layer as a heat map PNG scaled over its own finite range; returns
/// the range used so callers can report it.
pub fn write_layer_png(path: &Path, layer: &[f32], side: usize) -> Result<(f32, f32)> {
    let range = finite_range(layer);
    write_layer_png_in(path, layer, side, range)?;
    Ok(range)
}

/// Writes a layer as a heat map PNG over a fixed range.
pub fn write_layer_png_in(
    path: &Path,
    layer: &[f32],
    side: usize,
    range: (f32, f32),
) -> Result<()> {
    let scale = scale_for(side);
    let rgb = heat_map_rgb(layer, side, range, scale);
    write_png_rgb(path, side * scale, side * scale, &rgb)
}
