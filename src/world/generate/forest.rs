//! The stand families: thickets (a disc of stems whose canopies merge)
//! and forest bays (a horseshoe of thicket around a clearing, open on one
//! side: a dead end). A stem is a trunk (cylinder) under a canopy (ball),
//! as a `tree`, so the closed-form beam tests answer for them.
//!
//! Stems stand on a jittered square lattice rather than by rejection
//! against each other: one draw per stem, and the lattice bounds the
//! closest two stems from below (half the pitch), so every gap between
//! trunks stays passable (the scenario check refuses densities where it
//! would not).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{draw, Builder, Drawn, Footprint};
use crate::world::scenario::{FamilyKind, FamilySpec, Interval};
use crate::world::Obstacle;

/// How far a stem may move off its lattice point, as a fraction of the
/// pitch along each axis.
const JITTER: f32 = 0.25;

/// One stem: local position, trunk radius and height, canopy radius.
#[derive(Debug, Clone, Copy)]
struct Stem {
    at: [f32; 2],
    trunk: f32,
    height: f32,
    canopy: f32,
}

/// The structure of a stand family; see [`super::structure`].
pub(super) fn structure(
    spec: &FamilySpec,
    d: Drawn,
    rng: &mut ChaCha8Rng,
    id: u32,
) -> (Footprint, Builder) {
    let kind = spec.kind;
    let per_ha = spec.stems_per_ha.unwrap_or(400.0);
    let pitch = (1.0e4 / per_ha).sqrt();
    let outer = d.size;
    let trunk_iv = spec.thickness_m.unwrap_or(Interval([0.15, 0.3]));
    let canopy_iv = spec.canopy_m.unwrap_or(Interval([1.5, 3.0]));
    // Bays: a ring `length` wide, with a corridor `gate` wide (plus the
    // widest canopy and trunk on each side) cut through it along local +x.
    let inner = if kind == FamilyKind::Bay {
        (outer - d.length).max(0.0)
    } else {
        0.0
    };
    let corridor = 0.5 * d.gate + canopy_iv.hi() + trunk_iv.hi();
    let (s, c) = d.yaw.sin_cos();
    let n = (outer / pitch).ceil() as i32;
    let mut stems = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            let jx = rng.random_range(-JITTER..=JITTER);
            let jy = rng.random_range(-JITTER..=JITTER);
            let (lx, ly) = ((i as f32 + jx) * pitch, (j as f32 + jy) * pitch);
            let r = (lx * lx + ly * ly).sqrt();
            if r > outer || r < inner {
                continue;
            }
            if kind == FamilyKind::Bay && lx > 0.0 && ly.abs() < corridor {
                continue;
            }
            stems.push(Stem {
                at: [c * lx - s * ly, s * lx + c * ly],
                trunk: draw(rng, trunk_iv),
                height: draw(rng, spec.height_m),
                canopy: draw(rng, canopy_iv),
            });
        }
    }
    let build: Builder = Box::new(move |x, y| {
        stems
            .iter()
            .flat_map(|t| {
                let (sx, sy) = (x + t.at[0], y + t.at[1]);
                [
                    Obstacle::vertical_cylinder(sx, sy, 0.0, t.trunk, t.height, kind, id),
                    Obstacle::ball(sx, sy, t.height + 0.5 * t.canopy, t.canopy, kind, id),
                ]
            })
            .collect()
    });
    (Footprint::Circle(outer + canopy_iv.hi()), build)
}
