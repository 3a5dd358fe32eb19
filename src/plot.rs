//! Pictures: a top view of a world with obstacles shaded by height, the
//! start (red circle) and target (blue star) of an episode, and trajectories
//! coloured by outcome. Drawn with plotters into PNG files.

use std::path::Path;
use std::sync::Once;

use nalgebra::{Point3, Vector3};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::env::Outcome;
use crate::error::InputError;
use crate::world::World;

static FONT: Once = Once::new();

/// Registers the bundled DejaVu Sans as plotters' "sans-serif" (so that
/// pictures need no system fonts).
pub fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_err() {
            tracing::warn!("bundled font could not be registered; pictures will lack text");
        }
    });
}

/// One trajectory to draw.
#[derive(Debug, Clone)]
pub struct Track<'a> {
    /// Positions, start first.
    pub points: &'a [Point3<f32>],
    /// How it ended (sets the colour).
    pub outcome: Outcome,
}

/// A top-view picture of a world.
#[derive(Debug, Clone)]
pub struct MapPlot<'a> {
    /// The world whose obstacles are drawn.
    pub world: &'a World,
    /// Caption above the picture.
    pub title: String,
    /// Start and target markers.
    pub start_goal: Option<(Point3<f32>, Point3<f32>)>,
    /// Trajectories, drawn in order over the obstacles.
    pub tracks: Vec<Track<'a>>,
    /// Region to show `[north_min, north_max, east_min, east_max]`, or the whole world.
    pub view: Option<[f32; 4]>,
    /// Picture size in pixels.
    pub size_px: (u32, u32),
}

fn outcome_color(o: Outcome) -> RGBColor {
    match o {
        Outcome::Success => RGBColor(0, 140, 0),
        Outcome::Collision => RGBColor(220, 0, 0),
        Outcome::Trapped => RGBColor(230, 140, 0),
        Outcome::Running => RGBColor(80, 80, 80),
    }
}

fn height_color(top: f32, ceiling: f32) -> RGBColor {
    let t = (top / ceiling).clamp(0.0, 1.0).sqrt();
    let lerp = |a: f32, b: f32| (a + (b - a) * t) as u8;
    RGBColor(lerp(190.0, 25.0), lerp(215.0, 35.0), lerp(190.0, 95.0))
}

/// The region around an episode: start, goal and tracks with a margin.
pub fn view_around(points: impl IntoIterator<Item = Point3<f32>>, margin_m: f32) -> [f32; 4] {
    let mut v = [
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ];
    for p in points {
        v[0] = v[0].min(p.x);
        v[1] = v[1].max(p.x);
        v[2] = v[2].min(p.y);
        v[3] = v[3].max(p.y);
    }
    // Square it so that metres look the same both ways.
    let half = 0.5 * (v[1] - v[0]).max(v[3] - v[2]) + margin_m;
    let (cx, cy) = (0.5 * (v[0] + v[1]), 0.5 * (v[2] + v[3]));
    [cx - half, cx + half, cy - half, cy + half]
}

impl MapPlot<'_> {
    /// Draws the picture into a PNG file.
    pub fn render_png(&self, path: &Path) -> Result<(), InputError> {
        register_font();
        let fail = |e: String| InputError::Write {
            path: path.to_path_buf(),
            source: std::io::Error::other(e),
        };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            if !parent.is_dir() {
                return Err(fail(format!(
                    "directory {} does not exist",
                    parent.display()
                )));
            }
        }
        // plotters panics on some I/O errors inside its encoder; make sure
        // the file can be created first.
        std::fs::File::create(path).map_err(|source| InputError::Write {
            path: path.to_path_buf(),
            source,
        })?;
        let w = self.world;
        let [n0, n1, e0, e1] = self.view.unwrap_or([
            -w.half_extent[0],
            w.half_extent[0],
            -w.half_extent[1],
            w.half_extent[1],
        ]);
        let root = BitMapBackend::new(path, self.size_px).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(e0..e1, n0..n1)
            .map_err(|e| fail(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("east (m)")
            .y_desc("north (m)")
            .disable_mesh()
            .draw()
            .map_err(|e| fail(e.to_string()))?;
        let in_view = |o: &&crate::world::Obstacle| {
            o.aabb.maxs.x >= n0 && o.aabb.mins.x <= n1 && o.aabb.maxs.y >= e0 && o.aabb.mins.y <= e1
        };
        // Low obstacles first so that tall ones are drawn on top.
        let mut obstacles: Vec<_> = w.obstacles().iter().filter(in_view).collect();
        obstacles.sort_by(|a, b| a.aabb.maxs.z.total_cmp(&b.aabb.maxs.z));
        chart
            .draw_series(obstacles.iter().map(|o| {
                let pts: Vec<(f32, f32)> = footprint(o).into_iter().map(|(n, e)| (e, n)).collect();
                Polygon::new(pts, height_color(o.aabb.maxs.z, w.ceiling).filled())
            }))
            .map_err(|e| fail(e.to_string()))?;
        for t in &self.tracks {
            chart
                .draw_series(LineSeries::new(
                    t.points.iter().map(|p| (p.y, p.x)),
                    outcome_color(t.outcome).stroke_width(2),
                ))
                .map_err(|e| fail(e.to_string()))?;
        }
        if let Some((s, g)) = self.start_goal {
            chart
                .draw_series(std::iter::once(Circle::new((s.y, s.x), 6, RED.filled())))
                .map_err(|e| fail(e.to_string()))?;
            let star: Vec<(i32, i32)> = (0..10)
                .map(|k| {
                    let r = if k % 2 == 0 { 9.0 } else { 4.0 };
                    let a = std::f32::consts::PI * k as f32 / 5.0;
                    ((r * a.sin()) as i32, (-r * a.cos()) as i32)
                })
                .collect();
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((g.y, g.x)) + Polygon::new(star, BLUE.filled()),
                ))
                .map_err(|e| fail(e.to_string()))?;
        }
        root.present().map_err(|e| fail(e.to_string()))?;
        Ok(())
    }
}

/// The ground footprint of an obstacle as (north, east) polygon vertices.
fn footprint(o: &crate::world::Obstacle) -> Vec<(f32, f32)> {
    let c = o.pose.translation.vector;
    if let Some(b) = o.shape.as_cuboid() {
        let h = b.half_extents;
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(sx, sy)| {
                let p = o.pose * Point3::new(sx * h.x, sy * h.y, 0.0);
                (p.x, p.y)
            })
            .collect()
    } else {
        let r = if let Some(s) = o.shape.as_cylinder() {
            s.radius
        } else if let Some(s) = o.shape.as_cone() {
            s.radius
        } else if let Some(s) = o.shape.as_ball() {
            s.radius
        } else {
            0.5 * o.aabb.extents().x
        };
        (0..16)
            .map(|k| {
                let a = std::f32::consts::TAU * k as f32 / 16.0;
                let v = c + Vector3::new(r * a.cos(), r * a.sin(), 0.0);
                (v.x, v.y)
            })
            .collect()
    }
}
