//! Beams with a footprint. A real rangefinder's beam is not a line: it has a
//! field of view, and it reports the nearest surface inside it. Modelled here
//! as a cylinder of radius `r` around the beam's axis: the reading is how far
//! along the axis a ball of radius `r` travels before it touches an
//! obstacle, plus `r` (so a wall straight ahead reads its true distance).
//! With thin rays, a 0.3 m trunk half a metre beside the forward beam is
//! invisible until the vehicle hits it; with a footprint as wide as the
//! vehicle, anything the vehicle would hit when flying along a beam shows
//! up on that beam. The ground, ceiling and boundary are planes and read
//! their exact thin-ray distance.
//!
//! The exact test is parry's ray cast against the obstacle's Minkowski sum
//! with the ball (`RoundShape`), built on the stack per test.

use nalgebra::{Point3, Vector3};
use parry3d::bounding_volume::BoundingVolume;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Ball, RoundShape, ShapeType};

use super::cull::{inv, ray_aabb};
use super::{Obstacle, Scratch, World};

/// Ray cast from `ray` (world frame) against `o` grown by `radius`.
fn cast_grown(o: &Obstacle, ray: &Ray, max: f32, radius: f32) -> Option<f32> {
    let local = ray.inverse_transform_by(&o.pose);
    match o.shape.shape_type() {
        ShapeType::Ball => {
            let b = o.shape.as_ball()?;
            Ball::new(b.radius + radius).cast_local_ray(&local, max, true)
        }
        ShapeType::Cuboid => RoundShape {
            inner_shape: *o.shape.as_cuboid()?,
            border_radius: radius,
        }
        .cast_local_ray(&local, max, true),
        ShapeType::Cylinder => RoundShape {
            inner_shape: *o.shape.as_cylinder()?,
            border_radius: radius,
        }
        .cast_local_ray(&local, max, true),
        ShapeType::Cone => RoundShape {
            inner_shape: *o.shape.as_cone()?,
            border_radius: radius,
        }
        .cast_local_ray(&local, max, true),
        // Any other shape: a conservative box around it.
        _ => o
            .aabb
            .loosened(radius)
            .cast_ray(&nalgebra::Isometry3::identity(), ray, max, true),
    }
}

impl World {
    /// Like [`World::scan`], but each beam has a footprint of `radius` (see
    /// the module documentation). `radius = 0` gives the thin-ray scan.
    pub fn scan_footprint(
        &self,
        origin: &Point3<f32>,
        dirs: &[Vector3<f32>],
        max: f32,
        radius: f32,
        out: &mut [f32],
        scratch: &mut Scratch,
    ) {
        if radius <= 0.0 {
            return self.scan(origin, dirs, max, out, scratch);
        }
        assert_eq!(dirs.len(), out.len(), "one output per beam");
        if !self.in_bounds(origin) {
            out.fill(0.0);
            return;
        }
        let reach_r = max + radius;
        scratch.candidates.clear();
        self.grid.query_rect(
            origin.x - reach_r,
            origin.y - reach_r,
            origin.x + reach_r,
            origin.y + reach_r,
            &mut scratch.candidates,
        );
        // The ball travels at most `max`, so a grown box farther than that
        // from the origin cannot be touched.
        self.gather_beam_candidates(origin, max, radius, scratch);
        for (dir, r) in dirs.iter().zip(out.iter_mut()) {
            let ray = Ray::new(*origin, *dir);
            let frame = self.frame_exit(origin, dir);
            let frame = if frame <= max { frame } else { max };
            // Obstacles: the ball travels `t`, its front is at `t + radius`.
            let mut best_t = (frame - radius).max(0.0);
            let mut hit = false;
            let inv_d = Vector3::new(inv(dir.x), inv(dir.y), inv(dir.z));
            for c in &scratch.beams {
                let o = &self.obstacles[c.index as usize];
                if ray_aabb(origin, &inv_d, &c.aabb, best_t).is_some()
                    && c.may_touch(o, &ray, best_t, radius, false)
                {
                    if let Some(t) = cast_grown(o, &ray, best_t, radius) {
                        if t < best_t || !hit {
                            best_t = best_t.min(t);
                            hit = true;
                        }
                    }
                }
            }
            *r = if hit {
                (best_t + radius).min(frame).min(max)
            } else {
                frame
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{FamilyKind, Obstacle};

    #[test]
    fn footprint_sees_a_trunk_beside_the_axis_and_walls_at_true_range() {
        let trunk = Obstacle::vertical_cylinder(6.0, 0.5, 0.0, 0.15, 20.0, FamilyKind::Cylinder, 0);
        let w = World::new("t", [50.0, 50.0], 100.0, vec![trunk]);
        let mut s = Scratch::default();
        let o = Point3::new(0.0, 0.0, 5.0);
        let mut thin = [0.0];
        let mut fat = [0.0];
        w.scan_footprint(&o, &[Vector3::x()], 10.0, 0.0, &mut thin, &mut s);
        w.scan_footprint(&o, &[Vector3::x()], 10.0, 0.5, &mut fat, &mut s);
        assert_eq!(thin[0], 10.0, "a thin ray misses the trunk");
        assert!(fat[0] < 7.0 && fat[0] > 5.0, "footprint reads {}", fat[0]);

        let wall =
            Obstacle::cuboid_on_ground(5.5, 0.0, 0.0, [0.5, 20.0, 15.0], FamilyKind::Wall, 0);
        let w = World::new("w", [50.0, 50.0], 100.0, vec![wall]);
        w.scan_footprint(&o, &[Vector3::x()], 10.0, 0.5, &mut fat, &mut s);
        assert!((fat[0] - 5.0).abs() < 1e-3, "wall reads {}", fat[0]);
        w.scan_footprint(&o, &[-Vector3::x()], 10.0, 0.5, &mut fat, &mut s);
        assert_eq!(fat[0], 10.0);
    }
}
#[cfg(test)]
mod same_answers {
    use super::*;
    use parry3d::bounding_volume::Aabb;

    /// The footprint scan as it was before the culling tests were added,
    /// verbatim: grid candidates in a cube, index order, the grown box, parry.
    fn reference(
        w: &World,
        origin: &Point3<f32>,
        dirs: &[Vector3<f32>],
        max: f32,
        radius: f32,
        out: &mut [f32],
        scratch: &mut Scratch,
    ) {
        let reach_r = max + radius;
        scratch.candidates.clear();
        w.grid.query_rect(
            origin.x - reach_r,
            origin.y - reach_r,
            origin.x + reach_r,
            origin.y + reach_r,
            &mut scratch.candidates,
        );
        let reach = Aabb::new(
            origin - Vector3::repeat(reach_r),
            origin + Vector3::repeat(reach_r),
        );
        let obstacles = &w.obstacles;
        scratch
            .candidates
            .retain(|&i| obstacles[i as usize].aabb.intersects(&reach));
        for (dir, r) in dirs.iter().zip(out.iter_mut()) {
            let inv_d = Vector3::new(super::inv(dir.x), super::inv(dir.y), super::inv(dir.z));
            let ray = Ray::new(*origin, *dir);
            let frame = w.cast_ray_frame(origin, dir, max).unwrap_or(max);
            let mut best_t = (frame - radius).max(0.0);
            let mut hit = false;
            for &i in &scratch.candidates {
                let o = &w.obstacles[i as usize];
                let grown = o.aabb.loosened(radius);
                if super::ray_aabb(origin, &inv_d, &grown, best_t).is_some() {
                    if let Some(t) = cast_grown(o, &ray, best_t, radius) {
                        if t < best_t || !hit {
                            best_t = best_t.min(t);
                            hit = true;
                        }
                    }
                }
            }
            *r = if hit {
                (best_t + radius).min(frame).min(max)
            } else {
                frame
            };
        }
    }

    /// Culling only skips exact tests that cannot hit: the readings are the
    /// same bit for bit (parry's GJK answers carry a tolerance, so a culling
    /// test that was too tight, or a different order, shows up here).
    #[test]
    fn footprint_scan_is_bit_for_bit_the_unculled_scan() {
        use crate::sensing::SensorConfig;
        use crate::world::generate::{generate, Knobs};
        use crate::world::EnvKind;
        use rand::{Rng, SeedableRng};
        for (kind, seed) in [(EnvKind::IV, 3), (EnvKind::II, 4)] {
            let w = generate(&kind.scenario(), seed, Knobs::default());
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let (mut s, mut s2) = (Scratch::default(), Scratch::default());
            let mut out = [0.0f32; 35];
            let mut want = [0.0f32; 35];
            let [hx, hy] = w.half_extent;
            let mut near = 0;
            for _ in 0..3000 {
                let p = Point3::new(
                    rng.random_range(-hx + 5.0..hx - 5.0),
                    rng.random_range(-hy + 5.0..hy - 5.0),
                    rng.random_range(0.5..25.0),
                );
                if !w.sphere_is_free(&p, 0.4, &mut s) {
                    continue;
                }
                let dirs = SensorConfig::beam_directions(rng.random_range(-3.2..3.2));
                for radius in [0.5, 0.2] {
                    w.scan_footprint(&p, &dirs, 10.0, radius, &mut out, &mut s);
                    reference(&w, &p, &dirs, 10.0, radius, &mut want, &mut s2);
                    for k in 0..35 {
                        assert_eq!(
                            out[k].to_bits(),
                            want[k].to_bits(),
                            "{}: beam {k} from {p:?}: {} vs {}",
                            w.name,
                            out[k],
                            want[k]
                        );
                        near += usize::from(want[k] < 10.0);
                    }
                }
            }
            assert!(near > 1000, "{}: only {near} beams read something", w.name);
        }
    }
}
