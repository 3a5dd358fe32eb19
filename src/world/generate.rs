//! World generation: places a scenario's obstacle families with a seeded
//! generator. Each family draws from its own stream, so adding a family at the
//! end does not move the ones before it.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::scenario::{FamilyKind, FamilySpec, Interval, Scenario};
use super::{Obstacle, World};
use crate::error::InputError;
use crate::seed;

/// The knobs of the paper's sweeps (Fig. 10: density, Fig. 11: scale).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Knobs {
    /// Multiplies every family's count per km².
    pub density: f32,
    /// Multiplies the ground area (each side by its square root), at the
    /// same density; mission distances grow by the square root too.
    pub scale: f32,
}

impl Default for Knobs {
    fn default() -> Self {
        Knobs {
            density: 1.0,
            scale: 1.0,
        }
    }
}

impl Knobs {
    /// Largest accepted density multiplier.
    pub const MAX_DENSITY: f32 = 8.0;
    /// Largest accepted scale multiplier: 100 km² from the 1 km² ENVs (the
    /// scaling table of docs/benchmarks.md measures up to there).
    pub const MAX_SCALE: f32 = 100.0;

    /// Checks the knobs, naming the flag that is off.
    pub fn validated(self) -> Result<Self, InputError> {
        if !(self.density.is_finite() && (0.0..=Self::MAX_DENSITY).contains(&self.density)) {
            return Err(InputError::invalid(
                "--density",
                format!("{} is outside [0, {}]", self.density, Self::MAX_DENSITY),
            ));
        }
        if !(self.scale.is_finite() && self.scale >= 0.05 && self.scale <= Self::MAX_SCALE) {
            return Err(InputError::invalid(
                "--scale",
                format!("{} is outside [0.05, {}]", self.scale, Self::MAX_SCALE),
            ));
        }
        Ok(self)
    }
}

/// Circles already placed, hashed on a coarse grid, for spacing tests.
///
/// Each cell keeps its circles by value, and the cells are 32 m: a spacing
/// test reads 1-4 short contiguous lists. With 16 m cells holding indices
/// into one array of circles, a 100 km² world spent 2 s of generation on
/// cache misses (a test read about 25 cell headers and a circle per entry,
/// scattered over megabytes), against 1.5 ms for 1 km². The answers are the
/// same (the same predicate over the same circles), so the worlds are too.
struct Placement {
    cell: f32,
    half: [f32; 2],
    dims: [usize; 2],
    cells: Vec<Vec<[f32; 3]>>,
}

impl Placement {
    fn new(half: [f32; 2]) -> Self {
        let cell = 32.0;
        let dims = [
            ((2.0 * half[0] / cell).ceil() as usize).max(1),
            ((2.0 * half[1] / cell).ceil() as usize).max(1),
        ];
        Placement {
            cell,
            half,
            dims,
            cells: vec![Vec::new(); dims[0] * dims[1]],
        }
    }

    fn range(
        &self,
        x: f32,
        y: f32,
        r: f32,
    ) -> (
        std::ops::RangeInclusive<usize>,
        std::ops::RangeInclusive<usize>,
    ) {
        let f =
            |v: f32, h: f32, n: usize| (((v + h) / self.cell).floor().max(0.0) as usize).min(n - 1);
        (
            f(x - r, self.half[0], self.dims[0])..=f(x + r, self.half[0], self.dims[0]),
            f(y - r, self.half[1], self.dims[1])..=f(y + r, self.half[1], self.dims[1]),
        )
    }

    fn is_free(&self, x: f32, y: f32, r: f32, gap: f32) -> bool {
        let (ri, rj) = self.range(x, y, r + gap);
        for i in ri {
            for j in rj.clone() {
                for &[cx, cy, cr] in &self.cells[i * self.dims[1] + j] {
                    let need = r + cr + gap;
                    if (cx - x).powi(2) + (cy - y).powi(2) < need * need {
                        return false;
                    }
                }
            }
        }
        true
    }

    fn insert(&mut self, x: f32, y: f32, r: f32) {
        let (ri, rj) = self.range(x, y, r);
        for i in ri {
            for j in rj.clone() {
                self.cells[i * self.dims[1] + j].push([x, y, r]);
            }
        }
    }
}

fn draw(rng: &mut ChaCha8Rng, iv: Interval) -> f32 {
    if iv.hi() > iv.lo() {
        rng.random_range(iv.lo()..=iv.hi())
    } else {
        iv.lo()
    }
}

/// A wall from local point `a` to `b` (m), `thickness` thick and `height`
/// tall, in a structure centred at `(x, y)` and turned by `yaw`.
#[allow(clippy::too_many_arguments)]
fn wall_part(
    x: f32,
    y: f32,
    yaw: f32,
    a: [f32; 2],
    b: [f32; 2],
    thickness: f32,
    height: f32,
    family: FamilyKind,
    structure: u32,
) -> Obstacle {
    let (s, c) = yaw.sin_cos();
    let mid = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let part_yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
    let wx = x + c * mid[0] - s * mid[1];
    let wy = y + s * mid[0] + c * mid[1];
    Obstacle::cuboid_on_ground(
        wx,
        wy,
        yaw + part_yaw,
        [0.5 * (len + thickness), 0.5 * thickness, 0.5 * height],
        family,
        structure,
    )
}

/// Builds the parts of a structure once its centre `(x, y)` is chosen.
type Builder = Box<dyn Fn(f32, f32) -> Vec<Obstacle>>;

/// The parts of one structure of `spec` at `(x, y)`, and its bounding radius
/// on the ground plane, drawn from `rng`.
fn structure(spec: &FamilySpec, rng: &mut ChaCha8Rng, structure: u32) -> (f32, Builder) {
    let kind = spec.kind;
    let yaw = if spec.aligned {
        [
            0.0,
            std::f32::consts::FRAC_PI_2,
            std::f32::consts::PI,
            -std::f32::consts::FRAC_PI_2,
        ][rng.random_range(0..4)]
    } else {
        rng.random_range(-std::f32::consts::PI..std::f32::consts::PI)
    };
    let size = draw(rng, spec.size_m);
    let height = draw(rng, spec.height_m);
    let length = draw(rng, spec.length_m.unwrap_or(spec.size_m));
    let thick = draw(rng, spec.thickness_m.unwrap_or(Interval([0.4, 1.0])));
    let canopy = draw(rng, spec.canopy_m.unwrap_or(Interval([1.5, 3.5])));
    let gate = draw(rng, spec.gate_m.unwrap_or(Interval([5.0, 8.0])));
    let id = structure;
    match kind {
        FamilyKind::Cylinder => (
            size,
            Box::new(move |x, y| {
                vec![Obstacle::vertical_cylinder(
                    x, y, 0.0, size, height, kind, id,
                )]
            }),
        ),
        FamilyKind::Cone => (
            size,
            Box::new(move |x, y| vec![Obstacle::vertical_cone(x, y, 0.0, size, height, kind, id)]),
        ),
        FamilyKind::Tree => (
            size.max(canopy),
            Box::new(move |x, y| {
                vec![
                    Obstacle::vertical_cylinder(x, y, 0.0, size, height, kind, id),
                    Obstacle::ball(x, y, height + 0.5 * canopy, canopy, kind, id),
                ]
            }),
        ),
        FamilyKind::Ball => {
            let z = height.max(size);
            (
                size,
                Box::new(move |x, y| vec![Obstacle::ball(x, y, z, size, kind, id)]),
            )
        }
        FamilyKind::Cuboid => (
            0.5 * (size * size + length * length).sqrt(),
            Box::new(move |x, y| {
                vec![Obstacle::cuboid_on_ground(
                    x,
                    y,
                    yaw,
                    [0.5 * size, 0.5 * length, 0.5 * height],
                    kind,
                    id,
                )]
            }),
        ),
        FamilyKind::Wall => (
            0.5 * (size + thick),
            Box::new(move |x, y| {
                vec![wall_part(
                    x,
                    y,
                    yaw,
                    [-0.5 * size, 0.0],
                    [0.5 * size, 0.0],
                    thick,
                    height,
                    kind,
                    id,
                )]
            }),
        ),
        FamilyKind::LWall => {
            // Corner at local (-a/2, -b/2); arms along +x and +y.
            let (a, b) = (size, length);
            let c = [-0.5 * a, -0.5 * b];
            (
                0.5 * (a * a + b * b).sqrt() + thick,
                Box::new(move |x, y| {
                    vec![
                        wall_part(x, y, yaw, c, [0.5 * a, c[1]], thick, height, kind, id),
                        wall_part(x, y, yaw, c, [c[0], 0.5 * b], thick, height, kind, id),
                    ]
                }),
            )
        }
        FamilyKind::UWall => {
            // Back wall at local x = -d/2, opening towards +x.
            let (w, d) = (size, length);
            (
                0.5 * (w * w + d * d).sqrt() + thick,
                Box::new(move |x, y| {
                    let (bx, fx, hy) = (-0.5 * d, 0.5 * d, 0.5 * w);
                    vec![
                        wall_part(x, y, yaw, [bx, -hy], [bx, hy], thick, height, kind, id),
                        wall_part(x, y, yaw, [bx, -hy], [fx, -hy], thick, height, kind, id),
                        wall_part(x, y, yaw, [bx, hy], [fx, hy], thick, height, kind, id),
                    ]
                }),
            )
        }
        FamilyKind::Courtyard => {
            let h = 0.5 * size;
            let g = 0.5 * gate.min(0.6 * size);
            (
                h * std::f32::consts::SQRT_2 + thick,
                Box::new(move |x, y| {
                    vec![
                        wall_part(x, y, yaw, [-h, -h], [-h, h], thick, height, kind, id),
                        wall_part(x, y, yaw, [-h, -h], [h, -h], thick, height, kind, id),
                        wall_part(x, y, yaw, [-h, h], [h, h], thick, height, kind, id),
                        wall_part(x, y, yaw, [h, -h], [h, -g], thick, height, kind, id),
                        wall_part(x, y, yaw, [h, g], [h, h], thick, height, kind, id),
                    ]
                }),
            )
        }
    }
}

/// Generates the world of `scenario` for `seed` under `knobs`.
pub fn generate(scenario: &Scenario, seed: u64, knobs: Knobs) -> World {
    let side = knobs.scale.sqrt();
    let half = [
        0.5 * scenario.size_m[0] * side,
        0.5 * scenario.size_m[1] * side,
    ];
    let area_km2 = 4.0 * half[0] * half[1] / 1e6;
    let mut placement = Placement::new(half);
    let mut obstacles = Vec::new();
    let mut next_structure = 0u32;
    for (fi, spec) in scenario.families.iter().enumerate() {
        let mut rng = seed::world_family(seed, fi);
        let count = (spec.per_km2 * area_km2 * knobs.density).round() as usize;
        for _ in 0..count {
            let (radius, build) = structure(spec, &mut rng, next_structure);
            for _attempt in 0..30 {
                let mx = (half[0] - radius).max(0.0);
                let my = (half[1] - radius).max(0.0);
                let x = rng.random_range(-mx..=mx);
                let y = rng.random_range(-my..=my);
                if placement.is_free(x, y, radius, spec.gap_m) {
                    placement.insert(x, y, radius);
                    obstacles.extend(build(x, y));
                    next_structure += 1;
                    break;
                }
            }
        }
    }
    World::new(scenario.name.clone(), half, scenario.ceiling_m, obstacles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::EnvKind;

    #[test]
    fn same_seed_same_world_other_seed_other_world() {
        let s = EnvKind::IV.scenario();
        let a = generate(&s, 7, Knobs::default());
        let b = generate(&s, 7, Knobs::default());
        let c = generate(&s, 8, Knobs::default());
        assert_eq!(a.obstacles().len(), b.obstacles().len());
        for (p, q) in a.obstacles().iter().zip(b.obstacles()) {
            assert_eq!(p.pose, q.pose);
            assert_eq!(p.aabb, q.aabb);
        }
        let differs = a.obstacles().len() != c.obstacles().len()
            || a.obstacles()
                .iter()
                .zip(c.obstacles())
                .any(|(p, q)| p.pose != q.pose);
        assert!(differs);
    }

    #[test]
    fn envs_are_big_and_iv_is_most_covered() {
        let cov: Vec<f32> = EnvKind::ALL
            .iter()
            .map(|e| {
                let w = generate(&e.scenario(), 1, Knobs::default());
                assert!(w.area_m2() >= 1.0e6, "{} is {} m²", w.name, w.area_m2());
                w.coverage()
            })
            .collect();
        for c in &cov[..3] {
            assert!(cov[3] > *c, "coverages {cov:?}");
        }
    }

    #[test]
    fn density_and_scale_change_counts() {
        let s = EnvKind::I.scenario();
        let base = generate(&s, 3, Knobs::default()).obstacles().len() as f32;
        let dense = generate(
            &s,
            3,
            Knobs {
                density: 2.0,
                scale: 1.0,
            },
        )
        .obstacles()
        .len() as f32;
        let big = generate(
            &s,
            3,
            Knobs {
                density: 1.0,
                scale: 2.0,
            },
        );
        assert!(dense > 1.7 * base, "{dense} vs {base}");
        assert!(big.obstacles().len() as f32 > 1.7 * base);
        assert!((big.area_m2() - 2.0e6).abs() < 1.0);
        assert!(Knobs {
            density: -1.0,
            scale: 1.0
        }
        .validated()
        .is_err());
        assert!(Knobs {
            density: 1.0,
            scale: f32::NAN
        }
        .validated()
        .is_err());
        assert!(Knobs {
            density: 1.0,
            scale: 1000.0
        }
        .validated()
        .is_err());
    }
}
