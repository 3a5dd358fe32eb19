//! Pictures: a top view of a world with obstacles shaded by height, the
//! start (red circle) and target (blue star) of an episode, and trajectories
//! coloured by outcome. Drawn with plotters into PNG files.

use std::path::Path;
use std::sync::Once;

use nalgebra::{Point3, Vector3};
use plotters::coord::Shift;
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
        Outcome::Short => RGBColor(150, 0, 200),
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
        check_png_path(path)?;
        let root = BitMapBackend::new(path, self.size_px).into_drawing_area();
        self.draw(&root).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))
    }

    /// Draws the picture into memory: `height * width * 3` bytes, RGB, row
    /// by row from the top (what a Gymnasium `rgb_array` render returns).
    pub fn render_rgb(&self) -> Result<Vec<u8>, String> {
        register_font();
        let (w, h) = self.size_px;
        let mut buf = vec![0u8; w as usize * h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, self.size_px).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(|e| e.to_string())?;
        }
        Ok(buf)
    }

    /// Draws obstacles, tracks and markers on any plotters backend.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let w = self.world;
        let [n0, n1, e0, e1] = self.view.unwrap_or([
            -w.half_extent[0],
            w.half_extent[0],
            -w.half_extent[1],
            w.half_extent[1],
        ]);
        let fail = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(fail)?;
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(e0..e1, n0..n1)
            .map_err(fail)?;
        chart
            .configure_mesh()
            .x_desc("east (m)")
            .y_desc("north (m)")
            .disable_mesh()
            .draw()
            .map_err(fail)?;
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
            .map_err(fail)?;
        for t in &self.tracks {
            chart
                .draw_series(LineSeries::new(
                    t.points.iter().map(|p| (p.y, p.x)),
                    outcome_color(t.outcome).stroke_width(2),
                ))
                .map_err(fail)?;
        }
        if let Some((s, g)) = self.start_goal {
            chart
                .draw_series(std::iter::once(Circle::new((s.y, s.x), 6, RED.filled())))
                .map_err(fail)?;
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
                .map_err(fail)?;
        }
        Ok(())
    }
}

/// Refuses a PNG path whose directory is missing or that cannot be
/// created (plotters panics on some I/O errors inside its encoder).
fn check_png_path(path: &Path) -> Result<(), InputError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        if !parent.is_dir() {
            return Err(InputError::Write {
                path: path.to_path_buf(),
                source: std::io::Error::other(format!(
                    "directory {} does not exist",
                    parent.display()
                )),
            });
        }
    }
    std::fs::File::create(path).map_err(|source| InputError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(())
}

/// Rates against a sweep's knob (the paper's Fig. 10: density, Fig. 11:
/// scale): one line per named series, the x axis the knob, y in [0, 1].
#[derive(Debug, Clone)]
pub struct RateChart {
    /// Caption above the chart.
    pub title: String,
    /// What the x axis is ("density multiplier").
    pub x_label: String,
    /// (name, points (x, rate)) per line.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
    /// Picture size in pixels.
    pub size_px: (u32, u32),
}

impl RateChart {
    /// Draws the chart into a PNG file.
    pub fn render_png(&self, path: &Path) -> Result<(), InputError> {
        register_font();
        check_png_path(path)?;
        let fail = |e: String| InputError::Write {
            path: path.to_path_buf(),
            source: std::io::Error::other(e),
        };
        let root = BitMapBackend::new(path, self.size_px).into_drawing_area();
        self.draw(&root).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let fail = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        let xs = self.series.iter().flat_map(|(_, p)| p.iter().map(|q| q.0));
        let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (lo.min(0.0) - 0.5, hi.max(0.0) + 0.5)
        };
        root.fill(&WHITE).map_err(fail)?;
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(lo..hi, 0.0..1.0)
            .map_err(fail)?;
        chart
            .configure_mesh()
            .x_desc(self.x_label.as_str())
            .y_desc("rate")
            .draw()
            .map_err(fail)?;
        for (k, (name, points)) in self.series.iter().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(fail)?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(fail)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(fail)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{generate, generate::Knobs, EnvKind};

    /// The in-memory picture has the asked size, shows obstacles, and a
    /// track changes it.
    #[test]
    fn rgb_render_has_its_size_and_shows_the_track() {
        let world = generate(&EnvKind::IV.scenario(), 3, Knobs::default());
        let track = [Point3::new(-50.0, -50.0, 5.0), Point3::new(50.0, 40.0, 5.0)];
        let mut plot = MapPlot {
            world: &world,
            title: "t".into(),
            start_goal: Some((track[0], track[1])),
            tracks: vec![],
            view: Some(view_around(track, 20.0)),
            size_px: (120, 90),
        };
        let bare = plot.render_rgb().unwrap();
        assert_eq!(bare.len(), 120 * 90 * 3);
        assert!(bare.iter().any(|&b| b != 255), "not blank");
        plot.tracks.push(Track {
            points: &track,
            outcome: Outcome::Success,
        });
        assert_ne!(plot.render_rgb().unwrap(), bare);
    }

    #[test]
    fn rate_chart_writes_a_png_and_names_a_bad_path() {
        let dir = tempfile::tempdir().unwrap();
        let chart = RateChart {
            title: "success vs density".into(),
            x_label: "density".into(),
            series: vec![("success".into(), vec![(1.0, 0.9), (2.0, 0.7)])],
            size_px: (300, 200),
        };
        let p = dir.path().join("c.png");
        chart.render_png(&p).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 100);
        let bad = dir.path().join("missing/c.png");
        let e = chart.render_png(&bad).unwrap_err().to_string();
        assert!(e.contains("missing"), "{e}");
    }
}
