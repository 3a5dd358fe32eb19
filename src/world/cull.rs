//! Candidate culling: the cheap tests that decide, before parry's exact
//! (and, for cylinders and cones, expensive) test, whether a beam can touch
//! an obstacle at all. Each test is conservative: it rejects only beams that
//! certainly miss, so the answers are those of the exact tests bit for bit.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::query::Ray;
use parry3d::shape::SharedShape;

use super::{Obstacle, Scratch, World};

/// A cheap, conservative stand-in for an obstacle's exact shape, used to
/// skip parry's exact test when a beam cannot touch the obstacle. Only for
/// the shapes whose exact test is expensive.
#[derive(Debug, Clone, Copy)]
pub(super) enum Cull {
    /// No cheaper test than the bounding box.
    None,
    /// A vertical circle `(x, y, r)` around the footprint of a vertical
    /// cylinder or cone at every height (margin included).
    Circle([f32; 3]),
    /// A cuboid: its half extents in its own frame (the pose is the
    /// obstacle's).
    Cuboid(Vector3<f32>),
}

/// What a ray cast needs of one candidate obstacle, packed together so that
/// the per-beam loop reads one small contiguous array.
#[derive(Debug, Clone, Copy)]
pub(super) struct Candidate {
    /// The obstacle's box, grown by the beam's footprint radius.
    pub(super) aabb: Aabb,
    cull: Cull,
    /// The obstacle's index in the world.
    pub(super) index: u32,
}

/// Margin of every culling test (m): far beyond the tolerance of parry's
/// GJK-based tests, so that a beam a culling test rejects cannot be a hit
/// that parry would report.
const CULL_MARGIN_M: f32 = 1e-2;

/// The culling stand-in of an obstacle (see [`Cull`]).
pub(super) fn cull_of(shape: &SharedShape, pose: &Isometry3<f32>) -> Cull {
    if let Some(c) = shape.as_cuboid() {
        return Cull::Cuboid(c.half_extents);
    }
    let (half_height, radius) = if let Some(c) = shape.as_cylinder() {
        (c.half_height, c.radius)
    } else if let Some(c) = shape.as_cone() {
        (c.half_height, c.radius)
    } else {
        return Cull::None;
    };
    // The axis is local y; a tilted axis moves its end points sideways by
    // half_height * sin(tilt), the horizontal part of the unit axis.
    let axis = pose.rotation * Vector3::y();
    let sin_tilt = (axis.x * axis.x + axis.y * axis.y).sqrt();
    // A NaN (a degenerate pose) fails the test too.
    if sin_tilt.is_nan() || sin_tilt >= 0.01 {
        return Cull::None;
    }
    let r = radius + half_height * sin_tilt + CULL_MARGIN_M;
    Cull::Circle([pose.translation.x, pose.translation.y, r])
}

/// Whether the horizontal projection of the ray segment `origin + t dir`,
/// `t` in `[0, len]`, stays farther than `r` from `(cx, cy)` (then the ray
/// cannot touch what that vertical cylinder contains).
#[inline]
fn misses_circle(
    origin: &Point3<f32>,
    dir: &Vector3<f32>,
    len: f32,
    [cx, cy, r]: [f32; 3],
) -> bool {
    let (wx, wy) = (cx - origin.x, cy - origin.y);
    let dh2 = dir.x * dir.x + dir.y * dir.y;
    let t = if dh2 > 1e-12 {
        ((wx * dir.x + wy * dir.y) / dh2).clamp(0.0, len)
    } else {
        0.0
    };
    let (ex, ey) = (wx - t * dir.x, wy - t * dir.y);
    ex * ex + ey * ey > r * r
}

impl Candidate {
    /// Whether `ray` (within `max`) may touch the obstacle grown by
    /// `radius`: `false` only where it certainly cannot. `exact_is_cheap`
    /// skips the cuboid test (parry's thin-ray cuboid test is analytic).
    #[inline]
    pub(super) fn may_touch(
        &self,
        obstacle: &Obstacle,
        ray: &Ray,
        max: f32,
        radius: f32,
        exact_is_cheap: bool,
    ) -> bool {
        match self.cull {
            Cull::None => true,
            Cull::Circle([x, y, r]) => {
                !misses_circle(&ray.origin, &ray.dir, max, [x, y, r + radius])
            }
            Cull::Cuboid(_) if exact_is_cheap => true,
            Cull::Cuboid(half) => {
                // The grown cuboid lies inside the cuboid grown by `radius`
                // on every side: a slab test in the cuboid's frame.
                let local = ray.inverse_transform_by(&obstacle.pose);
                let h = half.add_scalar(radius + CULL_MARGIN_M);
                let inv_d = Vector3::new(inv(local.dir.x), inv(local.dir.y), inv(local.dir.z));
                let b = Aabb::new((-h).into(), h.into());
                ray_aabb(&local.origin, &inv_d, &b, max).is_some()
            }
        }
    }
}

/// `1 / d`, infinite for a zero `d` (the slab method's inverse direction).
pub(super) fn inv(d: f32) -> f32 {
    if d == 0.0 {
        f32::INFINITY
    } else {
        1.0 / d
    }
}

/// Entry distance of a ray into an AABB within `max`, by the slab method.
#[inline]
pub(super) fn ray_aabb(
    o: &Point3<f32>,
    inv_d: &Vector3<f32>,
    aabb: &Aabb,
    max: f32,
) -> Option<f32> {
    let mut t0 = 0.0f32;
    let mut t1 = max;
    for k in 0..3 {
        let a = (aabb.mins[k] - o[k]) * inv_d[k];
        let b = (aabb.maxs[k] - o[k]) * inv_d[k];
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        // NaN (0 * inf when the origin lies on a slab face) keeps the bound.
        if lo > t0 {
            t0 = lo;
        }
        if hi < t1 {
            t1 = hi;
        }
        if t0 > t1 {
            return None;
        }
    }
    Some(t0)
}

impl World {
    /// Fills `scratch.beams` with the candidates of `scratch.candidates`
    /// whose box, grown by `radius`, comes within `reach` of `origin`.
    pub(super) fn gather_beam_candidates(
        &self,
        origin: &Point3<f32>,
        reach: f32,
        radius: f32,
        scratch: &mut Scratch,
    ) {
        scratch.beams.clear();
        // A little slack so that rounding never drops a box at the limit.
        let reach2 = reach * reach * (1.0 + 1e-4) + 1e-6;
        for &i in &scratch.candidates {
            let o = &self.obstacles[i as usize];
            let aabb = if radius > 0.0 {
                o.aabb.loosened(radius)
            } else {
                o.aabb
            };
            // Squared distance from the origin to the box.
            let mut d2 = 0.0f32;
            for k in 0..3 {
                let e = (aabb.mins[k] - origin[k])
                    .max(origin[k] - aabb.maxs[k])
                    .max(0.0);
                d2 += e * e;
            }
            if d2 <= reach2 {
                scratch.beams.push(Candidate {
                    aabb,
                    cull: self.culls[i as usize],
                    index: i,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::FamilyKind;

    #[test]
    fn culling_circle_contains_vertical_cylinders_and_cones() {
        let c = Obstacle::vertical_cylinder(3.0, -2.0, 0.0, 0.3, 12.0, FamilyKind::Cylinder, 0);
        let Cull::Circle([x, y, r]) = cull_of(&c.shape, &c.pose) else {
            panic!("a vertical cylinder has a circle")
        };
        assert!((x - 3.0).abs() < 1e-6 && (y + 2.0).abs() < 1e-6);
        assert!((0.3..0.3 + 2e-2).contains(&r), "r = {r}");
        let k = Obstacle::vertical_cone(0.0, 0.0, 0.0, 2.0, 10.0, FamilyKind::Cone, 0);
        assert!(matches!(cull_of(&k.shape, &k.pose), Cull::Circle([_, _, r]) if r >= 2.0));
        // Nothing for shapes with cheap exact tests.
        let b = Obstacle::ball(0.0, 0.0, 5.0, 1.0, FamilyKind::Ball, 0);
        assert!(matches!(cull_of(&b.shape, &b.pose), Cull::None));
        // A beam passing 0.31 m from the trunk axis misses, 0.29 m does not.
        let o = Point3::new(0.0, -2.31, 5.0);
        assert!(misses_circle(&o, &Vector3::x(), 10.0, [3.0, -2.0, 0.3]));
        let o = Point3::new(0.0, -2.29, 5.0);
        assert!(!misses_circle(&o, &Vector3::x(), 10.0, [3.0, -2.0, 0.3]));
        // Too short to reach it.
        assert!(misses_circle(&o, &Vector3::x(), 2.0, [3.0, -2.0, 0.3]));
    }
}
