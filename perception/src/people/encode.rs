//! Fixed-size network inputs and outputs, shared by onboard inference and training.
//!
//! # Detector
//! Input: the depth image resampled (nearest pixel) to [`DET_W`] x [`DET_H`], depth / [`DEPTH_SCALE_M`],
//! 0 where there is no return. Output: a [`GRID_W`] x [`GRID_H`] grid (one cell per 8 x 8 input
//! pixels), [`DET_CHANNELS`] channels per cell, channel-major (`[channel][row][col]`, as the ONNX
//! model's `[1, 5, 15, 20]` output lies in memory):
//!
//! | channel | meaning | decoded as |
//! | --- | --- | --- |
//! | 0 | person centre in this cell (heatmap), logit | `sigmoid` = score |
//! | 1, 2 | centre offset in the cell, x and y, logits | `(col + sigmoid) * cell` |
//! | 3, 4 | box width and height, log of cell units | `exp * cell` (cell = image size / grid size) |
//!
//! The score map is trained as a heatmap (CenterNet, Zhou et al. 2019): 1 at a person's centre cell,
//! falling off as a Gaussian of the box size around it, so cells near a centre are not taught that
//! they are background. It is decoded by threshold and NMS, not by CenterNet's 3 x 3 peaks: on this
//! 32-pixel grid people in a crowd stand less than a cell apart in the image, and the peak filter
//! lost a third of them (`models/README.md`).
//!
//! The grid has a fixed size, so decoding costs the same in every scene: every cell is scored, at most
//! [`GRID_CELLS`] candidates go through greedy NMS and at most `top_k` (<= 64) come out.
//!
//! # Orientation
//! Input: the box, its columns first fitted to the person at its robust depth
//! ([`super::depth::person_columns`]), resampled to [`ORIENT_W`] x [`ORIENT_H`] relative to that depth
//! and scaled, `clamp((d - d_box) / 0.5 m, -1, 1)`, no return or background = 1. Output: a biternion
//! `(cos, sin)` of the body orientation *relative to the viewing ray* (0 = facing away from the
//! camera, as the ray points), which is what the image shows (Deep-orientation, Lewandowski et al.).

use super::boxes::{nms_in_place, Detections, PixelBox};
use super::depth::{box_depth, person_columns};
use crate::scene::MAX_PEOPLE;

/// Detector input width and height, pixels.
pub const DET_W: usize = 160;
pub const DET_H: usize = 120;
/// Depth divisor of the detector input, m.
pub const DEPTH_SCALE_M: f32 = 8.0;
/// Detector output grid.
pub const GRID_W: usize = 20;
pub const GRID_H: usize = 15;
pub const GRID_CELLS: usize = GRID_W * GRID_H;
pub const DET_CHANNELS: usize = 5;
/// Orientation input width and height, pixels.
pub const ORIENT_W: usize = 32;
pub const ORIENT_H: usize = 64;
/// Depth range of the orientation input around the box depth, m.
pub const ORIENT_DEPTH_RANGE_M: f32 = 0.5;
/// Log-size outputs are clamped to this magnitude before `exp`.
const MAX_LOG_SIZE: f32 = 5.0;

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Resamples a `width x height` depth image (mm) into the detector input. `false` (and `out` zeroed)
/// when the image is smaller than its stated size.
pub fn detector_input(depth_mm: &[u16], width: usize, height: usize, out: &mut [f32; DET_W * DET_H]) -> bool {
    if width == 0 || height == 0 || depth_mm.len() < width * height {
        out.fill(0.0);
        return false;
    }
    for j in 0..DET_H {
        let v = ((2 * j + 1) * height) / (2 * DET_H);
        for i in 0..DET_W {
            let u = ((2 * i + 1) * width) / (2 * DET_W);
            let d = depth_mm[v * width + u];
            out[j * DET_W + i] = f32::from(d) / (1000.0 * DEPTH_SCALE_M);
        }
    }
    true
}

/// Decoding choices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeConfig {
    /// Lowest score kept.
    pub threshold: f32,
    /// Boxes overlapping a better one by more than this IoU are dropped.
    pub nms_iou: f32,
    /// Most boxes returned (at most [`MAX_PEOPLE`]).
    pub top_k: usize,
}

impl Default for DecodeConfig {
    fn default() -> Self {
        Self { threshold: DEFAULT_THRESHOLD, nms_iou: 0.4, top_k: MAX_PEOPLE }
    }
}

/// Lowest score kept by default (chosen on validation scenes, see `models/README.md`).
pub const DEFAULT_THRESHOLD: f32 = 0.5;

/// Decodes the detector's raw output grid into boxes in a `width x height` image. Non-finite cells
/// are skipped (and counted in the return value). Allocates nothing.
pub fn decode_detections(
    raw: &[f32; DET_CHANNELS * GRID_CELLS],
    width: usize,
    height: usize,
    cfg: &DecodeConfig,
    out: &mut Detections,
) -> usize {
    out.clear();
    let (cw, ch) = (width as f32 / GRID_W as f32, height as f32 / GRID_H as f32);
    let mut cand = [PixelBox::default(); GRID_CELLS];
    let (mut n, mut bad) = (0, 0);
    for cell in 0..GRID_CELLS {
        let at = |c: usize| raw[c * GRID_CELLS + cell];
        let vals = [at(0), at(1), at(2), at(3), at(4)];
        if vals.iter().any(|v| !v.is_finite()) {
            bad += 1;
            continue;
        }
        let score = sigmoid(vals[0]);
        if score < cfg.threshold {
            continue;
        }
        let (gx, gy) = ((cell % GRID_W) as f32, (cell / GRID_W) as f32);
        let x = (gx + sigmoid(vals[1])) * cw;
        let y = (gy + sigmoid(vals[2])) * ch;
        let w = vals[3].clamp(-MAX_LOG_SIZE, MAX_LOG_SIZE).exp() * cw;
        let h = vals[4].clamp(-MAX_LOG_SIZE, MAX_LOG_SIZE).exp() * ch;
        let clip = |v: f32, hi: f32| v.clamp(0.0, hi);
        cand[n] = PixelBox::new(
            clip(x - 0.5 * w, width as f32),
            clip(y - 0.5 * h, height as f32),
            clip(x + 0.5 * w, width as f32),
            clip(y + 0.5 * h, height as f32),
            score,
        );
        n += 1;
    }
    let kept = nms_in_place(&mut cand[..n], cfg.nms_iou);
    for b in cand[..kept].iter().take(cfg.top_k.min(MAX_PEOPLE)) {
        out.push(*b);
    }
    bad
}

/// Training targets of the detector for one image (see [`detector_targets`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorTargets {
    /// The heatmap: 1 at a person's centre cell, elsewhere the largest of the people's Gaussians
    /// (standard deviation a sixth of the box size per axis, at least half a cell).
    pub objectness: [f32; GRID_CELLS],
    /// Weight of each cell in the objectness loss: 1, or 0 around ignored people's centres.
    pub objectness_weight: [f32; GRID_CELLS],
    /// Channels 1-4 targets (offset x, offset y in [0, 1]; log width, log height), channel-major.
    pub boxes: [f32; 4 * GRID_CELLS],
    /// 1 at a person's centre cell, where `boxes` holds a target (the heatmap's positives).
    pub box_mask: [f32; GRID_CELLS],
}

/// Encodes ground-truth boxes for a `width x height` image: `people` are learnt, `ignored` (e.g.
/// mostly hidden) people neither count as positives nor as background. When two people share a
/// cell the larger box (the nearer person) wins.
pub fn detector_targets(
    people: &[PixelBox],
    ignored: &[PixelBox],
    width: usize,
    height: usize,
) -> DetectorTargets {
    let mut t = DetectorTargets {
        objectness: [0.0; GRID_CELLS],
        objectness_weight: [1.0; GRID_CELLS],
        boxes: [0.0; 4 * GRID_CELLS],
        box_mask: [0.0; GRID_CELLS],
    };
    let (cw, ch) = (width as f32 / GRID_W as f32, height as f32 / GRID_H as f32);
    let cell_of = |b: &PixelBox| {
        let (x, y) = b.centre();
        let gx = ((x / cw).floor() as i64).clamp(0, GRID_W as i64 - 1) as usize;
        let gy = ((y / ch).floor() as i64).clamp(0, GRID_H as i64 - 1) as usize;
        (gx, gy)
    };
    let valid = |b: &&PixelBox| b.is_valid() && b.area() > 0.0;
    let mut area = [0.0f32; GRID_CELLS];
    for b in people.iter().filter(valid) {
        let (gx, gy) = cell_of(b);
        let cell = gy * GRID_W + gx;
        if b.area() <= area[cell] {
            continue;
        }
        area[cell] = b.area();
        let (x, y) = b.centre();
        t.objectness[cell] = 1.0;
        t.box_mask[cell] = 1.0;
        t.boxes[cell] = (x / cw - gx as f32).clamp(0.0, 1.0);
        t.boxes[GRID_CELLS + cell] = (y / ch - gy as f32).clamp(0.0, 1.0);
        t.boxes[2 * GRID_CELLS + cell] = (b.width() / cw).max(1e-3).ln();
        t.boxes[3 * GRID_CELLS + cell] = (b.height() / ch).max(1e-3).ln();
    }
    // The heatmap around each centre (CenterNet's Gaussian); the centres themselves stay exactly 1.
    for b in people.iter().filter(valid) {
        let (gx, gy) = cell_of(b);
        let sx = (b.width() / cw / 6.0).max(0.5);
        let sy = (b.height() / ch / 6.0).max(0.5);
        for cell in 0..GRID_CELLS {
            let dx = (cell % GRID_W) as f32 - gx as f32;
            let dy = (cell / GRID_W) as f32 - gy as f32;
            let g = (-(dx * dx) / (2.0 * sx * sx) - (dy * dy) / (2.0 * sy * sy)).exp();
            t.objectness[cell] = t.objectness[cell].max(g);
        }
    }
    // A mostly hidden person is neither a person nor background, around its centre.
    for b in ignored.iter().filter(|b| b.is_valid()) {
        let (gx, gy) = cell_of(b);
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                let (x, y) = (gx as i64 + dx, gy as i64 + dy);
                if (0..GRID_W as i64).contains(&x) && (0..GRID_H as i64).contains(&y) {
                    let cell = (y as usize) * GRID_W + x as usize;
                    if t.box_mask[cell] == 0.0 {
                        t.objectness_weight[cell] = 0.0;
                    }
                }
            }
        }
    }
    t
}

/// Resamples box `b` of a depth image, its columns fitted to the person ([`person_columns`]), into
/// the orientation input; returns the box depth (m) it is relative to, or `None` (and `out`
/// untouched) when the box has no valid depth.
pub fn orientation_input(
    depth_mm: &[u16],
    width: usize,
    height: usize,
    b: &PixelBox,
    out: &mut [f32; ORIENT_W * ORIENT_H],
) -> Option<f32> {
    let d_box = box_depth(depth_mm, width, height, b)?;
    let b = &person_columns(depth_mm, width, height, b, d_box);
    let (x0, y0) = (b.x0.max(0.0), b.y0.max(0.0));
    let (bw, bh) = ((b.x1.min(width as f32) - x0).max(1.0), (b.y1.min(height as f32) - y0).max(1.0));
    for j in 0..ORIENT_H {
        let v = ((y0 + (j as f32 + 0.5) * bh / ORIENT_H as f32) as usize).min(height - 1);
        for i in 0..ORIENT_W {
            let u = ((x0 + (i as f32 + 0.5) * bw / ORIENT_W as f32) as usize).min(width - 1);
            let d = depth_mm[v * width + u];
            out[j * ORIENT_W + i] = if d == 0 {
                1.0
            } else {
                ((f32::from(d) / 1000.0 - d_box) / ORIENT_DEPTH_RANGE_M).clamp(-1.0, 1.0)
            };
        }
    }
    Some(d_box)
}

/// World body orientation from the network's biternion `(c, s)` and the viewing ray's bearing;
/// `None` for a degenerate or non-finite output.
pub fn orientation_from_biternion(c: f32, s: f32, bearing: f32) -> Option<f32> {
    if !(c.is_finite() && s.is_finite()) || c.hypot(s) < 1e-6 {
        return None;
    }
    Some(crate::scene::wrap_angle(s.atan2(c) + bearing))
}

/// The orientation target for a person facing `theta` seen along `bearing`: `(cos, sin)` of the
/// relative angle.
pub fn orientation_target(theta: f32, bearing: f32) -> (f32, f32) {
    let rel = theta - bearing;
    (rel.cos(), rel.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_decode_back_to_the_boxes() {
        let gt =
            [PixelBox::new(100.0, 50.0, 180.0, 300.0, 1.0), PixelBox::new(400.0, 120.0, 440.0, 240.0, 1.0)];
        let t = detector_targets(&gt, &[], 640, 480);
        // Turn targets into logits: objectness +-10, offsets logit(p), sizes as they are.
        let mut raw = [0.0f32; DET_CHANNELS * GRID_CELLS];
        let logit = |p: f32| (p.clamp(1e-6, 1.0 - 1e-6) / (1.0 - p.clamp(1e-6, 1.0 - 1e-6))).ln();
        for cell in 0..GRID_CELLS {
            raw[cell] = if t.objectness[cell] == 1.0 { 10.0 } else { -10.0 };
            raw[GRID_CELLS + cell] = logit(t.boxes[cell]);
            raw[2 * GRID_CELLS + cell] = logit(t.boxes[GRID_CELLS + cell]);
            raw[3 * GRID_CELLS + cell] = t.boxes[2 * GRID_CELLS + cell];
            raw[4 * GRID_CELLS + cell] = t.boxes[3 * GRID_CELLS + cell];
        }
        let mut d = Detections::default();
        assert_eq!(decode_detections(&raw, 640, 480, &DecodeConfig::default(), &mut d), 0);
        assert_eq!(d.len(), 2);
        for g in &gt {
            assert!(d.as_slice().iter().any(|b| b.iou(g) > 0.99), "{g:?} in {:?}", d.as_slice());
        }
        assert_eq!(t.objectness.iter().filter(|&&v| v == 1.0).count(), 2, "one centre each");
        assert_eq!(t.box_mask.iter().sum::<f32>(), 2.0);
        // Around a centre the heatmap falls off but stays above 0.
        let centre = t.box_mask.iter().position(|&m| m == 1.0).unwrap();
        assert!((0.05..1.0).contains(&t.objectness[centre + 1]), "{}", t.objectness[centre + 1]);
        assert!(t.objectness_weight.iter().all(|&w| w == 1.0));
    }

    #[test]
    fn ignored_people_are_neither_people_nor_background() {
        let hidden = PixelBox::new(300.0, 100.0, 340.0, 300.0, 1.0);
        let t = detector_targets(&[], &[hidden], 640, 480);
        assert_eq!(t.objectness_weight.iter().filter(|&&w| w == 0.0).count(), 9);
        assert!(t.objectness.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn non_finite_cells_are_skipped_and_counted() {
        let mut raw = [-10.0f32; DET_CHANNELS * GRID_CELLS];
        raw[3] = f32::NAN;
        raw[GRID_CELLS + 7] = f32::INFINITY;
        let mut d = Detections::default();
        assert_eq!(decode_detections(&raw, 640, 480, &DecodeConfig::default(), &mut d), 2);
        assert!(d.is_empty());
    }

    #[test]
    fn the_detector_input_is_a_scaled_nearest_resample() {
        let (w, h) = (640, 480);
        let img: Vec<u16> = (0..w * h).map(|k| ((k % w) * 10) as u16).collect();
        let mut out = [0.0; DET_W * DET_H];
        assert!(detector_input(&img, w, h, &mut out));
        // Column i samples pixel 4 i + 2.
        assert!((out[5] - (22.0 * 10.0) / 8000.0).abs() < 1e-6);
        assert!(!detector_input(&img[..100], w, h, &mut out));
    }

    #[test]
    fn orientation_round_trip() {
        for theta in [-3.0f32, -1.0, 0.0, 0.5, 3.1] {
            let (c, s) = orientation_target(theta, 0.7);
            let back = orientation_from_biternion(c, s, 0.7).unwrap();
            assert!(crate::scene::wrap_angle(back - theta).abs() < 1e-5);
        }
        assert_eq!(orientation_from_biternion(0.0, 0.0, 0.0), None);
        assert_eq!(orientation_from_biternion(f32::NAN, 1.0, 0.0), None);
    }
}
