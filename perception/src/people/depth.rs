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

/// Half-width of the depth band around a box's robust depth whose pixels count as the person's, m.
pub const PERSON_DEPTH_BAND_M: f32 = 0.4;
/// How far beyond each side of a box [`person_columns`] looks, as a fraction of the box width.
pub const PERSON_COLUMNS_REACH: f32 = 0.3;
/// The upper share of a box (head, shoulders, torso, arms) whose columns [`person_columns`] counts:
/// the legs part, and the floor at the feet lies at the person's depth.
pub const PERSON_COLUMNS_TOP: f32 = 0.6;
/// A column belongs to the person while it holds at least this share of the peak column's pixels.
pub const PERSON_COLUMNS_FRACTION: f32 = 0.1;
/// Columns and rows [`person_columns`] samples, so its cost is bounded whatever the box size.
const COLUMN_SAMPLES: usize = 64;
const ROW_SAMPLES: usize = 48;

/// Box `b` narrowed or widened to the columns of the person it holds, rows unchanged.
///
/// A detector box is often shifted sideways or too wide (part of a neighbour, background), and the
/// orientation network reads a body's width and outline in its crop. The person is the run of
/// columns, around the fullest column of the box's middle half, whose upper-body pixels lie within
/// [`PERSON_DEPTH_BAND_M`] of `d_box` (its robust depth); the run ends where a column holds less than
/// [`PERSON_COLUMNS_FRACTION`] of the fullest one. `b` itself when no pixel of its middle lies in
/// the band. Allocates nothing; at most 64 x 48 pixels are read.
pub fn person_columns(depth_mm: &[u16], width: usize, height: usize, b: &PixelBox, d_box: f32) -> PixelBox {
    if !b.is_valid() || !d_box.is_finite() || depth_mm.len() < width * height {
        return *b;
    }
    let (w, h) = (b.width(), b.height());
    let (xa, xb) =
        ((b.x0 - PERSON_COLUMNS_REACH * w).max(0.0), (b.x1 + PERSON_COLUMNS_REACH * w).min(width as f32));
    let (ya, yb) = (b.y0.max(0.0), (b.y0 + PERSON_COLUMNS_TOP * h).min(height as f32));
    if xb - xa < 2.0 || yb - ya < 1.0 {
        return *b;
    }
    let step = (xb - xa) / COLUMN_SAMPLES as f32;
    let mut rows = [0usize; ROW_SAMPLES];
    for (j, v) in rows.iter_mut().enumerate() {
        *v = ((ya + (j as f32 + 0.5) * (yb - ya) / ROW_SAMPLES as f32) as usize).min(height - 1);
    }
    let mut count = [0u32; COLUMN_SAMPLES];
    for (i, c) in count.iter_mut().enumerate() {
        let u = ((xa + (i as f32 + 0.5) * step) as usize).min(width - 1);
        for &v in &rows {
            let d = depth_mm[v * width + u];
            *c += u32::from(d > 0 && (f32::from(d) / 1000.0 - d_box).abs() < PERSON_DEPTH_BAND_M);
        }
    }
    let column = |x: f32| (((x - xa) / step).max(0.0) as usize).min(COLUMN_SAMPLES - 1);
    let (ca, cb) = (column(b.x0 + 0.25 * w), column(b.x1 - 0.25 * w));
    // The fullest column of the middle half, the leftmost of equals (deterministic).
    let peak = (ca..=cb.max(ca)).fold(ca, |best, i| if count[i] > count[best] { i } else { best });
    if count[peak] == 0 {
        return *b;
    }
    let least = ((PERSON_COLUMNS_FRACTION * count[peak] as f32).ceil() as u32).max(1);
    let (mut left, mut right) = (peak, peak);
    while left > 0 && count[left - 1] >= least {
        left -= 1;
    }
    while right + 1 < COLUMN_SAMPLES && count[right + 1] >= least {
        right += 1;
    }
    PixelBox::new(xa + left as f32 * step, b.y0, xa + (right + 1) as f32 * step, b.y1, b.score)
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
    fn person_columns_finds_the_person_a_shifted_or_wide_box_holds() {
        // 100x60: a wall at 6 m, person A at 3 m in columns 20..40, person B at 4.5 m in 60..80.
        let (w, h) = (100, 60);
        let mut img = vec![6000u16; w * h];
        for v in 5..55 {
            for u in 20..40 {
                img[v * w + u] = 3000;
            }
            for u in 60..80 {
                img[v * w + u] = 4500;
            }
        }
        let near = |a: f32, b: f32| (a - b).abs() <= 1.0;
        for b in [PixelBox::new(25.0, 5.0, 55.0, 55.0, 0.9), PixelBox::new(10.0, 5.0, 50.0, 55.0, 0.9)] {
            let d = box_depth(&img, w, h, &b).unwrap();
            assert_eq!(d, 3.0);
            let r = person_columns(&img, w, h, &b, d);
            assert!(near(r.x0, 20.0) && near(r.x1, 40.0), "{b:?} -> {r:?}");
            assert_eq!((r.y0, r.y1, r.score), (b.y0, b.y1, b.score));
        }
        // B stands at another depth: a box over A and B keeps to the person at the box's depth.
        let both = PixelBox::new(30.0, 5.0, 70.0, 55.0, 0.9);
        let r = person_columns(&img, w, h, &both, 4.5);
        assert!(near(r.x0, 60.0) && near(r.x1, 80.0), "{r:?}");
        // Nothing in the band, or an invalid box: the box itself.
        let b = PixelBox::new(25.0, 5.0, 55.0, 55.0, 0.9);
        assert_eq!(person_columns(&img, w, h, &b, 9.0), b);
        let bad = PixelBox::new(f32::NAN, 0.0, 1.0, 1.0, 1.0);
        assert!(person_columns(&img, w, h, &bad, 3.0).x0.is_nan());
        assert_eq!(person_columns(&img[..10], w, h, &b, 3.0), b);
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
