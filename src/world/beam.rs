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
//! The exact test is a closed form against the obstacle grown by the ball
//! (`exact.rs`: boxes, upright or tilted cylinders, balls); cones, other
//! shapes and cylinder rims go to parry's ray cast against the Minkowski sum
//! (`RoundShape`). Per beam the candidates are tried nearest box first and
//! the loop stops at the first box that starts beyond the nearest touch so
//! far. [`World::scan_footprint_parry`] keeps the previous path (parry for
//! every shape, index order) for the comparison test and the benchmarks.

use nalgebra::{Matrix3, Point3, Vector3};
use parry3d::bounding_volume::BoundingVolume;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Ball, RoundShape, ShapeType};

use super::cull::{inv, ray_aabb};
use super::exact::{self, Cast};
use super::{Obstacle, Scratch, World};

/// Which closed form answers for an obstacle.
#[derive(Debug, Clone, Copy)]
enum Form {
    /// A box of these half extents.
    Cuboid(Vector3<f32>),
    /// A cylinder along local y: half height, radius.
    Cylinder(f32, f32),
    /// A ball of this radius.
    Ball(f32),
    /// No closed form: parry.
    Parry,
}

/// One scan's view of a candidate: its closed form and the scan's origin in
/// the obstacle's frame (shared by the 35 beams; each beam only turns its
/// direction into that frame).
#[derive(Debug, Clone, Copy)]
pub(super) struct Local {
    form: Form,
    to_local: Matrix3<f32>,
    origin: Point3<f32>,
}

impl Local {
    fn of(o: &Obstacle, origin: &Point3<f32>) -> Self {
        let form = match o.shape.shape_type() {
            ShapeType::Cuboid => o.shape.as_cuboid().map(|c| Form::Cuboid(c.half_extents)),
            ShapeType::Cylinder => o
                .shape
                .as_cylinder()
                .map(|c| Form::Cylinder(c.half_height, c.radius)),
            ShapeType::Ball => o.shape.as_ball().map(|b| Form::Ball(b.radius)),
            _ => None,
        };
        let to_local = o.pose.rotation.inverse().to_rotation_matrix().into_inner();
        Local {
            form: form.unwrap_or(Form::Parry),
            to_local,
            origin: Point3::from(to_local * (origin - o.pose.translation.vector).coords),
        }
    }

    /// The closed-form cast of the beam `dir` (world frame) within `max`;
    /// [`Cast::Rim`] where parry must answer.
    #[inline]
    fn cast(&self, dir: &Vector3<f32>, radius: f32, max: f32) -> Cast {
        let d = self.to_local * dir;
        match self.form {
            Form::Cuboid(h) => exact::rounded_cuboid(&self.origin, &d, &h, radius, max),
            Form::Cylinder(hh, r) => exact::rounded_cylinder(&self.origin, &d, hh, r, radius, max),
            Form::Ball(r) => exact::grown_ball(&self.origin, &d, r, radius, max),
            Form::Parry => Cast::Rim,
        }
    }
}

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
    /// [`World::scan_footprint`] as it was before the closed forms: parry's
    /// ray cast against every grown shape, candidates in index order. Kept
    /// as the reference that tests and benchmarks compare against.
    pub fn scan_footprint_parry(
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

/// Drops from `scratch.beams` the grown boxes that lie wholly behind every
/// beam of the scan: the sensor's fan spans at most ±90° about the heading,
/// so a half-space behind the origin, about half the candidates, is out of
/// reach. Conservative: it runs only where every beam has a non-negative
/// component (1e-6 slack) along the fan's mean direction, and keeps a box
/// that the slack could reach.
fn drop_behind_fan(origin: &Point3<f32>, dirs: &[Vector3<f32>], max: f32, scratch: &mut Scratch) {
    let sum: Vector3<f32> = dirs.iter().sum();
    let Some(h) = sum.try_normalize(1e-6) else {
        return;
    };
    const SLACK: f32 = 1e-6;
    if dirs.iter().any(|d| d.dot(&h) < -SLACK) {
        return;
    }
    // The box's farthest reach along h, relative to the origin.
    let limit = -SLACK * max - 1e-4;
    scratch.beams.retain(|c| {
        let mut far = 0.0f32;
        for k in 0..3 {
            far += ((c.aabb.mins[k] - origin[k]) * h[k]).max((c.aabb.maxs[k] - origin[k]) * h[k]);
        }
        far >= limit
    });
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
        if self.parry_footprint {
            return self.scan_footprint_parry(origin, dirs, max, radius, out, scratch);
        }
        assert_eq!(dirs.len(), out.len(), "one output per beam");
        if !self.in_bounds(origin) {
            out.fill(0.0);
            return;
        }
        self.gather_footprint_candidates(origin, max, radius, scratch);
        drop_behind_fan(origin, dirs, max, scratch);
        self.compute_locals(origin, scratch);
        for (dir, r) in dirs.iter().zip(out.iter_mut()) {
            let frame = self.frame_exit(origin, dir).min(max);
            // Obstacles: the ball travels `t`, its front is at `t + radius`.
            let t = self.footprint_travel(origin, dir, (frame - radius).max(0.0), radius, scratch);
            *r = (t + radius).min(frame);
        }
    }

    /// The scan's candidates (`scratch.beams`), gathered once for all beams
    /// of the scan.
    fn gather_footprint_candidates(
        &self,
        origin: &Point3<f32>,
        max: f32,
        radius: f32,
        scratch: &mut Scratch,
    ) {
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
    }

    /// The local views of `scratch.beams` (`scratch.locals`), once per scan.
    fn compute_locals(&self, origin: &Point3<f32>, scratch: &mut Scratch) {
        scratch.locals.clear();
        let obstacles = &self.obstacles;
        scratch.locals.extend(
            scratch
                .beams
                .iter()
                .map(|c| Local::of(&obstacles[c.index as usize], origin)),
        );
    }

    /// How far the ball of `radius` travels along `dir` before it touches a
    /// candidate, or `bound` if it does not within `bound`: nearest grown
    /// box first, stopping at the first box that starts beyond the best
    /// touch so far.
    fn footprint_travel(
        &self,
        origin: &Point3<f32>,
        dir: &Vector3<f32>,
        bound: f32,
        radius: f32,
        scratch: &mut Scratch,
    ) -> f32 {
        let inv_d = Vector3::new(inv(dir.x), inv(dir.y), inv(dir.z));
        scratch.order.clear();
        for (k, c) in scratch.beams.iter().enumerate() {
            if let Some(t_box) = ray_aabb(origin, &inv_d, &c.aabb, bound) {
                scratch.order.push((t_box, k as u32));
            }
        }
        scratch.order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = bound;
        for &(t_box, k) in &scratch.order {
            if t_box > best {
                break;
            }
            let t = match scratch.locals[k as usize].cast(dir, radius, best) {
                Cast::Hit(t) => Some(t),
                Cast::Miss => None,
                Cast::Rim => {
                    // parry's GJK, behind the cheap culls of the parry path.
                    let c = &scratch.beams[k as usize];
                    let o = &self.obstacles[c.index as usize];
                    let ray = Ray::new(*origin, *dir);
                    if c.may_touch(o, &ray, best, radius, false) {
                        cast_grown(o, &ray, best, radius)
                    } else {
                        None
                    }
                }
            };
            if let Some(t) = t {
                best = best.min(t);
            }
        }
        best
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

    /// Culling only skips exact tests that cannot hit: the readings of the
    /// parry path are the same bit for bit (parry's GJK answers carry a
    /// tolerance, so a culling test that was too tight, or a different
    /// order, shows up here).
    #[test]
    fn footprint_parry_scan_is_bit_for_bit_the_unculled_scan() {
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
                    w.scan_footprint_parry(&p, &dirs, 10.0, radius, &mut out, &mut s);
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

#[cfg(test)]
mod closed_forms_agree_with_parry {
    use super::*;
    use crate::sensing::SensorConfig;
    use crate::world::generate::{generate, Knobs};
    use crate::world::Scenario;
    use rand::{Rng, SeedableRng};

    /// Tolerance of the comparison with parry's GJK answers (m): parry's
    /// GJK stops short of the surface by up to 9 mm on these beams (its
    /// answers are the shorter ones; the closed forms are checked against
    /// hand-computed answers in `exact.rs`).
    const TOL_M: f32 = 1e-2;

    /// The footprint beam's reading from the definition of the grown shapes
    /// (`exact::definition`), parry's answer for cones; `None` where a beam
    /// only grazes a shape, so either answer is right.
    fn reading_by_definition(
        w: &World,
        origin: &Point3<f32>,
        dir: &Vector3<f32>,
        max: f32,
        radius: f32,
    ) -> Option<f32> {
        use super::exact::definition::{box_gap, cylinder_gap, first_touch};
        let frame = w.frame_exit(origin, dir).min(max);
        let bound = (frame - radius).max(0.0);
        let (r, b) = (radius as f64, bound as f64);
        let mut best = bound;
        for o in &w.obstacles {
            let ray = Ray::new(*origin, *dir).inverse_transform_by(&o.pose);
            let (p, d) = (ray.origin.coords.map(f64::from), ray.dir.map(f64::from));
            let (p, d) = ([p.x, p.y, p.z], [d.x, d.y, d.z]);
            let touch = if let Some(c) = o.shape.as_cuboid() {
                let h = c.half_extents.map(f64::from);
                first_touch(|t| box_gap(p, d, [h.x, h.y, h.z], t) - r, b)
            } else if let Some(c) = o.shape.as_cylinder() {
                let (hh, cr) = (c.half_height as f64, c.radius as f64);
                first_touch(|t| cylinder_gap(p, d, hh, cr, t) - r, b)
            } else if let Some(ball) = o.shape.as_ball() {
                let rb = ball.radius as f64 + r;
                first_touch(|t| box_gap(p, d, [0.0; 3], t) - rb, b)
            } else {
                cast_grown(o, &Ray::new(*origin, *dir), bound, radius).map(|t| Some(t as f64))
            };
            match touch {
                Some(None) => return None,
                Some(Some(t)) => best = best.min(t as f32),
                None => {}
            }
        }
        Some((best + radius).min(frame))
    }

    /// 100 k footprint beams (35-beam scans from free origins, the sensor's
    /// 0.5 m footprint) in the sparse ENV-I..IV and the recalibrated
    /// built-ins (rows, blocks, slabs, bridges: long and thin boxes) read
    /// the same as parry's path within `TOL_M`. Where a reading moves by
    /// more, the beam grazes a surface: the
    /// closed form must read what the definition of the grown shapes says
    /// within 1 mm (parry's GJK is the one off there); where the definition
    /// cannot decide (a tangent), the closed form's readings with the
    /// footprint `TOL_M` wider and narrower must bracket parry's (within
    /// `TOL_M`), and at most one beam in 2 000 may be such a tangent.
    #[test]
    fn footprint_scan_matches_parry_on_100k_beams() {
        use crate::world::EnvKind;
        let (mut beams, mut near, mut grazing, mut parry_off) = (0, 0, 0, 0usize);
        let mut worst = 0.0f32;
        let radius = SensorConfig::default().beam_radius_m;
        // The sparse worlds (the built-ins these seeds were committed on,
        // before issue 8 recalibrated ENV-I..IV), then today's built-ins
        // with the same seeds (ENV-III seed 9 holds the grazing beam of
        // issue 9 that parry reads 6.6 cm short).
        let sparse = [
            include_str!("../../sitl/sparse/env-i.toml"),
            include_str!("../../sitl/sparse/env-ii.toml"),
            include_str!("../../sitl/sparse/env-iii.toml"),
            include_str!("../../sitl/sparse/env-iv.toml"),
        ]
        .map(|text| Scenario::from_toml_str(text, std::path::Path::new("sparse")).unwrap());
        let worlds = sparse
            .into_iter()
            .chain(EnvKind::ALL.map(EnvKind::scenario));
        for (k, scenario) in worlds.enumerate() {
            let seed = 7 + (k % 4) as u64;
            let w = generate(&scenario, seed, Knobs::default());
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut s = Scratch::default();
            let [hx, hy] = w.half_extent;
            let (mut new, mut old) = ([0.0f32; 35], [0.0f32; 35]);
            let (mut wide, mut narrow) = ([0.0f32; 35], [0.0f32; 35]);
            let mut scans = 0;
            while scans < 358 {
                let p = Point3::new(
                    rng.random_range(-hx + 5.0..hx - 5.0),
                    rng.random_range(-hy + 5.0..hy - 5.0),
                    rng.random_range(0.5..25.0),
                );
                if !w.sphere_is_free(&p, 0.4, &mut s) {
                    continue;
                }
                scans += 1;
                let dirs = SensorConfig::beam_directions(rng.random_range(-3.2..3.2));
                w.scan_footprint(&p, &dirs, 10.0, radius, &mut new, &mut s);
                w.scan_footprint_parry(&p, &dirs, 10.0, radius, &mut old, &mut s);
                for k in 0..35 {
                    beams += 1;
                    near += usize::from(old[k] < 10.0);
                    let diff = (new[k] - old[k]).abs();
                    if diff <= TOL_M {
                        worst = worst.max(diff);
                        continue;
                    }
                    // Where the definition decides, it decides; parry's GJK
                    // stops short by up to 7 cm on the long boxes of the
                    // recalibrated worlds (issue 9).
                    if let Some(truth) = reading_by_definition(&w, &p, &dirs[k], 10.0, radius) {
                        assert!(
                            (new[k] - truth).abs() < 1e-3,
                            "{}: beam {k} {:?} from {p:?}: closed form {}, by definition {truth}, parry {}",
                            w.name,
                            dirs[k],
                            new[k],
                            old[k]
                        );
                        parry_off += 1;
                        continue;
                    }
                    grazing += 1;
                    w.scan_footprint(&p, &dirs, 10.0, radius + TOL_M, &mut wide, &mut s);
                    w.scan_footprint(&p, &dirs, 10.0, radius - TOL_M, &mut narrow, &mut s);
                    assert!(
                        wide[k] - TOL_M <= old[k] && old[k] <= narrow[k] + TOL_M,
                        "{}: beam {k} {:?} from {p:?}: closed form {} ({} .. {}), parry {}",
                        w.name,
                        dirs[k],
                        new[k],
                        wide[k],
                        narrow[k],
                        old[k]
                    );
                }
            }
        }
        eprintln!(
            "{beams} beams, {near} read an obstacle or the frame, {parry_off} where parry is \
             off and the definition agrees, {grazing} grazing, worst {worst}"
        );
        assert!(beams >= 100_000);
        assert!(near > 10_000, "only {near} beams read something");
        assert!(
            grazing * 2_000 < beams,
            "{grazing} of {beams} beams differ by more than {TOL_M} m"
        );
    }
}
