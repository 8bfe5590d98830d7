//! People as simple articulated shapes, and ray intersection with them.
//!
//! A person is two legs (vertical cylinders) with feet pointing ahead, a torso and shoulders
//! (vertical elliptic prisms, wider across than deep, turned with the body orientation), two arms
//! hanging slightly in front of the torso, a head (a sphere) and a nose (a small sphere in front of
//! the head, turned with the head orientation when known). So a person seen from the front is wider
//! than one seen from the side, the legs part or overlap with the viewing angle, and feet, arms and
//! nose tell front from back: appearance depends on orientation, which is what an orientation
//! estimator needs to learn from. Sizes are those of an average adult (metres).

use glam::{Vec2, Vec3};
use sang_perception::Person;

/// Height of the top of the head, m.
pub const PERSON_HEIGHT_M: f32 = 1.70;
/// Radius of a circle around the person's centre holding every part, m.
pub const PERSON_BOUND_RADIUS_M: f32 = 0.3;

const LEG_RADIUS: f32 = 0.065;
const LEG_SPACING: f32 = 0.09;
const HIP_Z: f32 = 0.85;
const TORSO: (f32, f32, f32) = (0.11, 0.17, 1.30); // semi-axis ahead, semi-axis across, top z
const SHOULDERS: (f32, f32, f32) = (0.10, 0.22, 1.45);
const HEAD_RADIUS: f32 = 0.10;
const HEAD_Z: f32 = 1.58;
const NOSE_RADIUS: f32 = 0.025;
const NOSE_AHEAD: f32 = 0.095;
const FOOT: (f32, f32, f32, f32) = (0.07, 0.13, 0.045, 0.08); // centre ahead of the leg, half length, half width, top z
const ARM: (f32, f32, f32, f32) = (0.045, 0.05, 0.215, 0.80); // radius, ahead, across, bottom z (top: shoulders)

/// A vertical prism over an ellipse, `z0 <= z <= z1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prism {
    /// Centre of the ellipse.
    pub centre: Vec2,
    /// Unit vector of the first semi-axis.
    pub axis: Vec2,
    /// Semi-axis along `axis` and across it.
    pub semi: Vec2,
    /// Bottom and top.
    pub z: (f32, f32),
}

/// A sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub centre: Vec3,
    pub radius: f32,
}

/// The parts of one person, in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub prisms: [Prism; 8],
    pub spheres: [Sphere; 2],
}

impl Body {
    /// The body of `p` standing on the floor (z = 0).
    pub fn of(p: &Person) -> Self {
        let c = Vec2::new(p.x, p.y);
        let ahead = Vec2::from_angle(p.theta);
        let left = ahead.perp();
        let leg = |side: f32| Prism {
            centre: c + left * (side * LEG_SPACING),
            axis: ahead,
            semi: Vec2::splat(LEG_RADIUS),
            z: (0.0, HIP_Z),
        };
        let torso = Prism { centre: c, axis: ahead, semi: Vec2::new(TORSO.0, TORSO.1), z: (HIP_Z, TORSO.2) };
        let shoulders = Prism {
            centre: c,
            axis: ahead,
            semi: Vec2::new(SHOULDERS.0, SHOULDERS.1),
            z: (TORSO.2, SHOULDERS.2),
        };
        let foot = |side: f32| Prism {
            centre: c + left * (side * LEG_SPACING) + ahead * FOOT.0,
            axis: ahead,
            semi: Vec2::new(FOOT.1, FOOT.2),
            z: (0.0, FOOT.3),
        };
        let arm = |side: f32| Prism {
            centre: c + left * (side * ARM.2) + ahead * ARM.1,
            axis: ahead,
            semi: Vec2::splat(ARM.0),
            z: (ARM.3, SHOULDERS.2 - 0.05),
        };
        let face = Vec2::from_angle(if p.has_head() { p.theta_head } else { p.theta });
        let head = Sphere { centre: c.extend(HEAD_Z), radius: HEAD_RADIUS };
        let nose = Sphere { centre: (c + face * NOSE_AHEAD).extend(HEAD_Z - 0.01), radius: NOSE_RADIUS };
        Self {
            prisms: [leg(1.0), leg(-1.0), foot(1.0), foot(-1.0), torso, shoulders, arm(1.0), arm(-1.0)],
            spheres: [head, nose],
        }
    }

    /// Distance parameter of the first hit of the ray `o + t d` (t > `t_min`), if any.
    pub fn hit(&self, o: Vec3, d: Vec3, t_min: f32) -> Option<f32> {
        let mut best: Option<f32> = None;
        let mut take = |t: Option<f32>| {
            if let Some(t) = t {
                if best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
        };
        for p in &self.prisms {
            take(p.hit(o, d, t_min));
        }
        for s in &self.spheres {
            take(s.hit(o, d, t_min));
        }
        best
    }
}

impl Prism {
    /// First hit of the ray `o + t d` with `t > t_min`: on the side wall or on a cap.
    pub fn hit(&self, o: Vec3, d: Vec3, t_min: f32) -> Option<f32> {
        // Into the ellipse's frame, scaled so the ellipse is the unit circle.
        let rel = o.truncate() - self.centre;
        let across = self.axis.perp();
        let to_local = |v: Vec2| Vec2::new(v.dot(self.axis), v.dot(across)) / self.semi;
        let lo = to_local(rel);
        let ld = to_local(d.truncate());
        let inside_at = |t: f32| (lo + ld * t).length_squared() <= 1.0;
        let z_at = |t: f32| o.z + d.z * t;
        let mut best: Option<f32> = None;
        let a = ld.length_squared();
        if a > 1e-12 {
            let b = lo.dot(ld);
            let c = lo.length_squared() - 1.0;
            let disc = b * b - a * c;
            if disc >= 0.0 {
                let t = (-b - disc.sqrt()) / a;
                if t > t_min && (self.z.0..=self.z.1).contains(&z_at(t)) {
                    best = Some(t);
                }
            }
        }
        if d.z.abs() > 1e-12 {
            for cap in [self.z.0, self.z.1] {
                let t = (cap - o.z) / d.z;
                if t > t_min && inside_at(t) && best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
        }
        best
    }
}

impl Sphere {
    /// First hit of the ray `o + t d` with `t > t_min`.
    pub fn hit(&self, o: Vec3, d: Vec3, t_min: f32) -> Option<f32> {
        let rel = o - self.centre;
        let a = d.length_squared();
        let b = rel.dot(d);
        let c = rel.length_squared() - self.radius * self.radius;
        let disc = b * b - a * c;
        if disc < 0.0 || a <= 1e-12 {
            return None;
        }
        let s = disc.sqrt();
        [(-b - s) / a, (-b + s) / a].into_iter().find(|&t| t > t_min)
    }
}

/// [`Prism::hit`] for many rays from one origin (the camera's ~300,000 a frame): what depends only
/// on the origin is worked out once. The per-ray arithmetic is [`Prism::hit`]'s with `t_min = 0`,
/// operation for operation, so every hit is bit-identical to it (the shipped networks were trained
/// on images rendered with [`Prism::hit`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrismFromOrigin {
    axis: Vec2,
    across: Vec2,
    semi: Vec2,
    z: (f32, f32),
    /// Origin in the ellipse's unit-circle frame, and its squared length minus one.
    lo: Vec2,
    c: f32,
    oz: f32,
    /// `cap - o.z` for the bottom and top caps.
    cap_rise: [f32; 2],
}

impl PrismFromOrigin {
    pub fn new(p: &Prism, o: Vec3) -> Self {
        let rel = o.truncate() - p.centre;
        let across = p.axis.perp();
        let lo = Vec2::new(rel.dot(p.axis), rel.dot(across)) / p.semi;
        Self {
            axis: p.axis,
            across,
            semi: p.semi,
            z: p.z,
            lo,
            c: lo.length_squared() - 1.0,
            oz: o.z,
            cap_rise: [p.z.0 - o.z, p.z.1 - o.z],
        }
    }
}

/// A body part's hits for many rays from one origin, ray by ray or, for a level camera, a column's
/// share once and then a row at a time: what the depth camera casts ([`PrismFromOrigin`],
/// [`SphereFromOrigin`]).
pub trait PartRays {
    /// The nearest hit along `d` past the origin.
    fn hit(&self, d: Vec3) -> Option<f32>;
    /// The columns' share of [`Self::hit`] for rays `(dx[j], dy[j], dz)` into `cols`.
    fn hit_columns(&self, dx: &[f32], dy: &[f32], cols: [&mut [f32]; 3]);
    /// Keeps in `best[j]` the nearer of its value and the hit of ray `(dx[j], dy[j], dz)`, from the
    /// columns' share.
    fn hit_row(&self, cols: [&[f32]; 3], dz: f32, best: &mut [f32]);
}

impl PartRays for PrismFromOrigin {
    /// `Prism::hit(o, d, 0.0)`.
    #[inline]
    fn hit(&self, d: Vec3) -> Option<f32> {
        let d2 = d.truncate();
        let ld = Vec2::new(d2.dot(self.axis), d2.dot(self.across)) / self.semi;
        let mut best: Option<f32> = None;
        let a = ld.length_squared();
        if a > 1e-12 {
            let b = self.lo.dot(ld);
            let disc = b * b - a * self.c;
            if disc >= 0.0 {
                let t = (-b - disc.sqrt()) / a;
                if t > 0.0 && (self.z.0..=self.z.1).contains(&(self.oz + d.z * t)) {
                    best = Some(t);
                }
            }
        }
        if d.z.abs() > 1e-12 {
            for rise in self.cap_rise {
                // `rise / d.z > 0` needs both of one sign: skipping the others skips only
                // divisions whose result the test below would reject.
                if (rise > 0.0) != (d.z > 0.0) || rise == 0.0 {
                    continue;
                }
                let t = rise / d.z;
                if t > 0.0 && (self.lo + ld * t).length_squared() <= 1.0 && best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
        }
        best
    }

    /// A column's share of [`Self::hit`] for a level camera's rays `(dx[j], dy[j], dz)` (a column
    /// shares dx and dy, a row dz): the side wall's distance depends on the column only, so it is
    /// worked out once per column, into `cols` as `[ldx, ldy, t]` with `t` NaN where the side test
    /// fails whatever dz is. The same operations in the same order as [`Self::hit`].
    #[inline]
    fn hit_columns(&self, dx: &[f32], dy: &[f32], cols: [&mut [f32]; 3]) {
        let (ax, ay, cx, cy) = (self.axis.x, self.axis.y, self.across.x, self.across.y);
        let (sx, sy, lox, loy, c) = (self.semi.x, self.semi.y, self.lo.x, self.lo.y, self.c);
        let [cdx, cdy, ct] = cols;
        for ((((&x, &y), ldx_out), ldy_out), t_out) in dx.iter().zip(dy).zip(cdx).zip(cdy).zip(ct) {
            let ldx = (x * ax + y * ay) / sx;
            let ldy = (x * cx + y * cy) / sy;
            let a = ldx * ldx + ldy * ldy;
            let b = lox * ldx + loy * ldy;
            let disc = b * b - a * c;
            let t = (-b - disc.sqrt()) / a;
            (*ldx_out, *ldy_out) = (ldx, ldy);
            *t_out = if (a > 1e-12) & (disc >= 0.0) & (t > 0.0) { t } else { f32::NAN };
        }
    }

    /// [`Self::hit`] for a row of rays with `dz`, from their columns' [`Self::hit_columns`], keeping
    /// in `best[j]` the nearer of its value and the hit. Written without branches so the compiler
    /// can run several rays per instruction (IEEE-754 gives vector lanes the scalar results, bit
    /// for bit).
    #[inline]
    fn hit_row(&self, cols: [&[f32]; 3], dz: f32, best: &mut [f32]) {
        // Caps: their distance depends on dz only; a cap that cannot be hit is left out.
        let mut caps = [0.0f32; 2];
        let mut n = 0;
        if dz.abs() > 1e-12 {
            for rise in self.cap_rise {
                if (rise > 0.0) == (dz > 0.0) && rise != 0.0 {
                    let t = rise / dz;
                    if t > 0.0 {
                        caps[n] = t;
                        n += 1;
                    }
                }
            }
        }
        match n {
            0 => self.row_with_caps::<0>(cols, dz, [], best),
            1 => self.row_with_caps::<1>(cols, dz, [caps[0]], best),
            _ => self.row_with_caps::<2>(cols, dz, caps, best),
        }
    }
}

impl PrismFromOrigin {
    /// [`PartRays::hit_row`] for a row whose rays cross `N` cap planes ahead, at `caps` (a constant
    /// count, so the loop over the row does not branch on it).
    #[inline(always)]
    fn row_with_caps<const N: usize>(&self, cols: [&[f32]; 3], dz: f32, caps: [f32; N], best: &mut [f32]) {
        let (lox, loy, z0, z1, oz) = (self.lo.x, self.lo.y, self.z.0, self.z.1, self.oz);
        let [cdx, cdy, ct] = cols;
        for (((bt, &ldx), &ldy), &t) in best.iter_mut().zip(cdx).zip(cdy).zip(ct) {
            // A NaN `t` (no side hit in this column) makes `z` NaN, which both tests reject.
            let z = oz + dz * t;
            let mut h = if (z0 <= z) & (z <= z1) { t } else { f32::INFINITY };
            for &t in &caps {
                let (px, py) = (lox + ldx * t, loy + ldy * t);
                h = if (px * px + py * py <= 1.0) & (t < h) { t } else { h };
            }
            *bt = if h < *bt { h } else { *bt };
        }
    }
}

/// [`Sphere::hit`] for many rays from one origin, as [`PrismFromOrigin`] is for prisms
/// (bit-identical to `Sphere::hit(o, d, 0.0)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereFromOrigin {
    rel: Vec3,
    c: f32,
}

impl SphereFromOrigin {
    pub fn new(s: &Sphere, o: Vec3) -> Self {
        let rel = o - s.centre;
        Self { rel, c: rel.length_squared() - s.radius * s.radius }
    }
}

impl PartRays for SphereFromOrigin {
    /// `Sphere::hit(o, d, 0.0)`.
    #[inline]
    fn hit(&self, d: Vec3) -> Option<f32> {
        let a = d.length_squared();
        let b = self.rel.dot(d);
        let disc = b * b - a * self.c;
        if disc < 0.0 || a <= 1e-12 {
            return None;
        }
        let s = disc.sqrt();
        [(-b - s) / a, (-b + s) / a].into_iter().find(|&t| t > 0.0)
    }

    /// A column's share of [`Self::hit`], as [`PrismFromOrigin::hit_columns`]: `[dx dx + dy dy,
    /// rel.x dx + rel.y dy, unused]`, the first terms of the sums the rays' `a` and `b` are.
    #[inline]
    fn hit_columns(&self, dx: &[f32], dy: &[f32], cols: [&mut [f32]; 3]) {
        let (rx, ry) = (self.rel.x, self.rel.y);
        let [cxy, cb, _] = cols;
        for (((&x, &y), xy), b) in dx.iter().zip(dy).zip(cxy).zip(cb) {
            (*xy, *b) = (x * x + y * y, rx * x + ry * y);
        }
    }

    /// [`Self::hit`] for a row of rays, as [`PrismFromOrigin::hit_row`].
    #[inline]
    fn hit_row(&self, cols: [&[f32]; 3], dz: f32, best: &mut [f32]) {
        let (zz, bz, c) = (dz * dz, self.rel.z * dz, self.c);
        let [cxy, cb, _] = cols;
        for ((bt, &xy), &b) in best.iter_mut().zip(cxy).zip(cb) {
            let a = xy + zz;
            let b = b + bz;
            let disc = b * b - a * c;
            // As `hit` rejects: a NaN discriminant passes both there and here.
            let ok = !((disc < 0.0) | (a <= 1e-12));
            let s = disc.sqrt();
            let (t1, t2) = ((-b - s) / a, (-b + s) / a);
            let h = if ok & (t1 > 0.0) {
                t1
            } else if ok & (t2 > 0.0) {
                t2
            } else {
                f32::INFINITY
            };
            *bt = if h < *bt { h } else { *bt };
        }
    }
}

/// A vertical column holding a part: floor centre, radius and height range, each padded a
/// millimetre (what the camera needs to bound the part's image).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartBound {
    pub centre: Vec2,
    pub radius: f32,
    pub z: (f32, f32),
}

impl Prism {
    /// The column around the ellipse (radius: the larger semi-axis).
    pub fn bound(&self) -> PartBound {
        PartBound {
            centre: self.centre,
            radius: self.semi.max_element() + 1e-3,
            z: (self.z.0 - 1e-3, self.z.1 + 1e-3),
        }
    }
}

impl Sphere {
    /// The column around the sphere.
    pub fn bound(&self) -> PartBound {
        let r = self.radius + 1e-3;
        PartBound { centre: self.centre.truncate(), radius: r, z: (self.centre.z - r, self.centre.z + r) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_horizontal_ray_meets_the_torso_front_at_its_semi_axis() {
        let b = Body::of(&Person::new(0, 3.0, 0.0, core::f32::consts::PI));
        let t = b.hit(Vec3::new(0.0, 0.0, 1.0), Vec3::X, 0.0).unwrap();
        assert!((t - (3.0 - TORSO.0)).abs() < 1e-5, "{t}");
        // Turned sideways, the same ray meets the torso's across semi-axis.
        let b = Body::of(&Person::new(0, 3.0, 0.0, core::f32::consts::FRAC_PI_2));
        let t = b.hit(Vec3::new(0.0, 0.0, 1.0), Vec3::X, 0.0).unwrap();
        assert!((t - (3.0 - TORSO.1)).abs() < 1e-5, "{t}");
    }

    #[test]
    fn a_ray_between_the_legs_passes_and_one_above_the_head_misses() {
        let b = Body::of(&Person::new(0, 3.0, 0.0, core::f32::consts::PI));
        assert_eq!(b.hit(Vec3::new(0.0, 0.0, 0.3), Vec3::X, 0.0), None, "legs apart, facing the ray");
        assert_eq!(b.hit(Vec3::new(0.0, 0.0, 1.9), Vec3::X, 0.0), None);
        let leg = b.hit(Vec3::new(0.0, LEG_SPACING, 0.3), Vec3::X, 0.0).unwrap();
        assert!((leg - (3.0 - LEG_RADIUS)).abs() < 1e-5, "{leg}");
    }

    #[test]
    fn a_ray_from_above_meets_the_shoulder_cap() {
        let b = Body::of(&Person::new(0, 0.0, 0.0, 0.0));
        let t = b.hit(Vec3::new(0.0, 0.2, 3.0), -Vec3::Z, 0.0).unwrap();
        assert!((t - (3.0 - SHOULDERS.2)).abs() < 1e-5, "{t}");
        let t = b.hit(Vec3::new(0.0, 0.0, 3.0), -Vec3::Z, 0.0).unwrap();
        assert!((t - (3.0 - HEAD_Z - HEAD_RADIUS)).abs() < 1e-5, "{t}");
    }

    #[test]
    fn the_nose_follows_the_head_orientation() {
        let p = Person::new(0, 0.0, 0.0, 0.0).with_head(core::f32::consts::FRAC_PI_2);
        let b = Body::of(&p);
        assert!(b.spheres[1].centre.y > 0.09 && b.spheres[1].centre.x.abs() < 1e-6);
    }
}
