//! Depth of a detected box.
//!
//! [`thesis_weighted_depth`] is the thesis's feature d_p exactly as Eq. 4.1-4.2 define it: over the
//! central 90 % of the box (M x N pixels), the sum of depth times weight, each pixel's weight being
//! its distance in pixels from the box centre, divided by M x N. As written it is not normalised by
//! the weights' sum, so it scales with the box size as well as with depth; it is kept literal because
//! it is a clustering feature (chapter 4), compared between people of one frame, and that is what
//! the thesis measured. Pixels without a return (0) enter as 0, as raw sensor images hold them.
//!
//! [`box_depth`] is the depth used to place a person in metres: a low percentile of the valid
//! depths in the central 90 % of the box, so background seen beside or between the legs (farther)
//! does not pull it away while a few near pixels (noise, an arm) do not decide it either.

use super::boxes::PixelBox;

/// Fraction of the box's width and height used (thesis: 90 %).
pub const CENTRAL_FRACTION: f32 = 0.9;
/// Percentile of [`box_depth`].
pub const BOX_DEPTH_PERCENTILE: f32 = 0.3;
/// Most samples [`box_depth`] looks at (a regular grid over the box), so its cost is bounded.
pub const BOX_DEPTH_SAMPLES: usize = 32 * 32;

/// The central `CENTRAL_FRACTION` of `b`, clipped to a `width x height` image: pixel index ranges.
fn central_pixels(b: &PixelBox, width: usize, height: usize) -> Option<(usize, usize, usize, usize)> {
    if !b.is_valid() || width == 0 || height == 0 {
        return None;
    }
    let (cx, cy) = b.centre();
    let (hw, hh) = (0.5 * CENTRAL_FRACTION * b.width(), 0.5 * CENTRAL_FRACTION * b.height());
    let clip = |v: f32, hi: usize| v.max(0.0).min(hi as f32) as usize;
    let (u0, u1) = (clip((cx - hw).ceil(), width), clip((cx + hw).floor() + 1.0, width));
    let (v0, v1) = (clip((cy - hh).ceil(), height), clip((cy + hh).floor() + 1.0, height));
    (u0 < u1 && v0 < v1).then_some((u0, v0, u1, v1))
}

/// Thesis Eq. 4.1-4.2 on a row-major depth image in millimetres; the result is in metres x pixels
/// (see the module note). `None` when the box is invalid or outside the image.
pub fn thesis_weighted_depth(depth_mm: &[u16], width: usize, height: usize, b: &PixelBox) -> Option<f32> {
    if depth_mm.len() < width * height {
        return None;
    }
    let (u0, v0, u1, v1) = central_pixels(b, width, height)?;
    let (cx, cy) = b.centre();
    let mut sum = 0.0f64;
    for v in v0..v1 {
        for u in u0..u1 {
            // Pixel coordinates as the thesis indexes them (integer positions).
            let w = ((cx - u as f32).powi(2) + (cy - v as f32).powi(2)).sqrt();
            sum += f64::from(w) * f64::from(depth_mm[v * width + u]) / 1000.0;
        }
    }
    let m_n = ((u1 - u0) * (v1 - v0)) as f64;
    Some((sum / m_n) as f32)
}

/// Robust depth of a person's box, metres: the [`BOX_DEPTH_PERCENTILE`] of the valid depths on a grid
/// of at most [`BOX_DEPTH_SAMPLES`] pixels over the central 90 %. `None` when no pixel is valid.
/// Allocates nothing.
pub fn box_depth(depth_mm: &[u16], width: usize, height: usize, b: &PixelBox) -> Option<f32> {
    if depth_mm.len() < width * height {
        return None;
    }
    let (u0, v0, u1, v1) = central_pixels(b, width, height)?;
    let side = (BOX_DEPTH_SAMPLES as f32).sqrt() as usize;
    let (nu, nv) = ((u1 - u0).min(side), (v1 - v0).min(side));
    let mut samples = [0u16; BOX_DEPTH_SAMPLES];
    let mut n = 0;
    for j in 0..nv {
        let v = v0 + (2 * j + 1) * (v1 - v0) / (2 * nv);
        for i in 0..nu {
            let u = u0 + (2 * i + 1) * (u1 - u0) / (2 * nu);
            let d = depth_mm[v * width + u];
            if d > 0 {
                samples[n] = d;
                n += 1;
            }
        }
    }
    if n == 0 {
        return None;
    }
    let k = ((n - 1) as f32 * BOX_DEPTH_PERCENTILE).round() as usize;
    let (_, kth, _) = samples[..n].select_nth_unstable(k);
    Some(f32::from(*kth) / 1000.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_4_2_on_a_hand_computed_box() {
        // A 3x3 image at 2 m and a box 0..3: centre (1.5, 1.5); the central 90 % spans
        // ceil(1.5 - 1.35) = 1 to floor(1.5 + 1.35) = 2, so M = N = 2 and the four pixels (1, 1),
        // (2, 1), (1, 2), (2, 2) are each sqrt(0.5) from the centre: d = 4 sqrt(0.5) 2 / 4.
        let img = [2000u16; 9];
        let d = thesis_weighted_depth(&img, 3, 3, &PixelBox::new(0.0, 0.0, 3.0, 3.0, 1.0)).unwrap();
        assert!((d - 2.0 * 0.5f32.sqrt()).abs() < 1e-6, "{d}");
        // Doubling the depth doubles the feature.
        let img = [4000u16; 9];
        let d2 = thesis_weighted_depth(&img, 3, 3, &PixelBox::new(0.0, 0.0, 3.0, 3.0, 1.0)).unwrap();
        assert!((d2 - 2.0 * d).abs() < 1e-6);
    }

    #[test]
    fn box_depth_ignores_background_and_dropouts() {
        // 10x10: a person at 3 m in the middle columns, wall at 6 m, some dropouts.
        let mut img = [6000u16; 100];
        for v in 0..10 {
            for u in 3..8 {
                img[v * 10 + u] = 3000;
            }
        }
        img[55] = 0;
        img[44] = 0;
        let d = box_depth(&img, 10, 10, &PixelBox::new(2.0, 0.0, 8.0, 10.0, 1.0)).unwrap();
        assert_eq!(d, 3.0);
        assert_eq!(box_depth(&[0u16; 100], 10, 10, &PixelBox::new(0.0, 0.0, 10.0, 10.0, 1.0)), None);
        assert_eq!(box_depth(&img, 10, 10, &PixelBox::new(f32::NAN, 0.0, 1.0, 1.0, 1.0)), None);
        assert_eq!(box_depth(&img, 10, 10, &PixelBox::new(20.0, 20.0, 30.0, 30.0, 1.0)), None);
    }
}
