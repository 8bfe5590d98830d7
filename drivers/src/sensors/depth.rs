//! A pinhole depth camera on the robot's head, by default an Xtion-class sensor as on the thesis's
//! HSR-B: 640x480, about 58 x 45 degrees, 1.2 m above the floor, no tilt. Each pixel holds the depth
//! along the optical axis in millimetres (0 = no return: out of range, nothing hit or dropped). The
//! renderer also keeps, per pixel, which person it saw (the ground truth detectors train on).
//!
//! Noise follows the axial model measured for structured-light sensors by Nguyen, Izadi and Lovell
//! (3DIMPVT 2012): sigma(z) = 1.2 mm + 1.9 mm (z - 0.4 m)^2 / m^2, plus random pixel dropouts.
//!
//! Rendering casts one ray per pixel: against the hall and the floor for every pixel, against a
//! person only inside the image box its bounding cylinder projects to. Ray directions are computed
//! once at construction with unit optical-axis component, so the ray parameter *is* the depth.
//!
//! [`DepthCamera::render`] gives the same image, bit for bit, as the straightforward ray caster
//! [`DepthCamera::render_reference`] (what the shipped detector and orientation networks were
//! trained on), in a fraction of the time: it tests each body part only inside the image box of that
//! part, with the origin's share of every ray test worked out once per frame, and for a level
//! camera it works out the walls and a prism's side wall per column and the floor per row. Its
//! noise pass takes the same draws from the generator (read ahead in bulk, the normal sampler's
//! first step done inline from bounds read off the sampler) and does the per-pixel arithmetic
//! apart from them, several pixels per instruction. Every depth it keeps is computed
//! by the same operations in the same order as the reference, so the speed-up changes no bit
//! (`drivers/tests/render_parity.rs` checks many seeded scenes).

use super::body::{
    PartBound, PartRays, PrismFromOrigin, SphereFromOrigin, PERSON_BOUND_RADIUS_M, PERSON_HEIGHT_M,
};
use super::{SensorConfigError, SensorScene, WALL_HEIGHT_M};
use glam::{Vec2, Vec3};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use sang_perception::people::{CameraModel, Pose2};
use sang_perception::MAX_PEOPLE;

/// The depth camera: its pinhole model and mounting (shared with perception's projection, so the
/// renderer and the detector agree on geometry) and its defects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthCameraConfig {
    pub camera: CameraModel,
    /// Closest and farthest depth reported, m.
    pub range_min_m: f32,
    pub range_max_m: f32,
    /// Scale of the axial noise model (1 = the published model, 0 = none).
    pub noise_scale: f32,
    /// Probability that a pixel returns nothing.
    pub dropout: f32,
}

impl Default for DepthCameraConfig {
    fn default() -> Self {
        Self {
            camera: CameraModel::default(),
            range_min_m: 0.4,
            range_max_m: 8.0,
            noise_scale: 1.0,
            dropout: 0.005,
        }
    }
}

impl DepthCameraConfig {
    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        let bad = |m: String| Err(SensorConfigError(m));
        let c = &self.camera;
        if c.width == 0 || c.height == 0 || c.width > 4096 || c.height > 4096 {
            return bad(format!("image {}x{} outside 1..=4096", c.width, c.height));
        }
        let v = [
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.mount_height_m,
            c.mount_x_m,
            c.tilt_rad,
            self.range_min_m,
            self.range_max_m,
            self.noise_scale,
            self.dropout,
        ];
        if v.iter().any(|x| !x.is_finite()) {
            return bad(format!("non-finite value in {self:?}"));
        }
        if !(c.fx > 0.0 && c.fy > 0.0 && c.mount_height_m > 0.0) {
            return bad(format!("need positive focal lengths and mount height: {self:?}"));
        }
        if !(self.range_min_m > 0.0 && self.range_max_m > self.range_min_m && self.range_max_m < 65.0) {
            return bad(format!("need 0 < range_min < range_max < 65 m (u16 millimetres): {self:?}"));
        }
        if !(c.tilt_rad.abs() < 1.2 && self.noise_scale >= 0.0 && (0.0..=1.0).contains(&self.dropout)) {
            return bad(format!("need |tilt| < 1.2 rad, noise_scale >= 0, dropout in [0, 1]: {self:?}"));
        }
        Ok(())
    }
}

/// How one person appears in the last rendered image (pixel boxes are `u0, v0, u1, v1`, ends
/// exclusive; empty when `pixels == 0`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PersonView {
    /// Box of the pixels the person's body covers, ignoring other people (the amodal box).
    pub full_box: [u16; 4],
    /// Pixels the body covers, ignoring other people.
    pub full_pixels: u32,
    /// Box of the pixels where the person is the nearest thing.
    pub visible_box: [u16; 4],
    /// Pixels where the person is the nearest thing.
    pub visible_pixels: u32,
}

impl PersonView {
    /// Fraction of the person's pixels not hidden by other people (0 when out of view).
    pub fn visible_fraction(&self) -> f32 {
        if self.full_pixels == 0 {
            0.0
        } else {
            self.visible_pixels as f32 / self.full_pixels as f32
        }
    }
}

/// `y.round().clamp(1.0, 65535.0) as u16` (the reference's millimetres) in operations the compiler
/// can run several pixels per instruction with: no libm call (the baseline x86-64 target has no
/// SSE4.1 `roundss`) and no float-to-integer cast (the saturating casts take a branchy scalar path
/// there). Clamping first changes nothing (rounding and clamping to integers are both monotone);
/// within [1, 65535] adding 2^23 rounds exactly to the nearest (even) integer, one less where that
/// rounded up is the truncation, the fraction `y - trunc(y)` is exact, and the bits of `2^23 + r`
/// end in the integer `r`. A NaN gives some value, which the caller does not keep.
#[inline]
fn millimetres(y: f32) -> u16 {
    const TWO_23: f32 = 8_388_608.0;
    let y = y.clamp(1.0, f32::from(u16::MAX));
    let even = (y + TWO_23) - TWO_23;
    let trunc = even - f32::from(u8::from(even > y));
    let r = trunc + f32::from(u8::from(y - trunc >= 0.5));
    (r + TWO_23).to_bits() as u16
}

fn grow(b: &mut [u16; 4], empty: bool, u: usize, v: usize) {
    let (u, v) = (u as u16, v as u16);
    if empty {
        *b = [u, v, u + 1, v + 1];
    } else {
        *b = [b[0].min(u), b[1].min(v), b[2].max(u + 1), b[3].max(v + 1)];
    }
}

/// Pixels the noise pass does at a time: their draws first (a sequential walk through the
/// generator's stream), then their arithmetic (free of it, so several pixels per instruction).
const NOISE_CHUNK: usize = 2048;
/// Words of the generator's stream read ahead for a chunk: three a pixel (a dropout draw and the
/// 64 bits of a normal draw) and room for the normal sampler's rare rejections.
const NOISE_WORDS: usize = 3 * NOISE_CHUNK + 256;

/// The noise generator's stream with its next words read ahead in bulk. It hands out the words
/// the generator would, in the same order (past the read-ahead, straight from the generator), so
/// draws from it are the generator's draws, bit for bit.
struct ReadAhead<'a> {
    words: &'a [u32],
    at: usize,
    rng: &'a mut ChaCha8Rng,
}

impl ReadAhead<'_> {
    /// A [`StandardNormal`] sample: its draw taken here when the sampler would take it at once.
    #[inline]
    fn normal(&mut self, fast: &NormalFastPath) -> f32 {
        if let Some(&[lo, hi]) = self.words.get(self.at..self.at + 2) {
            let bits = (u64::from(hi) << 32) | u64::from(lo);
            let (i, m) = (usize::from(bits as u8), bits >> 12);
            if m.abs_diff(HALF) < fast.bound[i] {
                self.at += 2;
                // The sampler's uniform in [-1, 1) (the bits as a mantissa of [2, 4), less 3).
                return ((f64::from_bits(m | (1024 << 52)) - 3.0) * fast.width[i]) as f32;
            }
        }
        StandardNormal.sample(self)
    }
}

impl RngCore for ReadAhead<'_> {
    #[inline]
    fn next_u32(&mut self) -> u32 {
        match self.words.get(self.at) {
            Some(&w) => {
                self.at += 1;
                w
            }
            None => self.rng.next_u32(),
        }
    }

    #[inline]
    fn next_u64(&mut self) -> u64 {
        // Low word first, as the generator's block buffer composes them.
        let lo = self.next_u32();
        (u64::from(self.next_u32()) << 32) | u64::from(lo)
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        rand::rand_core::impls::fill_bytes_via_next(self, dst);
    }
}

/// The first step of `rand_distr`'s ziggurat sampler for [`StandardNormal`], read off the sampler
/// itself: per layer `i` (a draw's low 8 bits), the bound below which its uniform `u` (from the
/// draw's top 52 bits) is taken as it is, and the layer's width `x_i` the sample is `u * x_i`. The
/// noise pass takes those draws (nearly all) without the sampler's generic path; the others go
/// through the sampler, so every sample is the sampler's, bit for bit.
#[derive(Debug, Clone)]
struct NormalFastPath {
    /// Per layer: draws with `|m - 2^51| < bound` (m the top 52 bits) are taken as they are.
    bound: [u64; 256],
    width: [f64; 256],
}

/// A generator for probing the sampler: its first 64-bit draw is `first`, every later one a draw
/// the sampler takes at once (layer 1, u = 0), and it counts its draws.
struct Probe {
    first: u64,
    draws: u32,
}

impl RngCore for Probe {
    fn next_u32(&mut self) -> u32 {
        self.next_u64() as u32
    }

    fn next_u64(&mut self) -> u64 {
        self.draws += 1;
        if self.draws == 1 {
            self.first
        } else {
            (HALF << 12) | 1
        }
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        rand::rand_core::impls::fill_bytes_via_next(self, dst);
    }
}

/// 2^51: the top 52 bits of a draw whose uniform is 0.
const HALF: u64 = 1 << 51;

impl NormalFastPath {
    fn new() -> Self {
        // The sample of one draw, if the sampler took it at once.
        let at_once = |i: usize, d: u64| {
            let mut p = Probe { first: ((HALF + d) << 12) | i as u64, draws: 0 };
            let x: f64 = StandardNormal.sample(&mut p);
            (p.draws == 1).then_some(x)
        };
        let mut fast = Self { bound: [0; 256], width: [0.0; 256] };
        for i in 0..256 {
            // |u x_i| grows with |u|, so the draws taken at once are those with |m - 2^51| below
            // a bound: the first d in 0..2^51 not taken (m = 2^51 + d, u = d / 2^51).
            let (mut lo, mut hi) = (0, HALF);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if at_once(i, mid).is_some() {
                    lo = mid + 1;
                } else {
                    hi = mid;
                }
            }
            fast.bound[i] = lo;
            // u = 2^-51 (d = 1) scales x_i exactly; a layer that takes only u = 0 needs no width.
            fast.width[i] = at_once(i, 1).map_or(0.0, |x| x * HALF as f64);
        }
        fast
    }
}

/// Image box `(u0, v0, u1, v1)`, ends exclusive.
type PixelBox = (usize, usize, usize, usize);

/// One row's share: the vertical ray component and the floor distance (when the rays go down).
#[derive(Debug, Clone, Copy, Default)]
struct RowStatic {
    dz: f32,
    t_floor: f32,
    floor: bool,
}

/// What a body part's rays need: the camera's rays, the heading's cosine and sine, and the box
/// (`within`) the per-person hit buffer covers, row-major.
struct Cast<'a> {
    rays: &'a [Vec3],
    width: usize,
    within: PixelBox,
    c: f32,
    s: f32,
    /// For a level camera: the turned rays as columns' `dx`, `dy` and rows' `dz` (bit-identical to
    /// turning each pixel's ray), for the row kernels.
    separable: Option<(&'a [f32], &'a [f32], &'a [RowStatic])>,
}

impl Cast<'_> {
    /// Keeps in `body_t` the nearest of its value and `part`'s hit of every pixel ray in box `b`:
    /// for a level camera [`PartRays::hit_columns`] once for the box's columns (into `cols`, three
    /// values a column) and [`PartRays::hit_row`] a row at a time, [`PartRays::hit`] ray by ray
    /// otherwise.
    #[inline(always)]
    fn part(&self, body_t: &mut [f32], cols: &mut [f32], b: PixelBox, part: &impl PartRays) {
        let (c, s, ub) = (self.c, self.s, self.within);
        let uw = ub.2 - ub.0;
        if let Some((dx, dy, rows)) = self.separable {
            let n = b.2 - b.0;
            let (c0, rest) = cols.split_at_mut(n);
            let (c1, c2) = rest.split_at_mut(n);
            let c2 = &mut c2[..n];
            part.hit_columns(&dx[b.0..b.2], &dy[b.0..b.2], [&mut *c0, &mut *c1, &mut *c2]);
            for (v, row) in rows.iter().enumerate().take(b.3).skip(b.1) {
                let ts = &mut body_t[(v - ub.1) * uw + (b.0 - ub.0)..][..n];
                part.hit_row([c0, c1, c2], row.dz, ts);
            }
            return;
        }
        for v in b.1..b.3 {
            let rays = &self.rays[v * self.width + b.0..v * self.width + b.2];
            let ts = &mut body_t[(v - ub.1) * uw + (b.0 - ub.0)..][..b.2 - b.0];
            for (t_best, r) in ts.iter_mut().zip(rays) {
                let d = Vec3::new(c * r.x - s * r.y, s * r.x + c * r.y, r.z);
                if let Some(t) = part.hit(d) {
                    if t < *t_best {
                        *t_best = t;
                    }
                }
            }
        }
    }
}

/// The camera with its buffers. Built once; [`DepthCamera::render`] allocates nothing.
#[derive(Debug, Clone)]
pub struct DepthCamera {
    cfg: DepthCameraConfig,
    /// Per-pixel ray direction in the robot's frame (x ahead, y left, z up), optical component 1.
    rays: Box<[Vec3]>,
    /// Every column's rays share their x and y components (bit for bit) and every row's their z:
    /// true for a level camera, which lets the static pass work per column and row.
    separable: bool,
    /// Per column for a level camera: the turned ray's `dx` and `dy` (also for the body parts' row
    /// kernels), and the distances to the one x wall and the one y wall its rays can reach (NaN
    /// where the rays miss that wall's horizontal extent).
    col_dx: Box<[f32]>,
    col_dy: Box<[f32]>,
    col_tx: Box<[f32]>,
    col_ty: Box<[f32]>,
    rows: Box<[RowStatic]>,
    depth_mm: Box<[u16]>,
    person: Box<[u8]>,
    zbuf: Box<[f32]>,
    zstatic: Box<[f32]>,
    /// Pose and hall (as bits) `zstatic` was rendered for; `None` after a reference render.
    static_for: Option<[u32; 7]>,
    /// One person's nearest hit per pixel of its box, before it is merged into `zbuf`.
    body_t: Box<[f32]>,
    /// A body part's per-column values for its row kernel (three a column).
    part_cols: Box<[f32]>,
    views: [PersonView; MAX_PEOPLE],
    view_count: usize,
    rng: ChaCha8Rng,
    /// The noise pass's read-ahead of the generator's stream, and a chunk's normal draws (NaN for a
    /// dropout).
    noise_words: Box<[u32]>,
    noise_draws: Box<[f32]>,
    /// The normal sampler's first step, read off it at construction.
    normal: Box<NormalFastPath>,
    pose: Pose2,
}

impl DepthCamera {
    /// A camera with `cfg`, its noise seeded by `seed`.
    pub fn new(cfg: DepthCameraConfig, seed: u64) -> Result<Self, SensorConfigError> {
        cfg.validate()?;
        let cam = cfg.camera;
        let n = cam.width * cam.height;
        let mut rays = Vec::with_capacity(n);
        for v in 0..cam.height {
            for u in 0..cam.width {
                rays.push(cam.ray(u as f32 + 0.5, v as f32 + 0.5));
            }
        }
        let (w, h) = (cam.width, cam.height);
        let same = |a: f32, b: f32| a.to_bits() == b.to_bits();
        let separable = (0..n).all(|k| {
            let (r, col, row) = (rays[k], rays[k % w], rays[k / w * w]);
            same(r.x, col.x) && same(r.y, col.y) && same(r.z, row.z)
        });
        Ok(Self {
            cfg,
            rays: rays.into_boxed_slice(),
            separable,
            col_tx: vec![0.0; w].into_boxed_slice(),
            col_ty: vec![0.0; w].into_boxed_slice(),
            col_dx: vec![0.0; w].into_boxed_slice(),
            col_dy: vec![0.0; w].into_boxed_slice(),
            rows: vec![RowStatic::default(); h].into_boxed_slice(),
            depth_mm: vec![0; n].into_boxed_slice(),
            person: vec![0; n].into_boxed_slice(),
            zbuf: vec![f32::INFINITY; n].into_boxed_slice(),
            zstatic: vec![f32::INFINITY; n].into_boxed_slice(),
            static_for: None,
            body_t: vec![f32::INFINITY; n].into_boxed_slice(),
            part_cols: vec![0.0; 3 * w].into_boxed_slice(),
            views: [PersonView::default(); MAX_PEOPLE],
            view_count: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise_words: vec![0; NOISE_WORDS].into_boxed_slice(),
            noise_draws: vec![0.0; NOISE_CHUNK].into_boxed_slice(),
            normal: Box::new(NormalFastPath::new()),
            pose: Pose2::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DepthCameraConfig {
        &self.cfg
    }

    /// Depth in mm, row-major (`width * height`), 0 = no return.
    pub fn depth_mm(&self) -> &[u16] {
        &self.depth_mm
    }

    /// Per pixel: 0 for no person, `i + 1` for the scene's person `i` (ground truth, before
    /// dropouts).
    pub fn person_mask(&self) -> &[u8] {
        &self.person
    }

    /// How each of the scene's people appears in the last render (parallel to the scene's people).
    pub fn views(&self) -> &[PersonView] {
        &self.views[..self.view_count]
    }

    /// Projects the world point `p` as seen at the last render's pose: continuous pixel
    /// coordinates and depth, or `None` when it lies behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32, f32)> {
        self.cfg.camera.project(self.pose, p)
    }

    /// Image box `(u0, v0, u1, v1)` (exclusive ends) holding person `centre`'s bounding cylinder.
    fn person_box(&self, centre: glam::Vec2) -> Option<(usize, usize, usize, usize)> {
        let (w, h) = (self.cfg.camera.width as f32, self.cfg.camera.height as f32);
        let r = PERSON_BOUND_RADIUS_M;
        let (mut u0, mut v0, mut u1, mut v1) =
            (f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
        let mut behind = 0;
        for (dx, dy, z) in [(-r, -r, 0.0), (r, -r, 0.0), (-r, r, 0.0), (r, r, 0.0)]
            .into_iter()
            .flat_map(|(dx, dy, _)| [(dx, dy, 0.0), (dx, dy, PERSON_HEIGHT_M + 0.05)])
        {
            match self.project(Vec3::new(centre.x + dx, centre.y + dy, z)) {
                Some((u, v, _)) => {
                    u0 = u0.min(u);
                    u1 = u1.max(u);
                    v0 = v0.min(v);
                    v1 = v1.max(v);
                }
                None => behind += 1,
            }
        }
        if behind == 8 {
            return None;
        }
        if behind > 0 {
            // Straddles the camera plane: the projection is unbounded, take the whole image.
            return Some((0, 0, self.cfg.camera.width, self.cfg.camera.height));
        }
        let clamp = |x: f32, hi: f32| x.clamp(0.0, hi) as usize;
        let b = (
            clamp(u0.floor() - 1.0, w),
            clamp(v0.floor() - 1.0, h),
            clamp(u1.ceil() + 1.0, w),
            clamp(v1.ceil() + 1.0, h),
        );
        (b.0 < b.2 && b.1 < b.3).then_some(b)
    }

    /// Renders `scene` from `pose`. Allocates nothing. The result is bit-identical to
    /// [`Self::render_reference`]'s (depth, person mask, views and the noise generator's state).
    pub fn render(&mut self, scene: &SensorScene, pose: Pose2) {
        self.pose = pose;
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        let o = self.cfg.camera.origin(pose);
        let hall = scene.hall();
        let key = [
            pose.x.to_bits(),
            pose.y.to_bits(),
            pose.heading.to_bits(),
            hall[0].to_bits(),
            hall[1].to_bits(),
            hall[2].to_bits(),
            hall[3].to_bits(),
        ];
        if self.static_for != Some(key) {
            self.render_static(scene, o, c, s);
            self.static_for = Some(key);
        }
        self.zbuf.copy_from_slice(&self.zstatic);
        self.person.fill(0);
        self.view_count = scene.bodies().len().min(MAX_PEOPLE);
        for (i, (body, centre)) in scene.bodies().iter().zip(scene.centres()).enumerate().take(MAX_PEOPLE) {
            self.views[i] = match self.person_box(*centre) {
                Some(b) => self.render_body(i, body, b, o, c, s),
                None => PersonView::default(),
            };
        }
        self.finish_views();
        self.add_noise();
    }

    /// The hall and floor hit of every pixel into `zstatic`.
    fn render_static(&mut self, scene: &SensorScene, o: Vec3, c: f32, s: f32) {
        let turn = |r: Vec3| Vec3::new(c * r.x - s * r.y, s * r.x + c * r.y, r.z);
        let [x0, y0, x1, y1] = scene.hall();
        let width = self.cfg.camera.width;
        if self.separable {
            for ((dx, dy), r) in self.col_dx.iter_mut().zip(self.col_dy.iter_mut()).zip(self.rays.iter()) {
                let d = turn(*r);
                (*dx, *dy) = (d.x, d.y);
            }
            for (row, r) in self.rows.iter_mut().zip(self.rays.iter().step_by(width)) {
                let dz = r.z;
                let t_floor = -o.z / dz;
                *row = RowStatic { dz, t_floor, floor: dz < -1e-12 && t_floor > 0.0 };
            }
        }
        let inside = x0 < o.x && o.x < x1 && y0 < o.y && o.y < y1;
        if !(self.separable && inside) {
            for (zs, r) in self.zstatic.iter_mut().zip(self.rays.iter()) {
                *zs = scene.hit_static(o, turn(*r), 0.0).unwrap_or(f32::INFINITY);
            }
            return;
        }
        // From inside the hall a ray can leave only through the x wall and the y wall it heads for:
        // the other two give t <= 0, which `hit_static` rejects. Each remaining candidate below is
        // `hit_static`'s arithmetic on the same operands (a column's rays share dx and dy, a row's dz).
        let cols = self.col_dx.iter().zip(self.col_dy.iter());
        for ((tx, ty), (&dx, &dy)) in self.col_tx.iter_mut().zip(self.col_ty.iter_mut()).zip(cols) {
            let wall = |bound: f32, oa: f32, da: f32, ob: f32, db: f32, lo: f32, hi: f32| {
                if da.abs() > 1e-12 {
                    let t = (bound - oa) / da;
                    if t > 0.0 && (lo..=hi).contains(&(ob + db * t)) {
                        return t;
                    }
                }
                f32::NAN
            };
            *tx = wall(if dx > 0.0 { x1 } else { x0 }, o.x, dx, o.y, dy, y0, y1);
            *ty = wall(if dy > 0.0 { y1 } else { y0 }, o.y, dy, o.x, dx, x0, x1);
        }
        for (zrow, row) in self.zstatic.chunks_exact_mut(width).zip(self.rows.iter()) {
            let cols =
                self.col_tx.iter().zip(self.col_ty.iter()).zip(self.col_dx.iter().zip(self.col_dy.iter()));
            // Without branches, so the compiler can run several pixels per instruction; a NaN wall
            // distance makes its height NaN, which the test rejects.
            let on_wall = |t: f32| {
                let z = o.z + row.dz * t;
                (0.0..=WALL_HEIGHT_M).contains(&z)
            };
            let walls = |tx: f32, ty: f32| {
                let best = if on_wall(tx) { tx } else { f32::INFINITY };
                if on_wall(ty) & (ty < best) {
                    ty
                } else {
                    best
                }
            };
            if row.floor {
                let t = row.t_floor;
                for (zs, ((&tx, &ty), (&dx, &dy))) in zrow.iter_mut().zip(cols) {
                    let best = walls(tx, ty);
                    let (px, py) = (o.x + dx * t, o.y + dy * t);
                    let on_floor = (x0 <= px) & (px <= x1) & (y0 <= py) & (py <= y1);
                    *zs = if on_floor & (t < best) { t } else { best };
                }
            } else {
                for (zs, ((&tx, &ty), _)) in zrow.iter_mut().zip(cols) {
                    *zs = walls(tx, ty);
                }
            }
        }
    }

    /// Image box of a part's bounding column, padded a pixel and cut to `within`; all of `within`
    /// when part of the column lies behind the camera (the projection is then unbounded). The
    /// column is bounded by the square prism around it turned to face the camera, whose corners'
    /// images bound the part's (a convex body in front of the camera projects inside the hull of
    /// its corners' images).
    fn part_box(&self, b: PartBound, o: Vec3, within: PixelBox) -> Option<PixelBox> {
        let ahead = (b.centre - o.truncate()).normalize_or_zero();
        if ahead == Vec2::ZERO {
            return Some(within);
        }
        let (a, side) = (ahead * b.radius, ahead.perp() * b.radius);
        let (mut u0, mut v0, mut u1, mut v1) =
            (f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
        for k in 0..8 {
            let xy = b.centre + if k & 1 == 0 { a } else { -a } + if k & 2 == 0 { side } else { -side };
            let p = xy.extend(if k & 4 == 0 { b.z.0 } else { b.z.1 });
            let Some((u, v, _)) = self.project(p) else { return Some(within) };
            (u0, u1, v0, v1) = (u0.min(u), u1.max(u), v0.min(v), v1.max(v));
        }
        // A pixel's ray goes through its centre (u + 0.5): a pixel of margin on each side is half a
        // pixel more than needed, and dwarfs any rounding in the projection (a pixel is 1.7 mrad).
        let cut = |x: f32, lo: usize, hi: usize| (x.max(0.0) as usize).clamp(lo, hi);
        let b = (
            cut(u0.floor() - 1.0, within.0, within.2),
            cut(v0.floor() - 1.0, within.1, within.3),
            cut(u1.ceil() + 1.0, within.0, within.2),
            cut(v1.ceil() + 1.0, within.1, within.3),
        );
        (b.0 < b.2 && b.1 < b.3).then_some(b)
    }

    /// Person `i`'s body inside its box `pb`: its nearest hit per pixel (each part tested only in
    /// its own image box; the minimum over parts is what `Body::hit` returns), merged into `zbuf`
    /// and the mask as [`Self::render_reference`] does.
    fn render_body(
        &mut self,
        i: usize,
        body: &super::Body,
        pb: PixelBox,
        o: Vec3,
        c: f32,
        s: f32,
    ) -> PersonView {
        let mut boxes: [Option<PixelBox>; 10] = [None; 10];
        for (b, p) in boxes.iter_mut().zip(&body.prisms) {
            *b = self.part_box(p.bound(), o, pb);
        }
        for (b, sp) in boxes[8..].iter_mut().zip(&body.spheres) {
            *b = self.part_box(sp.bound(), o, pb);
        }
        let mut view = PersonView::default();
        let Some(ub) = boxes
            .iter()
            .flatten()
            .copied()
            .reduce(|a, b| (a.0.min(b.0), a.1.min(b.1), a.2.max(b.2), a.3.max(b.3)))
        else {
            return view;
        };
        let width = self.cfg.camera.width;
        let uw = ub.2 - ub.0;
        for row in self.body_t.chunks_exact_mut(uw).take(ub.3 - ub.1) {
            row.fill(f32::INFINITY);
        }
        let separable = self.separable.then_some((&*self.col_dx, &*self.col_dy, &*self.rows));
        let cast = Cast { rays: &self.rays, width, within: ub, c, s, separable };
        for (b, p) in boxes.iter().zip(&body.prisms) {
            if let Some(b) = *b {
                cast.part(&mut self.body_t, &mut self.part_cols, b, &PrismFromOrigin::new(p, o));
            }
        }
        for (b, sp) in boxes[8..].iter().zip(&body.spheres) {
            if let Some(b) = *b {
                cast.part(&mut self.body_t, &mut self.part_cols, b, &SphereFromOrigin::new(sp, o));
            }
        }
        let label = (i + 1) as u8;
        for (v, ts) in (ub.1..ub.3).zip(self.body_t.chunks_exact(uw)) {
            let k = v * width + ub.0;
            let (zs, zb, mask) =
                (&self.zstatic[k..k + uw], &mut self.zbuf[k..k + uw], &mut self.person[k..k + uw]);
            // The row's pixels the body covers: how many, the first and the last.
            let (mut n, mut first, mut last) = (0u32, usize::MAX, 0);
            for (j, (((&t, &s), z), m)) in
                ts.iter().zip(zs).zip(zb.iter_mut()).zip(mask.iter_mut()).enumerate()
            {
                // No hit is +inf, which neither test below takes (as `Body::hit`'s `None`).
                let full = t < s;
                n += u32::from(full);
                first = if full { first.min(j) } else { first };
                last = if full { j } else { last };
                let near = t < *z;
                *z = if near { t } else { *z };
                *m = if near { label } else { *m };
            }
            if n > 0 {
                grow(&mut view.full_box, view.full_pixels == 0, ub.0 + first, v);
                grow(&mut view.full_box, false, ub.0 + last, v);
                view.full_pixels += n;
            }
        }
        view
    }

    /// Visible boxes and pixel counts from the mask, skipping its empty stretches eight pixels at a
    /// time.
    fn finish_views(&mut self) {
        let width = self.cfg.camera.width;
        for (v, row) in self.person.chunks_exact(width).enumerate() {
            let (eights, rest) = row.split_at(width / 8 * 8);
            for (e, m8) in eights.chunks_exact(8).enumerate() {
                if u64::from_ne_bytes(m8.try_into().unwrap_or_default()) == 0 {
                    continue;
                }
                for (j, &m) in m8.iter().enumerate() {
                    Self::see(&mut self.views, m, 8 * e + j, v);
                }
            }
            for (j, &m) in rest.iter().enumerate() {
                Self::see(&mut self.views, m, width / 8 * 8 + j, v);
            }
        }
    }

    /// Counts pixel `(u, v)` with mask value `m` into the visible view it belongs to.
    #[inline(always)]
    fn see(views: &mut [PersonView; MAX_PEOPLE], m: u8, u: usize, v: usize) {
        if m > 0 {
            let view = &mut views[usize::from(m - 1)];
            grow(&mut view.visible_box, view.visible_pixels == 0, u, v);
            view.visible_pixels += 1;
        }
    }

    /// Depth in mm from `zbuf` with the sensor's noise and dropouts.
    fn add_noise(&mut self) {
        let (lo, hi, dropout, scale) =
            (self.cfg.range_min_m, self.cfg.range_max_m, self.cfg.dropout, self.cfg.noise_scale);
        for (outs, zs) in self.depth_mm.chunks_mut(NOISE_CHUNK).zip(self.zbuf.chunks(NOISE_CHUNK)) {
            let start = self.rng.get_word_pos();
            self.rng.fill(&mut self.noise_words[..]);
            let mut stream = ReadAhead { words: &self.noise_words, at: 0, rng: &mut self.rng };
            let draws = &mut self.noise_draws[..outs.len()];
            for n in draws.iter_mut() {
                // Both draws happen for every pixel so the noise sequence does not depend on the scene.
                let drop = stream.random::<f32>() < dropout;
                let x = stream.normal(&self.normal);
                *n = if drop { f32::NAN } else { x };
            }
            // Give back the words read ahead and not used (past the read-ahead the generator is
            // where it should be).
            let used = stream.at;
            if used < NOISE_WORDS {
                self.rng.set_word_pos(start + used as u128);
            }
            for ((out, &z), &n) in outs.iter_mut().zip(zs).zip(draws.iter()) {
                let sigma = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
                let noisy = z + scale * sigma * n;
                let mm = millimetres(noisy * 1000.0);
                // Worked out for every pixel, kept where there is a return: no branch in the loop.
                let keep = !n.is_nan() & (lo <= z) & (z <= hi);
                *out = if keep { mm } else { 0 };
            }
        }
    }

    /// The original renderer, kept as the oracle [`Self::render`] is tested against bit for bit
    /// and benchmarked with (`sang bench render`): every pixel's ray cast against the hall and
    /// floor, and against the whole body of every person whose box holds the pixel. Allocates
    /// nothing, and leaves the camera as [`Self::render`] would.
    pub fn render_reference(&mut self, scene: &SensorScene, pose: Pose2) {
        self.static_for = None;
        self.pose = pose;
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        let o = self.cfg.camera.origin(pose);
        let turn = |r: Vec3| Vec3::new(c * r.x - s * r.y, s * r.x + c * r.y, r.z);
        for (((z, zs), label), r) in self
            .zbuf
            .iter_mut()
            .zip(self.zstatic.iter_mut())
            .zip(self.person.iter_mut())
            .zip(self.rays.iter())
        {
            *zs = scene.hit_static(o, turn(*r), 0.0).unwrap_or(f32::INFINITY);
            *z = *zs;
            *label = 0;
        }
        let width = self.cfg.camera.width;
        self.view_count = scene.bodies().len().min(MAX_PEOPLE);
        for (i, (body, centre)) in scene.bodies().iter().zip(scene.centres()).enumerate().take(MAX_PEOPLE) {
            let mut view = PersonView::default();
            if let Some((u0, v0, u1, v1)) = self.person_box(*centre) {
                for v in v0..v1 {
                    for u in u0..u1 {
                        let k = v * width + u;
                        let Some(t) = body.hit(o, turn(self.rays[k]), 0.0) else { continue };
                        if t < self.zstatic[k] {
                            grow(&mut view.full_box, view.full_pixels == 0, u, v);
                            view.full_pixels += 1;
                        }
                        if t < self.zbuf[k] {
                            self.zbuf[k] = t;
                            self.person[k] = (i + 1) as u8;
                        }
                    }
                }
            }
            self.views[i] = view;
        }
        for (k, &m) in self.person.iter().enumerate() {
            if m > 0 {
                let view = &mut self.views[usize::from(m - 1)];
                grow(&mut view.visible_box, view.visible_pixels == 0, k % width, k / width);
                view.visible_pixels += 1;
            }
        }
        let (lo, hi) = (self.cfg.range_min_m, self.cfg.range_max_m);
        for (out, &z) in self.depth_mm.iter_mut().zip(self.zbuf.iter()) {
            // Both draws happen for every pixel so the noise sequence does not depend on the scene.
            let drop = self.rng.random::<f32>() < self.cfg.dropout;
            let n: f32 = StandardNormal.sample(&mut self.rng);
            *out = if drop || !(lo..=hi).contains(&z) {
                0
            } else {
                let sigma = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
                let noisy = z + self.cfg.noise_scale * sigma * n;
                (noisy * 1000.0).round().clamp(1.0, f32::from(u16::MAX)) as u16
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{millimetres, NormalFastPath, ReadAhead};
    use rand::{Rng, RngCore, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn normal_samples_through_the_fast_path_are_the_samplers() {
        let fast = NormalFastPath::new();
        // Nearly every layer takes most draws at once (only the top one none).
        assert!(fast.bound.iter().filter(|&&b| b > 1 << 50).count() > 200, "{:?}", fast.bound);
        let mut reference = ChaCha8Rng::seed_from_u64(3);
        let mut rng = reference.clone();
        let mut words = vec![0u32; 300_000];
        rng.fill(&mut words[..]);
        let mut stream = ReadAhead { words: &words, at: 0, rng: &mut rng };
        // Past the read-ahead too (straight from the generator).
        for k in 0..200_000 {
            let want: f32 = StandardNormal.sample(&mut reference);
            assert_eq!(stream.normal(&fast).to_bits(), want.to_bits(), "sample {k}");
        }
        assert_eq!(stream.next_u32(), reference.next_u32());
    }

    #[test]
    fn millimetres_is_round_clamp_cast_bit_for_bit() {
        let check = |x: f32| {
            assert_eq!(millimetres(x), x.round().clamp(1.0, f32::from(u16::MAX)) as u16, "{x}");
        };
        // Every 61st float of both signs (every binade, the infinities), the halves and their
        // neighbours, and the ends of the range.
        for bits in (0..=0x7f80_0000u32).step_by(61).chain([0x7f80_0000]) {
            check(f32::from_bits(bits));
            check(-f32::from_bits(bits));
        }
        for k in -100..70_000 {
            let h = k as f32 + 0.5;
            for x in [h, f32::from_bits(h.to_bits() - 1), f32::from_bits(h.to_bits() + 1), k as f32] {
                check(x);
            }
        }
        for x in [0.0, -0.0, 0.49999997, 0.5, 1.0, 65534.5, 65535.0, 65535.5, 65536.0, 8_388_608.0, 1e30] {
            check(x);
        }
    }
}
