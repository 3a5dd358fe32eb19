//! The built families: rows of buildings, perimeter blocks around a
//! courtyard, U-shaped blocks (alleys and open courtyards), and what spans
//! the air (slabs, bridges). All are boxes, so the closed-form beam tests
//! of `exact.rs` answer for them.
//!
//! Local frame of a structure: x along its length (rows) or depth
//! (U-blocks), y across; the structure is turned by its yaw about its
//! centre.

use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{draw, to_world, Builder, Drawn, Footprint};
use crate::world::scenario::{FamilyKind, FamilySpec, Interval};
use crate::world::Obstacle;

/// One box of a structure in its local frame: centre, half extents on the
/// ground, bottom and height.
#[derive(Debug, Clone, Copy)]
struct Part {
    centre: [f32; 2],
    half: [f32; 2],
    z0: f32,
    height: f32,
}

impl Part {
    /// A box spanning `[a, b]` along one local axis (`along_x`) at `fixed`
    /// on the other, `depth` across.
    fn strip(along_x: bool, fixed: f32, a: f32, b: f32, depth: f32, height: f32) -> Self {
        let (mid, len) = (0.5 * (a + b), 0.5 * (b - a).abs());
        let (centre, half) = if along_x {
            ([mid, fixed], [len, 0.5 * depth])
        } else {
            ([fixed, mid], [0.5 * depth, len])
        };
        Part {
            centre,
            half,
            z0: 0.0,
            height,
        }
    }
}

/// The builder that stands `parts` at `(x, y)` turned by `yaw`.
fn builder(parts: Vec<Part>, yaw: f32, kind: FamilyKind, id: u32) -> Builder {
    Box::new(move |x, y| {
        parts
            .iter()
            .filter(|p| p.half[0] > 0.05 && p.half[1] > 0.05)
            .map(|p| {
                let [wx, wy] = to_world(x, y, yaw, p.centre[0], p.centre[1]);
                Obstacle::cuboid_from(
                    wx,
                    wy,
                    p.z0,
                    yaw,
                    [p.half[0], p.half[1], 0.5 * p.height],
                    kind,
                    id,
                )
            })
            .collect()
    })
}

/// Cuts gaps of width `gate` out of the span `[a, b]` at `n` random places
/// (at least `margin` from each end), returning the solid pieces.
fn cut(rng: &mut ChaCha8Rng, a: f32, b: f32, n: usize, gate: f32, margin: f32) -> Vec<[f32; 2]> {
    let room = (b - a) - 2.0 * margin - n as f32 * gate;
    if n == 0 || room < 0.0 {
        return vec![[a, b]];
    }
    // n gap starts in the free room, sorted: the pieces between them are
    // random, the gaps exactly `gate` wide.
    let mut starts: Vec<f32> = (0..n).map(|_| rng.random_range(0.0..=room)).collect();
    starts.sort_by(f32::total_cmp);
    let mut pieces = Vec::with_capacity(n + 1);
    let mut at = a;
    for (k, s) in starts.iter().enumerate() {
        let g0 = a + margin + s + k as f32 * gate;
        pieces.push([at, g0]);
        at = g0 + gate;
    }
    pieces.push([at, b]);
    pieces
}

/// A count drawn from `openings` (rounded), or `default`.
fn count(rng: &mut ChaCha8Rng, openings: Option<Interval>, default: usize) -> usize {
    openings.map_or(default, |o| draw(rng, o).round().max(0.0) as usize)
}

/// The structure of a built family; see [`super::structure`].
pub(super) fn structure(
    spec: &FamilySpec,
    d: Drawn,
    rng: &mut ChaCha8Rng,
    id: u32,
) -> (Footprint, Builder) {
    let kind = spec.kind;
    let mut h = || draw(rng, spec.height_m);
    let heights: Vec<f32> = (0..8).map(|_| h()).collect();
    let parts = match kind {
        FamilyKind::Row => row(spec, d, rng, &heights),
        FamilyKind::Block => block(spec, d, rng, &heights),
        FamilyKind::UBlock => u_block(spec, d, rng, &heights),
        FamilyKind::Slab => vec![Part {
            centre: [0.0, 0.0],
            half: [0.5 * d.length, 0.5 * d.size],
            z0: d.height,
            height: d.thick,
        }],
        FamilyKind::Bridge => {
            let (hl, hw) = (0.5 * d.length, 0.5 * d.size);
            let pier = |x: f32| Part {
                centre: [x, 0.0],
                half: [1.0, hw],
                z0: 0.0,
                height: d.height + d.thick,
            };
            vec![
                Part {
                    centre: [0.0, 0.0],
                    half: [hl, hw],
                    z0: d.height,
                    height: d.thick,
                },
                pier(-hl + 1.0),
                pier(hl - 1.0),
            ]
        }
        _ => unreachable!("city::structure is called for built kinds only"),
    };
    let half = [0.5 * d.length, 0.5 * d.size];
    (
        Footprint::turned(half, d.yaw),
        builder(parts, d.yaw, kind, id),
    )
}

/// A row `length` long and `size` deep, with `openings` gaps of `gate`.
fn row(spec: &FamilySpec, d: Drawn, rng: &mut ChaCha8Rng, heights: &[f32]) -> Vec<Part> {
    let n = count(rng, spec.openings, 1);
    let hl = 0.5 * d.length;
    cut(rng, -hl, hl, n, d.gate, 2.0)
        .into_iter()
        .enumerate()
        .map(|(k, [a, b])| Part::strip(true, 0.0, a, b, d.size, heights[k % heights.len()]))
        .collect()
}

/// A perimeter block `length` (x) by `size` (y), buildings `thickness`
/// deep around a courtyard, with `openings` (at least one) gates of `gate`
/// on distinct sides.
fn block(spec: &FamilySpec, d: Drawn, rng: &mut ChaCha8Rng, heights: &[f32]) -> Vec<Part> {
    let (hx, hy, t) = (0.5 * d.length, 0.5 * d.size, d.thick);
    let n = count(rng, spec.openings, 1).clamp(1, 4);
    let mut sides = [0usize, 1, 2, 3];
    sides.shuffle(rng);
    let gated = &sides[..n];
    let mut parts = Vec::new();
    // Sides 0, 1 run along x at y = ∓(hy - t/2), full length; sides 2, 3
    // along y at x = ∓(hx - t/2), between them.
    for (side, &height) in heights.iter().enumerate().take(4) {
        let (along_x, fixed, a, b) = match side {
            0 => (true, -hy + 0.5 * t, -hx, hx),
            1 => (true, hy - 0.5 * t, -hx, hx),
            2 => (false, -hx + 0.5 * t, -hy + t, hy - t),
            _ => (false, hx - 0.5 * t, -hy + t, hy - t),
        };
        // Gates on the long sides keep clear of the corners.
        let margin = if along_x { t + 0.5 } else { 0.5 };
        let gates = usize::from(gated.contains(&side));
        for [p, q] in cut(rng, a, b, gates, d.gate, margin) {
            parts.push(Part::strip(along_x, fixed, p, q, t, height));
        }
    }
    parts
}

/// A U-block `length` deep (x) and `size` wide (y), open towards +x with
/// an opening `gate` wide; its back is `thickness` deep, its arms take
/// the rest of the width. `openings` more gates go through the arms or
/// the back.
fn u_block(spec: &FamilySpec, d: Drawn, rng: &mut ChaCha8Rng, heights: &[f32]) -> Vec<Part> {
    let (hx, hy) = (0.5 * d.length, 0.5 * d.size);
    let gate = d.gate.min(d.size - 2.0);
    let arm = 0.5 * (d.size - gate);
    let t = d.thick.min(d.length - 2.0);
    let n = count(rng, spec.openings, 0).min(3);
    let mut sides = [0usize, 1, 2];
    sides.shuffle(rng);
    let gated = &sides[..n];
    let mut parts = Vec::new();
    for (side, &height) in heights.iter().enumerate().take(3) {
        let (along_x, fixed, a, b, depth) = match side {
            0 => (false, -hx + 0.5 * t, -hy, hy, t),
            1 => (true, -hy + 0.5 * arm, -hx + t, hx, arm),
            _ => (true, hy - 0.5 * arm, -hx + t, hx, arm),
        };
        let gates = usize::from(gated.contains(&side));
        let margin = if along_x { 0.5 } else { arm + 0.5 };
        let w = MIN_GATE.max(spec.gate_m.map_or(MIN_GATE, |g| g.lo()));
        for [p, q] in cut(rng, a, b, gates, w, margin) {
            parts.push(Part::strip(along_x, fixed, p, q, depth, height));
        }
    }
    parts
}

/// The narrowest extra gate of a U-block, m.
const MIN_GATE: f32 = crate::world::scenario::MIN_OPENING_M;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn cuts_leave_gaps_of_the_gate_width_inside_the_margins() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for n in 0..4 {
            let pieces = cut(&mut rng, -50.0, 50.0, n, 6.0, 3.0);
            assert_eq!(pieces.len(), n + 1);
            let solid: f32 = pieces.iter().map(|[a, b]| b - a).sum();
            assert!(
                (solid - (100.0 - 6.0 * n as f32)).abs() < 1e-3,
                "{pieces:?}"
            );
            for w in pieces.windows(2) {
                assert!((w[1][0] - w[0][1] - 6.0).abs() < 1e-4, "{pieces:?}");
            }
            if n > 0 {
                assert!(pieces[0][1] >= -47.0 && pieces[n][0] <= 47.0, "{pieces:?}");
            }
        }
        // No room for the gates: the span stays whole.
        assert_eq!(cut(&mut rng, 0.0, 5.0, 1, 6.0, 0.5).len(), 1);
    }
}
