//! Pictures of mazes and trajectories (feature `draw`): the walls, the
//! target region, `x*` and `z*`, one or more trajectories (one colour each,
//! start and end marked, a collision marked with a red cross) and the
//! sensor rays at chosen steps, to PNG or SVG, with plotters.
//!
//! Several [`Panel`]s stack vertically in one picture, all at the same
//! scale (metres, equal in `x` and `y`), so that mazes can be compared.
//! Text uses DejaVu Sans, embedded in the binary (`assets/`, with its
//! licence), so no system font is needed; plotters keeps registered fonts in
//! a process-wide table, which is this module's only global state.
//!
//! ```no_run
//! # use common::{draw, maze::Maze, epoch::Trajectory, spec::MazeSpec};
//! let maze = Maze::fixed(&MazeSpec::default());
//! let tr = Trajectory::default();
//! let panel = draw::Panel {
//!     layers: vec![draw::Layer { trajectory: &tr, label: "robot".into(), collided_at: None }],
//!     ..draw::Panel::new(&maze, "fixed maze", 0.0275, 0.05)
//! };
//! draw::save(std::path::Path::new("maze.png"), &[panel], 1600).unwrap();
//! ```

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::epoch::Trajectory;
use crate::maze::{Maze, Rect, Vec2};
use crate::sensors::{ray_distances, ray_world, RAYS};

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Pixels around the plot and for the axis labels and the caption.
const MARGIN: u32 = 12;
const Y_LABELS: u32 = 60;
const X_LABELS: u32 = 40;
const CAPTION: u32 = 34;
/// Metres of empty space around the maze.
const PAD: f64 = 0.03;

/// Why a picture could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DrawError {
    #[error("nothing to draw: no panels")]
    NoPanels,
    #[error("picture width {0} px is too small (at least 200)")]
    TooNarrow(u32),
    #[error("unknown picture format for {0:?}: use a .png or .svg file name")]
    UnknownFormat(String),
    #[error("the embedded font could not be loaded")]
    Font,
    #[error("drawing failed: {0}")]
    Backend(String),
}

fn backend<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> DrawError {
    DrawError::Backend(e.to_string())
}

/// Register the embedded font with plotters (once per process); every
/// picture that draws text needs it.
pub fn ensure_font() -> Result<(), DrawError> {
    static FONT_OK: OnceLock<bool> = OnceLock::new();
    let ok = *FONT_OK.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(DrawError::Font)
    }
}

/// One trajectory to draw.
#[derive(Debug, Clone)]
pub struct Layer<'a> {
    /// The recorded epoch (`poses[t]` after step `t`).
    pub trajectory: &'a Trajectory,
    /// Legend text.
    pub label: String,
    /// The step at which the robot froze, if it did (from the epoch's
    /// outcome): a red cross marks its frozen pose.
    pub collided_at: Option<u32>,
}

/// One maze with its trajectories.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// The maze (metres).
    pub maze: &'a Maze,
    /// Caption.
    pub title: String,
    /// Trajectories, drawn in order, colours from a fixed palette.
    pub layers: Vec<Layer<'a>>,
    /// Pose indices `t` (0 = start) at which every layer's 8 sensor rays are
    /// drawn, to their hit point or full range.
    pub rays_at: Vec<usize>,
    /// Robot body radius, m.
    pub robot_radius: f64,
    /// Sensor range from the body surface, m.
    pub sensor_range: f64,
    /// Show only this window (m) instead of the whole maze and paths; the
    /// union over panels is used when several set one.
    pub view: Option<Rect>,
}

impl<'a> Panel<'a> {
    /// A panel with no trajectories and no rays.
    pub fn new(
        maze: &'a Maze,
        title: impl Into<String>,
        robot_radius: f64,
        sensor_range: f64,
    ) -> Self {
        Self {
            maze,
            title: title.into(),
            layers: Vec::new(),
            rays_at: Vec::new(),
            robot_radius,
            sensor_range,
            view: None,
        }
    }
}

/// Trajectory colours (colour-blind friendly: Okabe-Ito).
const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(120, 94, 240),
];
const WALL: RGBColor = RGBColor(30, 30, 30);
const TARGET_FILL: RGBColor = RGBColor(255, 236, 150);
const RAY: RGBColor = RGBColor(200, 60, 60);
const COLLISION: RGBColor = RGBColor(220, 0, 0);

/// The common data window of all panels: `(x0, x1, y0, y1)`, m.
fn window(panels: &[Panel]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let views: Vec<Rect> = panels.iter().filter_map(|p| p.view).collect();
    if !views.is_empty() {
        for v in views {
            x0 = x0.min(v.x0);
            x1 = x1.max(v.x1);
            y0 = y0.min(v.y0);
            y1 = y1.max(v.y1);
        }
        return (x0, x1, y0, y1);
    }
    for p in panels {
        let b = p.maze.bounds();
        x0 = x0.min(b.x0);
        x1 = x1.max(b.x1);
        y0 = y0.min(b.y0);
        y1 = y1.max(b.y1);
        for l in &p.layers {
            for q in &l.trajectory.poses {
                x0 = x0.min(q.x);
                x1 = x1.max(q.x);
                y0 = y0.min(q.y);
                y1 = y1.max(q.y);
            }
        }
    }
    (x0 - PAD, x1 + PAD, y0 - PAD, y1 + PAD)
}

/// Picture size for `panels` at `width` px: each panel's height gives the
/// maze the same scale in `x` and `y`.
pub fn size_for(panels: &[Panel], width: u32) -> (u32, u32) {
    let (x0, x1, y0, y1) = window(panels);
    let plot_w = width.saturating_sub(Y_LABELS + 2 * MARGIN) as f64;
    let plot_h = (plot_w * (y1 - y0) / (x1 - x0)).ceil() as u32;
    let panel_h = plot_h + X_LABELS + CAPTION + 2 * MARGIN;
    (width, panel_h * panels.len().max(1) as u32)
}

/// Draw `panels` on any plotters drawing area (stacked vertically). The
/// area should have the size given by [`size_for`] for equal axis scales.
pub fn draw_on<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panels: &[Panel],
) -> Result<(), DrawError> {
    if panels.is_empty() {
        return Err(DrawError::NoPanels);
    }
    ensure_font()?;
    area.fill(&WHITE).map_err(backend)?;
    let (x0, x1, y0, y1) = window(panels);
    for (panel, sub) in panels.iter().zip(area.split_evenly((panels.len(), 1))) {
        draw_panel(&sub, panel, (x0, x1, y0, y1))?;
    }
    Ok(())
}

fn disc(c: Vec2, r: f64) -> Vec<(f64, f64)> {
    (0..=32)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 32.0;
            (c[0] + r * a.cos(), c[1] + r * a.sin())
        })
        .collect()
}

/// The data window; plotters does not clip elements to the plot area, so
/// everything goes through here.
#[derive(Debug, Clone, Copy)]
struct Clip {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

type P = (f64, f64);

impl Clip {
    fn inside(&self, p: P) -> bool {
        p.0 >= self.x0 && p.0 <= self.x1 && p.1 >= self.y0 && p.1 <= self.y1
    }

    /// Liang-Barsky: the part of segment `a`-`b` inside the window.
    fn segment(&self, a: P, b: P) -> Option<(P, P)> {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (p, q) in [
            (-dx, a.0 - self.x0),
            (dx, self.x1 - a.0),
            (-dy, a.1 - self.y0),
            (dy, self.y1 - a.1),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
        (t0 <= t1).then_some((
            (a.0 + t0 * dx, a.1 + t0 * dy),
            (a.0 + t1 * dx, a.1 + t1 * dy),
        ))
    }

    /// A polyline cut into the runs that lie inside the window.
    fn polyline(&self, points: &[P]) -> Vec<Vec<P>> {
        let mut runs: Vec<Vec<P>> = Vec::new();
        let mut cur: Vec<P> = Vec::new();
        for w in points.windows(2) {
            match self.segment(w[0], w[1]) {
                Some((a, b)) => {
                    if cur.last() != Some(&a) {
                        if cur.len() > 1 {
                            runs.push(std::mem::take(&mut cur));
                        }
                        cur.clear();
                        cur.push(a);
                    }
                    cur.push(b);
                }
                None => {
                    if cur.len() > 1 {
                        runs.push(std::mem::take(&mut cur));
                    }
                    cur.clear();
                }
            }
        }
        if cur.len() > 1 {
            runs.push(cur);
        }
        if points.len() == 1 && self.inside(points[0]) {
            runs.push(vec![points[0], points[0]]);
        }
        runs
    }

    fn lines(&self, points: &[P], style: ShapeStyle) -> Vec<PathElement<P>> {
        self.polyline(points)
            .into_iter()
            .map(|run| PathElement::new(run, style))
            .collect()
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    (x0, x1, y0, y1): (f64, f64, f64, f64),
) -> Result<(), DrawError> {
    let maze = panel.maze;
    let clip = Clip { x0, x1, y0, y1 };
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 20))
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(backend)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FAMILY, 13))
        .draw()
        .map_err(backend)?;

    // Target region (cut to the window), then walls on top.
    let r = maze.target_region;
    let (rx0, rx1, ry0, ry1) = (r.x0.max(x0), r.x1.min(x1), r.y0.max(y0), r.y1.min(y1));
    let region = (rx0 < rx1 && ry0 < ry1)
        .then(|| Rectangle::new([(rx0, ry0), (rx1, ry1)], TARGET_FILL.filled()));
    chart
        .draw_series(region)
        .map_err(backend)?
        .label("target region")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], TARGET_FILL.filled()));
    let walls: Vec<PathElement<P>> = maze
        .walls
        .iter()
        .flat_map(|s| clip.lines(&[(s.a[0], s.a[1]), (s.b[0], s.b[1])], WALL.stroke_width(2)))
        .collect();
    chart.draw_series(walls).map_err(backend)?;
    let target = (maze.target[0], maze.target[1]);
    chart
        .draw_series(
            clip.inside(target)
                .then(|| TriangleMarker::new(target, 7, COLLISION.filled())),
        )
        .map_err(backend)?
        .label("x* (target)")
        .legend(|(x, y)| TriangleMarker::new((x + 8, y), 6, COLLISION.filled()));
    let entry = (maze.entry[0], maze.entry[1]);
    chart
        .draw_series(
            clip.inside(entry)
                .then(|| Circle::new(entry, 5, BLACK.filled())),
        )
        .map_err(backend)?
        .label("z* (branch entry)")
        .legend(|(x, y)| Circle::new((x + 8, y), 4, BLACK.filled()));

    for (li, layer) in panel.layers.iter().enumerate() {
        let colour = PALETTE[li % PALETTE.len()];
        let poses = &layer.trajectory.poses;
        // Rays first, under the path. A frozen robot senses nothing more:
        // no rays after its freeze.
        let last_sensed = layer
            .collided_at
            .map_or(usize::MAX, |t| (t as usize).saturating_sub(1));
        for &t in panel.rays_at.iter().filter(|&&t| t <= last_sensed) {
            let Some(pose) = poses.get(t) else { continue };
            let dists = ray_distances(maze, pose, panel.robot_radius, panel.sensor_range);
            let mut rays = Vec::new();
            let mut hits = Vec::new();
            for (ray, dist) in RAYS.iter().zip(dists) {
                let (o, d) = ray_world(pose, panel.robot_radius, ray);
                let len = dist.unwrap_or(panel.sensor_range);
                let end = (o[0] + len * d[0], o[1] + len * d[1]);
                rays.extend(clip.lines(&[(o[0], o[1]), end], RAY.mix(0.8).stroke_width(1)));
                if dist.is_some() && clip.inside(end) {
                    hits.push(Circle::new(end, 2, RAY.filled()));
                }
            }
            chart.draw_series(rays).map_err(backend)?;
            chart.draw_series(hits).map_err(backend)?;
            chart
                .draw_series(clip.lines(
                    &disc(pose.pos(), panel.robot_radius),
                    colour.mix(0.6).stroke_width(1),
                ))
                .map_err(backend)?;
        }
        // Segment by segment: a thick polyline's mitred joins spike far out
        // where the path folds back on itself (a robot turning round on the
        // spot), drawing lines the robot never took.
        let path: Vec<P> = poses.iter().map(|p| (p.x, p.y)).collect();
        let segments: Vec<PathElement<P>> = path
            .windows(2)
            .flat_map(|w| clip.lines(w, colour.stroke_width(2)))
            .collect();
        chart
            .draw_series(segments)
            .map_err(backend)?
            .label(layer.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
            });
        if let (Some(first), Some(last)) = (poses.first(), poses.last()) {
            // Start: filled disc of the body's size (outline only when cut by
            // the window); end: body outline and a heading tick.
            let start = disc(first.pos(), panel.robot_radius);
            if start.iter().all(|&p| clip.inside(p)) {
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        start,
                        colour.mix(0.35).filled(),
                    )))
                    .map_err(backend)?;
            } else {
                chart
                    .draw_series(clip.lines(&start, colour.mix(0.35).stroke_width(2)))
                    .map_err(backend)?;
            }
            let head = (
                last.x + panel.robot_radius * last.theta.cos(),
                last.y + panel.robot_radius * last.theta.sin(),
            );
            let mut end = clip.lines(
                &disc(last.pos(), panel.robot_radius),
                colour.stroke_width(2),
            );
            end.extend(clip.lines(&[(last.x, last.y), head], colour.stroke_width(2)));
            chart.draw_series(end).map_err(backend)?;
        }
        if let Some(t) = layer.collided_at {
            if let Some(p) = poses.get(t as usize).or(poses.last()) {
                chart
                    .draw_series(
                        clip.inside((p.x, p.y))
                            .then(|| Cross::new((p.x, p.y), 7, COLLISION.stroke_width(3))),
                    )
                    .map_err(backend)?;
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, 13))
        .draw()
        .map_err(backend)?;
    Ok(())
}

/// Render `panels` to an SVG document, `width` px wide.
pub fn render_svg(panels: &[Panel], width: u32) -> Result<String, DrawError> {
    check(panels, width)?;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, size_for(panels, width)).into_drawing_area();
        draw_on(&root, panels)?;
        root.present().map_err(backend)?;
    }
    Ok(out)
}

/// Render `panels` to RGB pixels (row-major, 3 bytes a pixel), returning
/// them with the picture's size.
pub fn render_rgb(panels: &[Panel], width: u32) -> Result<(Vec<u8>, (u32, u32)), DrawError> {
    check(panels, width)?;
    let size = size_for(panels, width);
    let mut buf = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw_on(&root, panels)?;
        root.present().map_err(backend)?;
    }
    Ok((buf, size))
}

/// Write `panels` to `path`, as PNG or SVG by its extension, `width` px wide.
pub fn save(path: &Path, panels: &[Panel], width: u32) -> Result<(), DrawError> {
    check(panels, width)?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let size = size_for(panels, width);
    match ext.as_deref() {
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            draw_on(&root, panels)?;
            root.present().map_err(backend)
        }
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw_on(&root, panels)?;
            root.present().map_err(backend)
        }
        _ => Err(DrawError::UnknownFormat(path.display().to_string())),
    }
}

fn check(panels: &[Panel], width: u32) -> Result<(), DrawError> {
    if panels.is_empty() {
        return Err(DrawError::NoPanels);
    }
    if width < 200 {
        return Err(DrawError::TooNarrow(width));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Pose;
    use crate::spec::MazeSpec;

    fn straight(maze: &Maze) -> Trajectory {
        let s = maze.start();
        Trajectory {
            poses: (0..50)
                .map(|t| Pose {
                    x: s[0] + 0.01 * t as f64,
                    y: s[1],
                    theta: 0.0,
                })
                .collect(),
            ..Trajectory::default()
        }
    }

    #[test]
    fn draw_svg_contains_the_walls_the_path_and_the_labels() {
        let maze = Maze::fixed(&MazeSpec::default());
        let tr = straight(&maze);
        let panel = Panel {
            layers: vec![Layer {
                trajectory: &tr,
                label: "straight".into(),
                collided_at: Some(49),
            }],
            rays_at: vec![0, 10],
            ..Panel::new(&maze, "fixed maze", 0.0275, 0.05)
        };
        let svg = render_svg(&[panel], 800).unwrap();
        assert!(svg.starts_with("<svg"));
        for text in ["fixed maze", "straight", "x* (target)", "target region"] {
            assert!(svg.contains(text), "missing {text:?}");
        }
        // One line per wall at least (plus the path, rays, markers).
        assert!(svg.matches("<polyline").count() >= maze.walls.len());
        // Walls, the path, the 8 rays at each of the 2 chosen steps, and the
        // collision cross (two strokes), by colour.
        let strokes = |c: &str| svg.matches(&format!("stroke=\"#{c}\"")).count();
        assert!(strokes("1E1E1E") >= maze.walls.len(), "walls");
        assert!(strokes("0072B2") >= 1, "path in the first palette colour");
        assert!(strokes("C83C3C") >= 16, "rays: {}", strokes("C83C3C"));
        assert_eq!(strokes("DC0000"), 2, "one collision cross");
    }

    #[test]
    fn draw_clip_keeps_only_what_is_inside_the_window() {
        let c = Clip {
            x0: 0.0,
            x1: 1.0,
            y0: 0.0,
            y1: 1.0,
        };
        assert_eq!(
            c.segment((-1.0, 0.5), (2.0, 0.5)),
            Some(((0.0, 0.5), (1.0, 0.5)))
        );
        assert_eq!(c.segment((2.0, 2.0), (3.0, 0.5)), None);
        assert_eq!(
            c.segment((0.2, 0.2), (0.4, 0.6)),
            Some(((0.2, 0.2), (0.4, 0.6)))
        );
        // In, out, in again: two runs.
        let runs = c.polyline(&[(0.1, 0.1), (0.5, 0.5), (0.5, 2.0), (0.8, 0.5), (0.9, 0.2)]);
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0], vec![(0.1, 0.1), (0.5, 0.5), (0.5, 1.0)]);
        assert_eq!(runs[1].last(), Some(&(0.9, 0.2)));
    }

    #[test]
    fn draw_png_pixels_show_walls_and_keep_the_aspect() {
        let maze = Maze::fixed(&MazeSpec::default());
        let tr = straight(&maze);
        let panel = Panel {
            layers: vec![Layer {
                trajectory: &tr,
                label: "straight".into(),
                collided_at: None,
            }],
            ..Panel::new(&maze, "fixed", 0.0275, 0.05)
        };
        let (buf, (w, h)) = render_rgb(std::slice::from_ref(&panel), 1000).unwrap();
        assert_eq!(buf.len(), (w * h * 3) as usize);
        // Window 2.16 m x 0.41 m: plot 916 px wide -> ~174 px high.
        let (x0, x1, y0, y1) = window(std::slice::from_ref(&panel));
        let plot_h = h - X_LABELS - CAPTION - 2 * MARGIN;
        let ratio = plot_h as f64 / (w - Y_LABELS - 2 * MARGIN) as f64;
        assert!((ratio - (y1 - y0) / (x1 - x0)).abs() < 0.01);
        let dark = buf
            .chunks_exact(3)
            .filter(|p| p.iter().all(|&c| c < 60))
            .count();
        assert!(dark > 2000, "walls should make dark pixels, got {dark}");
        assert_eq!(
            save(Path::new("x.bmpx"), &[panel], 1000),
            Err(DrawError::UnknownFormat("x.bmpx".into()))
        );
        assert_eq!(render_svg(&[], 800), Err(DrawError::NoPanels));
    }
}
