//! Swept-sphere collision: does the vehicle's sphere, moved in a straight
//! line over one step, touch anything; and is a sphere at rest clear.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::query::{self, ShapeCastOptions};
use parry3d::shape::Ball;

use super::{Scratch, World};

/// What a swept sphere touched first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Contact {
    /// An obstacle (its index).
    Obstacle(usize),
    /// The ground plane.
    Ground,
    /// The ceiling.
    Ceiling,
    /// The world's boundary.
    Boundary,
    /// The top of the scenario's operating band (an altitude fence, which
    /// the sweep itself does not test: see `crate::env::fence_contact`).
    Fence,
}

/// The first contact so far: a fraction of the way and what was touched.
type Best = Option<(f32, Contact)>;

/// Keeps `(t, c)` if it lies on the sweep and comes strictly first.
fn consider(t: f32, c: Contact, best: &mut Best) {
    if (0.0..=1.0).contains(&t) && best.is_none_or(|(b, _)| t < b) {
        *best = Some((t, c));
    }
}

impl World {
    /// Sweeps a sphere of `radius` in a straight line from `from` to `to` and
    /// returns the first contact as a fraction of the way in `[0, 1]` with what
    /// it touched, or `None` if the whole sweep is clear. Exact: parry's
    /// time-of-impact against each candidate shape, analytic against the
    /// ground, ceiling and boundary. A sphere that starts touching reports 0.
    pub fn sweep_sphere(
        &self,
        from: &Point3<f32>,
        to: &Point3<f32>,
        radius: f32,
        scratch: &mut Scratch,
    ) -> Option<(f32, Contact)> {
        let mut best = None;
        self.sweep_frame(from, &(to - from), radius, &mut best);
        self.sweep_obstacles(from, to, radius, scratch, &mut best);
        best
    }

    /// The frame's part of [`World::sweep_sphere`]: the sphere must stay
    /// within `[r, limit - r]` on each axis.
    fn sweep_frame(&self, from: &Point3<f32>, delta: &Vector3<f32>, radius: f32, best: &mut Best) {
        let [hx, hy] = self.half_extent;
        let frame_axes = [
            (
                from.z,
                delta.z,
                radius,
                self.ceiling - radius,
                Contact::Ground,
                Contact::Ceiling,
            ),
            (
                from.x,
                delta.x,
                -hx + radius,
                hx - radius,
                Contact::Boundary,
                Contact::Boundary,
            ),
            (
                from.y,
                delta.y,
                -hy + radius,
                hy - radius,
                Contact::Boundary,
                Contact::Boundary,
            ),
        ];
        for (p, d, lo, hi, c_lo, c_hi) in frame_axes {
            if p < lo {
                consider(0.0, c_lo, best);
            } else if p > hi {
                consider(0.0, c_hi, best);
            } else if d < 0.0 && p + d < lo {
                consider((lo - p) / d, c_lo, best);
            } else if d > 0.0 && p + d > hi {
                consider((hi - p) / d, c_hi, best);
            }
        }
    }

    /// The obstacles' part of [`World::sweep_sphere`], in candidate order.
    fn sweep_obstacles(
        &self,
        from: &Point3<f32>,
        to: &Point3<f32>,
        radius: f32,
        scratch: &mut Scratch,
        best: &mut Best,
    ) {
        let delta = to - from;
        let swept = Aabb::new(from.inf(to), from.sup(to)).loosened(radius);
        scratch.candidates.clear();
        self.grid.query_rect(
            swept.mins.x,
            swept.mins.y,
            swept.maxs.x,
            swept.maxs.y,
            &mut scratch.candidates,
        );
        let ball = Ball::new(radius);
        let ball_pose = Isometry3::translation(from.x, from.y, from.z);
        let options = ShapeCastOptions {
            max_time_of_impact: 1.0,
            target_distance: 0.0,
            stop_at_penetration: true,
            compute_impact_geometry_on_penetration: false,
        };
        for &i in &scratch.candidates {
            let o = &self.obstacles[i as usize];
            if !o.aabb.intersects(&swept) {
                continue;
            }
            let hit = query::cast_shapes(
                &ball_pose,
                &delta,
                &ball,
                &o.pose,
                &Vector3::zeros(),
                &*o.shape,
                options,
            );
            match hit {
                Ok(Some(h)) => consider(h.time_of_impact, Contact::Obstacle(i as usize), best),
                Ok(None) => {}
                // Every shape we generate is convex and supported; a custom
                // one counts as touched from the start.
                Err(_) => consider(0.0, Contact::Obstacle(i as usize), best),
            }
        }
    }

    /// Whether a sphere of `radius` at `center` is clear of every obstacle
    /// and inside the frame.
    pub fn sphere_is_free(&self, center: &Point3<f32>, radius: f32, scratch: &mut Scratch) -> bool {
        if center.z < radius
            || center.z > self.ceiling - radius
            || center.x.abs() > self.half_extent[0] - radius
            || center.y.abs() > self.half_extent[1] - radius
        {
            return false;
        }
        scratch.candidates.clear();
        self.grid.query_rect(
            center.x - radius,
            center.y - radius,
            center.x + radius,
            center.y + radius,
            &mut scratch.candidates,
        );
        let ball = Ball::new(radius);
        let pose = Isometry3::translation(center.x, center.y, center.z);
        let probe = Aabb::new(
            center - Vector3::repeat(radius),
            center + Vector3::repeat(radius),
        );
        !scratch.candidates.iter().any(|&i| {
            let o = &self.obstacles[i as usize];
            o.aabb.intersects(&probe)
                && query::intersection_test(&pose, &ball, &o.pose, &*o.shape).unwrap_or(true)
        })
    }
    /// [`World::sphere_is_free`] for a column of spheres: centres
    /// `(x, y, z0 + k dz)` for `k` in `0..n`, the answers appended to `out`
    /// in that order. The same exact tests, answer for answer, but the
    /// candidates are looked up once for the whole column.
    #[allow(clippy::too_many_arguments)]
    pub fn column_is_free(
        &self,
        x: f32,
        y: f32,
        z0: f32,
        dz: f32,
        n: usize,
        radius: f32,
        scratch: &mut Scratch,
        out: &mut Vec<bool>,
    ) {
        let inside =
            x.abs() <= self.half_extent[0] - radius && y.abs() <= self.half_extent[1] - radius;
        scratch.candidates.clear();
        if inside {
            self.grid.query_rect(
                x - radius,
                y - radius,
                x + radius,
                y + radius,
                &mut scratch.candidates,
            );
        }
        let ball = Ball::new(radius);
        for k in 0..n {
            let z = z0 + k as f32 * dz;
            if !inside || z < radius || z > self.ceiling - radius {
                out.push(false);
                continue;
            }
            let center = Point3::new(x, y, z);
            let pose = Isometry3::translation(x, y, z);
            let probe = Aabb::new(
                center - Vector3::repeat(radius),
                center + Vector3::repeat(radius),
            );
            out.push(!scratch.candidates.iter().any(|&i| {
                let o = &self.obstacles[i as usize];
                o.aabb.intersects(&probe)
                    && query::intersection_test(&pose, &ball, &o.pose, &*o.shape).unwrap_or(true)
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{FamilyKind, Obstacle};

    #[test]
    fn swept_sphere_stops_at_trunk_that_end_points_miss() {
        // A 0.4 m trunk; a 3 m step from one side to the other: both end
        // points are clear, the sweep is not.
        let trunk = Obstacle::vertical_cylinder(1.5, 0.0, 0.0, 0.2, 20.0, FamilyKind::Cylinder, 0);
        let w = World::new("trunk", [50.0, 50.0], 100.0, vec![trunk]);
        let mut s = Scratch::default();
        let a = Point3::new(0.0, 0.0, 5.0);
        let b = Point3::new(3.0, 0.0, 5.0);
        assert!(w.sphere_is_free(&a, 0.3, &mut s));
        assert!(w.sphere_is_free(&b, 0.3, &mut s));
        let (t, c) = w.sweep_sphere(&a, &b, 0.3, &mut s).expect("collision");
        assert_eq!(c, Contact::Obstacle(0));
        // Contact when the centre is at x = 1.5 - 0.2 - 0.3 = 1.0.
        assert!((t * 3.0 - 1.0).abs() < 1e-3, "t = {t}");
        // Passing 1 m to the side is clear.
        let a2 = Point3::new(0.0, 1.0, 5.0);
        let b2 = Point3::new(3.0, 1.0, 5.0);
        assert!(w.sweep_sphere(&a2, &b2, 0.3, &mut s).is_none());
    }

    #[test]
    fn a_column_answers_as_its_spheres_do() {
        let trunk = Obstacle::vertical_cylinder(1.5, 0.0, 0.0, 0.2, 8.0, FamilyKind::Cylinder, 0);
        let w = World::new("trunk", [50.0, 50.0], 30.0, vec![trunk]);
        let mut s = Scratch::default();
        for (x, y) in [(0.0, 0.0), (1.0, 0.3), (1.5, 0.0), (49.5, 0.0), (-3.0, 2.0)] {
            let mut col = Vec::new();
            w.column_is_free(x, y, -1.0, 0.7, 50, 0.6, &mut s, &mut col);
            for (k, free) in col.into_iter().enumerate() {
                let c = Point3::new(x, y, -1.0 + k as f32 * 0.7);
                assert_eq!(free, w.sphere_is_free(&c, 0.6, &mut s), "{c:?}");
            }
        }
    }

    #[test]
    fn swept_sphere_hits_ground_and_boundary() {
        let w = World::empty([50.0, 50.0], 100.0);
        let mut s = Scratch::default();
        let (t, c) = w
            .sweep_sphere(
                &Point3::new(0.0, 0.0, 2.0),
                &Point3::new(0.0, 0.0, -2.0),
                0.5,
                &mut s,
            )
            .unwrap();
        assert_eq!(c, Contact::Ground);
        assert!((t - 0.375).abs() < 1e-5);
        let (_, c) = w
            .sweep_sphere(
                &Point3::new(48.0, 0.0, 5.0),
                &Point3::new(51.0, 0.0, 5.0),
                0.5,
                &mut s,
            )
            .unwrap();
        assert_eq!(c, Contact::Boundary);
    }
}
