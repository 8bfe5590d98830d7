//! Loss curves as a PNG, drawn with plotters' bitmap backend into memory and encoded here.
//!
//! Why no plotters text: without its `ttf` (system fontconfig/freetype) or `ab_glyph` (a font file)
//! features plotters draws no text at all, so tick labels use a 3x5 pixel digit font below, and the PNG
//! is encoded with flate2 + crc32fast instead of plotters' `image`-based encoder. Axes: x is the epoch
//! (labelled ticks), y the mean training loss from 0 (labelled ticks); one line per ensemble member.

use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;

/// Image size of every plot, pixels.
pub const W: u32 = 800;
pub const H: u32 = 480;
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// 3x5 glyphs for the characters tick labels need, one row per u8 (bits 2..0 = left..right).
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        _ => return None,
    })
}

/// Draws `text` with its top-left corner at `at`, each font pixel `px` screen pixels wide.
fn draw_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    text: &str,
    at: (i32, i32),
    px: i32,
) -> anyhow::Result<()> {
    let mut x = at.0;
    for c in text.chars() {
        if let Some(rows) = glyph(c) {
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        let (x0, y0) = (x + col * px, at.1 + r as i32 * px);
                        area.draw(&Rectangle::new([(x0, y0), (x0 + px, y0 + px)], BLACK.filled()))
                            .map_err(|e| anyhow::anyhow!("drawing text: {e}"))?;
                    }
                }
            }
        }
        x += 4 * px;
    }
    Ok(())
}

/// Width in screen pixels of `text` drawn by [`draw_text`].
fn text_width(text: &str, px: i32) -> i32 {
    (text.chars().count() as i32 * 4 - 1) * px
}

/// A "nice" tick step (1, 2 or 5 times a power of ten) giving about `n` ticks over `span`.
fn nice_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(f64::MIN_POSITIVE);
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    mag * if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    }
}

/// Renders the curves (one per member; epoch index on x) into an RGB buffer of `W x H`.
pub fn render_rgb(curves: &[Vec<f64>]) -> anyhow::Result<Vec<u8>> {
    let xy: Vec<Vec<(f64, f64)>> =
        curves.iter().map(|c| c.iter().enumerate().map(|(e, &v)| (e as f64, v)).collect()).collect();
    let epochs = curves.iter().map(Vec::len).max().unwrap_or(0).max(2);
    render_xy(&xy, (epochs - 1) as f64, None)
}

/// Renders `(x, y)` curves (colours in [`PALETTE`] order: blue, orange, green, ...) from x = 0 and
/// y = 0, up to the largest x and, unless `y_top` fixes it, the largest y.
pub fn render_xy_rgb(curves: &[Vec<(f64, f64)>], y_top: Option<f64>) -> anyhow::Result<Vec<u8>> {
    let xmax = curves.iter().flatten().map(|p| p.0).filter(|x| x.is_finite()).fold(1e-6f64, f64::max);
    render_xy(curves, xmax, y_top)
}

fn render_xy(curves: &[Vec<(f64, f64)>], xmax: f64, y_top: Option<f64>) -> anyhow::Result<Vec<u8>> {
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let top = y_top.unwrap_or_else(|| {
            curves.iter().flatten().map(|p| p.1).filter(|v| v.is_finite()).fold(0.0f64, f64::max)
        });
        let ystep = nice_step(top.max(1e-6), 5.0);
        let ymax = (top / ystep).ceil().max(1.0) * ystep;
        let xstep = nice_step(xmax, 8.0).max(1.0);

        let (left, bottom, margin) = (70i32, 40i32, 20i32);
        let plot = root.margin(margin as u32, bottom as u32, left as u32, margin as u32);
        let mut chart = ChartBuilder::on(&plot)
            .build_cartesian_2d(0f64..xmax, 0f64..ymax)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let grid = RGBColor(225, 225, 225);
        let ticks_y: Vec<f64> = (0..=((ymax / ystep).round() as usize)).map(|k| k as f64 * ystep).collect();
        let ticks_x: Vec<f64> = (0..=((xmax / xstep).floor() as usize)).map(|k| k as f64 * xstep).collect();
        for &y in &ticks_y {
            chart
                .draw_series(LineSeries::new([(0.0, y), (xmax, y)], grid))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        for &x in &ticks_x {
            chart
                .draw_series(LineSeries::new([(x, 0.0), (x, ymax)], grid))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        for (m, curve) in curves.iter().enumerate() {
            let pts = curve.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite());
            chart
                .draw_series(LineSeries::new(pts, PALETTE[m % PALETTE.len()].stroke_width(2)))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        // Axes.
        chart
            .draw_series(LineSeries::new([(0.0, ymax), (0.0, 0.0), (xmax, 0.0)], BLACK.stroke_width(1)))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let decimals = if ystep >= 1.0 { 0 } else { (-ystep.log10()).ceil() as usize };
        for &y in &ticks_y {
            let (px, py) = chart.backend_coord(&(0.0, y));
            let label = format!("{y:.decimals$}");
            draw_text(&root, &label, (px - 8 - text_width(&label, 3), py - 7), 3)?;
        }
        for &x in &ticks_x {
            let (px, py) = chart.backend_coord(&(x, 0.0));
            let label = format!("{x:.0}");
            draw_text(&root, &label, (px - text_width(&label, 3) / 2, py + 8), 3)?;
        }
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(buf)
}

/// Encodes an 8-bit RGB buffer as PNG (filter 0 on every row, zlib-compressed).
pub fn encode_png(rgb: &[u8], width: u32, height: u32) -> anyhow::Result<Vec<u8>> {
    use std::io::Write;
    anyhow::ensure!(rgb.len() == (width * height * 3) as usize, "buffer is not {width}x{height} RGB");
    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        let mut crc = crc32fast::Hasher::new();
        crc.update(kind);
        crc.update(data);
        out.extend_from_slice(&crc.finalize().to_be_bytes());
    }
    let mut raw = Vec::with_capacity(rgb.len() + height as usize);
    for row in rgb.chunks_exact(width as usize * 3) {
        raw.push(0);
        raw.extend_from_slice(row);
    }
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(&raw)?;
    let idat = z.finish()?;
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]); // 8-bit, truecolour, deflate, adaptive filter, no interlace
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &idat);
    chunk(&mut out, b"IEND", &[]);
    Ok(out)
}

/// Writes the loss curves of `curves` (one per member) as a PNG at `path`.
pub fn write_loss_png(curves: &[Vec<f64>], path: &Path) -> anyhow::Result<()> {
    let png = encode_png(&render_rgb(curves)?, W, H)?;
    std::fs::write(path, png).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_has_signature_and_chunks() {
        let curves = vec![vec![0.7, 0.5, 0.3, 0.25], vec![0.8, 0.4, 0.2, 0.15]];
        let png = encode_png(&render_rgb(&curves).unwrap(), W, H).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&png[12..16], b"IHDR");
        assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND");
        assert_eq!(nice_step(0.7, 5.0), 0.2);
        assert_eq!(nice_step(99.0, 8.0), 20.0);
    }
}
