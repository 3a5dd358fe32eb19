//! Closed-form ray tests against obstacles grown by a ball (the footprint
//! beams of `beam.rs`), in the obstacle's own frame. They replace parry's
//! GJK ray cast against `RoundShape`s, which was most of an env step.
//!
//! Written by hand because parry answers these shapes only through GJK.
//! Every test here takes a unit direction, an origin in the obstacle's frame
//! and a bound `max`, and returns the ball's travel to the first touch, as
//! parry's `cast_local_ray(.., max, solid = true)` does (0 when the origin
//! already lies inside):
//!
//! - a rounded box: the slab test of the box grown by the radius gives the
//!   entry; where that entry point lies on a flat face it is the answer;
//!   otherwise the answer is on the edge cylinders or the corner spheres
//!   (the ray cannot pass from the gap beside a rounded edge into the flat
//!   part of a face without first touching that edge, whose disk covers the
//!   face's border). Mirrored into the octant of the entry point, those are
//!   the features at `+h` and, along each coordinate the ray moves towards
//!   `-h` in, the ones at `-h` as well: a grazing ray can run beside an edge
//!   past the middle of a long row or a thin slab and touch the far end's
//!   corner first;
//! - a rounded vertical cylinder (parry's axis is local y): the grown
//!   cylinder (radius and half height both grown) gives the entry; on the
//!   side or on a cap it is the answer. Where the entry falls on the rim
//!   (the quarter torus around each cap's edge, a quartic), the test says
//!   [`Cast::Rim`] and the caller asks parry: rims are rare (a cap is the
//!   top of a trunk or a tower, or below ground) and a quartic solver is
//!   more code than those few calls are worth;
//! - a ball: the ball grown by the radius, a quadratic.

use nalgebra::{Point3, Vector3};

/// What a closed-form test found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Cast {
    /// The ball touches after travelling this far (within the bound).
    Hit(f32),
    /// No touch within the bound.
    Miss,
    /// The entry lies on a cylinder's rim: ask parry.
    Rim,
}

impl Cast {
    fn from_t(t: f32, max: f32) -> Self {
        if t <= max {
            Cast::Hit(t.max(0.0))
        } else {
            Cast::Miss
        }
    }
}

/// Entry `[t0, t1]` of the ray into the box `[-h, h]` within `[0, max]`.
#[inline]
fn slab(o: &Point3<f32>, d: &Vector3<f32>, h: &Vector3<f32>, max: f32) -> Option<(f32, f32)> {
    let (mut t0, mut t1) = (0.0f32, max);
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k].abs() > h[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let (a, b) = ((-h[k] - o[k]) * inv, (h[k] - o[k]) * inv);
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        t0 = t0.max(lo);
        t1 = t1.min(hi);
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
}

/// Where the ray `oc + t d` comes closest to the origin of its `N`
/// coordinates (`tc`), and the squared distance there (`q2`). Computed from
/// the closest point itself rather than from `b² - a c`, which cancels
/// catastrophically in f32 for a grazing ray that starts metres away.
#[inline]
fn closest<const N: usize>(oc: [f32; N], d: [f32; N]) -> (f32, f32, f32) {
    let a: f32 = d.iter().map(|v| v * v).sum();
    let b: f32 = oc.iter().zip(&d).map(|(o, v)| o * v).sum();
    let tc = if a > 0.0 { -b / a } else { 0.0 };
    let q2 = oc.iter().zip(&d).map(|(o, v)| (o + tc * v).powi(2)).sum();
    (a, tc, q2)
}

/// First entry `t >= 0` of the ray `oc + t d` into the ball (`N = 3`) or
/// infinite cylinder (`N = 2`, the coordinates across its axis) of squared
/// radius `r2` about the origin, for an origin outside it; `None` otherwise
/// (from inside an edge's infinite cylinder the corner sphere answers, see
/// [`rounded_cuboid`]).
#[inline]
fn entry_root<const N: usize>(oc: [f32; N], d: [f32; N], r2: f32) -> Option<f32> {
    let (a, tc, q2) = closest(oc, d);
    let c0: f32 = oc.iter().map(|v| v * v).sum();
    if a <= 0.0 || tc <= 0.0 || c0 <= r2 || q2 > r2 {
        return None;
    }
    Some((tc - ((r2 - q2) / a).sqrt()).max(0.0))
}

/// The ray cast against the box of half extents `h` grown by `r`.
pub(super) fn rounded_cuboid(
    o: &Point3<f32>,
    d: &Vector3<f32>,
    h: &Vector3<f32>,
    r: f32,
    max: f32,
) -> Cast {
    // Inside already: the distance to the box is at most `r`.
    let outside = o.coords.abs() - h;
    let out = outside.sup(&Vector3::zeros());
    if out.norm_squared() <= r * r {
        return Cast::Hit(0.0);
    }
    let Some((t0, _)) = slab(o, d, &h.add_scalar(r), max) else {
        return Cast::Miss;
    };
    // Work in the octant of the entry point (mirror the ray into it).
    let p = o + d * t0;
    let s = p.coords.map(|v| if v < 0.0 { -1.0 } else { 1.0 });
    let (o, d) = (o.coords.component_mul(&s), d.component_mul(&s));
    let p = p.coords.component_mul(&s);
    let beyond = [p.x > h.x, p.y > h.y, p.z > h.z];
    if beyond.iter().filter(|&&b| b).count() <= 1 {
        return Cast::Hit(t0);
    }
    Cast::from_t(edges_and_corners(&o, &d, h, r), max)
}

/// The first touch of the ray (mirrored into the octant of its entry into
/// the grown box) on the edge cylinders and corner spheres of the box of
/// half extents `h` rounded by `r`; infinite if none.
fn edges_and_corners(o: &Vector3<f32>, d: &Vector3<f32>, h: &Vector3<f32>, r: f32) -> f32 {
    // Edges along each axis k (at the corner's two other coordinates),
    // then the corner spheres. A grazing ray can run through the gap beside
    // one edge past the middle of the box (a long row, a thin slab) and
    // touch an edge or corner on the far side first: along each coordinate
    // the ray moves towards `-h` in, the features there count too.
    let r2 = r * r;
    let sides = |k: usize| -> &'static [f32] {
        if d[k] < 0.0 {
            &[1.0, -1.0]
        } else {
            &[1.0]
        }
    };
    let mut best = f32::INFINITY;
    for k in 0..3 {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        for &si in sides(i) {
            for &sj in sides(j) {
                let oc = [o[i] - si * h[i], o[j] - sj * h[j]];
                if let Some(t) = entry_root(oc, [d[i], d[j]], r2) {
                    if t < best && (o[k] + d[k] * t).abs() <= h[k] {
                        best = t;
                    }
                }
            }
        }
    }
    for &sx in sides(0) {
        for &sy in sides(1) {
            for &sz in sides(2) {
                let oc = [o.x - sx * h.x, o.y - sy * h.y, o.z - sz * h.z];
                if let Some(t) = entry_root(oc, [d.x, d.y, d.z], r2) {
                    best = best.min(t);
                }
            }
        }
    }
    best
}

/// The ray cast against the cylinder of axis y, `half_height` and `radius`,
/// grown by `r`; [`Cast::Rim`] where the answer is on a rim (see the module
/// documentation).
pub(super) fn rounded_cylinder(
    o: &Point3<f32>,
    d: &Vector3<f32>,
    half_height: f32,
    radius: f32,
    r: f32,
    max: f32,
) -> Cast {
    let (rg, hg) = (radius + r, half_height + r);
    let (mut t0, mut t1) = (0.0f32, max);
    // The slab |y| <= hg.
    if d.y == 0.0 {
        if o.y.abs() > hg {
            return Cast::Miss;
        }
    } else {
        let inv = 1.0 / d.y;
        let (a, b) = ((-hg - o.y) * inv, (hg - o.y) * inv);
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        t0 = t0.max(lo);
        t1 = t1.min(hi);
    }
    // The infinite cylinder x² + z² <= rg².
    let (a, tc, q2) = closest([o.x, o.z], [d.x, d.z]);
    if q2 > rg * rg {
        return Cast::Miss;
    }
    if a > 0.0 {
        let half = ((rg * rg - q2) / a).sqrt();
        t0 = t0.max(tc - half);
        t1 = t1.min(tc + half);
    }
    if t0 > t1 {
        return Cast::Miss;
    }
    let p = o + d * t0;
    if p.y.abs() <= half_height || p.x * p.x + p.z * p.z <= radius * radius {
        Cast::Hit(t0)
    } else {
        Cast::Rim
    }
}

/// The ray cast against the ball of `radius` at the origin grown by `r`.
pub(super) fn grown_ball(o: &Point3<f32>, d: &Vector3<f32>, radius: f32, r: f32, max: f32) -> Cast {
    let rg = radius + r;
    if o.coords.norm_squared() <= rg * rg {
        return Cast::Hit(0.0);
    }
    match entry_root([o.x, o.y, o.z], [d.x, d.y, d.z], rg * rg) {
        Some(t) => Cast::from_t(t, max),
        None => Cast::Miss,
    }
}

/// The first touch from the definition of a grown shape (the points within
/// the footprint's radius of it), for the tests: independent of the closed
/// forms above and of parry.
#[cfg(test)]
pub(super) mod definition {
    /// Distance to the box of half extents `h` from the ray's point at `t`.
    pub fn box_gap(o: [f64; 3], d: [f64; 3], h: [f64; 3], t: f64) -> f64 {
        (0..3)
            .map(|k| ((o[k] + t * d[k]).abs() - h[k]).max(0.0).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// Distance to the cylinder of axis y from the ray's point at `t`.
    pub fn cylinder_gap(o: [f64; 3], d: [f64; 3], half: f64, radius: f64, t: f64) -> f64 {
        let p = [0, 1, 2].map(|k| o[k] + t * d[k]);
        let across = (p[0].hypot(p[2]) - radius).max(0.0);
        across.hypot((p[1].abs() - half).max(0.0))
    }

    /// The first `t` in `[0, max]` where `gap(t) <= 0`, for a `gap` convex
    /// in `t` (the distance to a convex shape, less the radius): the
    /// minimum by ternary search, the first touch before it by bisection.
    /// `None` for a miss; `Some(None)` where the ray only grazes (the
    /// minimum is within 0.1 mm of zero, so either answer is right).
    pub fn first_touch(gap: impl Fn(f64) -> f64, max: f64) -> Option<Option<f64>> {
        if gap(0.0) <= 0.0 {
            return Some(Some(0.0));
        }
        let (mut a, mut b) = (0.0, max);
        for _ in 0..200 {
            let (m1, m2) = (a + (b - a) / 3.0, b - (b - a) / 3.0);
            if gap(m1) <= gap(m2) {
                b = m2;
            } else {
                a = m1;
            }
        }
        let low = gap(a);
        if low.abs() < 1e-4 {
            return Some(None);
        }
        if low > 0.0 {
            return None;
        }
        let (mut lo, mut hi) = (0.0, a);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if gap(mid) <= 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some(Some(hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hit(c: Cast) -> f32 {
        match c {
            Cast::Hit(t) => t,
            other => panic!("expected a hit, got {other:?}"),
        }
    }

    #[test]
    fn rounded_box_faces_edges_corners_and_inside() {
        let h = Vector3::new(1.0, 2.0, 3.0);
        let x = Vector3::x();
        // Flat face: the grown face at x = 1.5.
        let t = hit(rounded_cuboid(
            &Point3::new(-5.0, 0.0, 0.0),
            &x,
            &h,
            0.5,
            10.0,
        ));
        assert!((t - 3.5).abs() < 1e-6, "{t}");
        // Along the edge line y = 2.3, z = 0: the edge cylinder (axis z)
        // at (1, 2) is reached where (x - 1)² + 0.09 = 0.25.
        let t = hit(rounded_cuboid(
            &Point3::new(5.0, 2.3, 0.0),
            &-x,
            &h,
            0.5,
            10.0,
        ));
        assert!((t - (4.0 - 0.4)).abs() < 1e-5, "{t}");
        // Towards the corner (1, 2, 3) along the diagonal: the sphere.
        let d = Vector3::new(-1.0, -1.0, -1.0).normalize();
        let o = Point3::new(1.0, 2.0, 3.0) - d * 5.0;
        let t = hit(rounded_cuboid(&o, &d, &h, 0.5, 10.0));
        assert!((t - 4.5).abs() < 1e-5, "{t}");
        // Past the corner's sphere, inside the grown box's corner: a miss.
        let o = Point3::new(1.45, 2.45, -10.0);
        assert_eq!(rounded_cuboid(&o, &Vector3::z(), &h, 0.5, 30.0), Cast::Miss);
        // Inside, and too short.
        assert_eq!(
            rounded_cuboid(&Point3::new(1.2, 0.0, 0.0), &x, &h, 0.5, 1.0),
            Cast::Hit(0.0)
        );
        assert_eq!(
            rounded_cuboid(&Point3::new(-5.0, 0.0, 0.0), &x, &h, 0.5, 3.0),
            Cast::Miss
        );
    }

    #[test]
    fn rounded_cylinder_side_cap_rim_and_ball() {
        // Axis y, half height 4, radius 1, grown by 0.5.
        let t = hit(rounded_cylinder(
            &Point3::new(-5.0, 0.0, 0.0),
            &Vector3::x(),
            4.0,
            1.0,
            0.5,
            10.0,
        ));
        assert!((t - 3.5).abs() < 1e-6, "{t}");
        let t = hit(rounded_cylinder(
            &Point3::new(0.3, 10.0, 0.0),
            &-Vector3::y(),
            4.0,
            1.0,
            0.5,
            10.0,
        ));
        assert!((t - 5.5).abs() < 1e-6, "{t}");
        let c = rounded_cylinder(
            &Point3::new(1.3, 10.0, 0.0),
            &-Vector3::y(),
            4.0,
            1.0,
            0.5,
            10.0,
        );
        assert_eq!(c, Cast::Rim);
        let c = rounded_cylinder(
            &Point3::new(1.6, 10.0, 0.0),
            &-Vector3::y(),
            4.0,
            1.0,
            0.5,
            10.0,
        );
        assert_eq!(c, Cast::Miss);
        let t = hit(grown_ball(
            &Point3::new(0.0, 0.0, -5.0),
            &Vector3::z(),
            1.0,
            0.5,
            10.0,
        ));
        assert!((t - 3.5).abs() < 1e-6, "{t}");
        assert_eq!(
            grown_ball(&Point3::new(0.0, 0.0, 5.0), &Vector3::z(), 1.0, 0.5, 10.0),
            Cast::Miss
        );
    }

    /// 200 k rays aimed at random points beside the edges and corners of
    /// long, thin and flat boxes (rows, slabs, decks) read what the
    /// definition of the rounded box says, within 1 mm (or, for a ray all
    /// but parallel to the surface, a point on it within 0.1 mm). Independent
    /// of parry.
    #[test]
    fn rounded_box_matches_its_definition_on_grazing_rays() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut checked, mut hits) = (0usize, 0usize);
        for _ in 0..200_000 {
            let h = Vector3::new(
                rng.random_range(0.05..30.0f32),
                rng.random_range(0.05..8.0f32),
                rng.random_range(0.05..15.0f32),
            );
            let r = rng.random_range(0.1..0.8f32);
            // A target just outside or inside the rounded surface near an
            // edge or a corner, and an origin up to 12 m away.
            let target = Vector3::from_fn(|k, _| {
                let s = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let along = rng.random_range(-1.0..1.0f32) * h[k];
                let off = h[k] + rng.random_range(0.0..1.2f32) * r;
                s * if rng.random_bool(0.3) { along } else { off }
            });
            let d = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0f32));
            let Some(d) = d.try_normalize(1e-3) else {
                continue;
            };
            let o = Point3::from(target - d * rng.random_range(0.5..12.0f32));
            let max = 15.0f32;
            let f = |v: &Vector3<f32>| [v.x as f64, v.y as f64, v.z as f64];
            let (o64, d64, h64) = (f(&o.coords), f(&d), f(&h));
            let gap = |t: f64| definition::box_gap(o64, d64, h64, t) - r as f64;
            let want = definition::first_touch(gap, max as f64);
            let got = rounded_cuboid(&o, &d, &h, r, max);
            match (want, got) {
                (Some(None), _) => continue,
                (None, Cast::Miss) => {}
                (Some(Some(t)), Cast::Hit(g)) => {
                    // A ray all but parallel to the surface: f32 rounding
                    // (~1e-6 m at 20 m) moves the touch along it by that
                    // over the sine of the angle; then the reading is right
                    // if it lies on the surface and the ray stays at its
                    // skin in between (not the exit root).
                    let g = g as f64;
                    let grazing = gap(g).abs() < 1e-4 && gap(0.5 * (t + g)) > -1e-4;
                    assert!(
                        (t - g).abs() < 1e-3 || grazing,
                        "{o:?} {d:?} h {h:?} r {r}: {g} vs {t}"
                    );
                    hits += 1;
                }
                _ => panic!("{o:?} {d:?} h {h:?} r {r}: {got:?} vs {want:?}"),
            }
            checked += 1;
        }
        assert!(checked > 150_000 && hits > 50_000, "{checked} {hits}");
    }
}
