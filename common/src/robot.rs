//! The Khepera robot (SPEC §2): a disc on a differential drive, moved along
//! the exact arc about its instantaneous centre of curvature, with a swept
//! collision test that never tunnels, and freezing on contact.
//!
//! Geometry and kinematics are `f64`, SI units.

use serde::{Deserialize, Serialize};

use crate::geom::{point_segment_distance, segment_segment_distance, Arc};
use crate::math::sin_cos;
use crate::maze::{BoxChunk, Maze, Rect, Segment, Vec2};
use crate::spec::RobotSpec;

/// Wheel speed difference (m/s) below which the motion is a straight line
/// (SIMBAD's `DifferentialKinematic`).
pub const STRAIGHT_EPS: f64 = 1e-6;

/// Position (m) and heading (rad, counter-clockwise, 0 = east) of the
/// robot's centre.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// Heading, rad, kept in `[-π, π)`.
    pub theta: f64,
}

impl Pose {
    /// The centre as a point.
    #[inline]
    pub fn pos(&self) -> Vec2 {
        [self.x, self.y]
    }
}

/// `a` wrapped into `[-π, π)`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if (-PI..PI).contains(&a) {
        a
    } else {
        a - TAU * ((a + PI) / TAU).floor()
    }
}

/// The path of the centre during one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Path {
    /// No translation (an in-place turn, or stopped).
    Still,
    /// A straight line from the old to the new centre.
    Line(Segment),
    /// An arc about the instantaneous centre of curvature.
    Arc(Arc),
}

/// Exact differential-drive motion for `dt` seconds with wheel speeds
/// `v_left`, `v_right` (m/s) on an axle of `axle` m: the new pose and the
/// path of the centre.
pub fn advance(pose: Pose, v_left: f64, v_right: f64, axle: f64, dt: f64) -> (Pose, Path) {
    let (next, path, _) = advance_sc(pose, sin_cos(pose.theta), v_left, v_right, axle, dt);
    (next, path)
}

/// [`advance`] given `sc0 = sin_cos(pose.theta)` ([`crate::math`]), also returning
/// `sin_cos(next.theta)` when it is known without another call (always,
/// unless the heading was wrapped): the same values as [`advance`], bit for
/// bit, with one `sin_cos` per step instead of three for callers that carry
/// it over to the next step.
#[inline(always)]
pub fn advance_sc(
    pose: Pose,
    sc0: (f64, f64),
    v_left: f64,
    v_right: f64,
    axle: f64,
    dt: f64,
) -> (Pose, Path, Option<(f64, f64)>) {
    let v = 0.5 * (v_left + v_right);
    let dv = v_right - v_left;
    if dv.abs() < STRAIGHT_EPS {
        let (s, c) = sc0;
        let next = Pose {
            x: pose.x + v * dt * c,
            y: pose.y + v * dt * s,
            theta: pose.theta,
        };
        let path = if v == 0.0 {
            Path::Still
        } else {
            Path::Line(Segment::new(pose.pos(), next.pos()))
        };
        return (next, path, Some(sc0));
    }
    let omega = dv / axle;
    let dtheta = omega * dt;
    let theta1 = pose.theta + dtheta;
    // Signed radius of curvature; the centre of curvature is to the left
    // (positive r) or right (negative r) of the heading.
    let r = v / omega;
    let (s0, c0) = sc0;
    let (s1, c1) = sin_cos(theta1);
    let next = Pose {
        x: pose.x + r * (s1 - s0),
        y: pose.y - r * (c1 - c0),
        theta: wrap_angle(theta1),
    };
    // `sin_cos` is a function of its argument: unwrapped, the next step's is
    // this one.
    let sc1 = (next.theta == theta1).then_some((s1, c1));
    if r == 0.0 {
        return (next, Path::Still, sc1);
    }
    let c = [pose.x - r * s0, pose.y + r * c0];
    // The robot's centre seen from the centre of curvature: direction
    // sign(r) (sin θ, -cos θ), i.e. angle θ ∓ π/2; it turns by dtheta
    // whatever the sign of r.
    let k = r.signum();
    let start = pose.theta - k * std::f64::consts::FRAC_PI_2;
    let path = Path::Arc(Arc::with_ends(
        c,
        r.abs(),
        start,
        dtheta,
        [k * s0, -k * c0],
        [k * s1, -k * c1],
    ));
    (next, path, sc1)
}

/// Distance between the centre's path and a wall.
pub fn path_distance(path: &Path, from: Vec2, wall: &Segment) -> f64 {
    match path {
        Path::Still => point_segment_distance(from, wall),
        Path::Line(s) => segment_segment_distance(s, wall),
        Path::Arc(a) => a.segment_distance(wall),
    }
}

/// A box containing the centre's whole path.
#[inline(always)]
fn path_bounds(path: &Path, from: Vec2, to: Vec2) -> Rect {
    let mut b = Rect {
        x0: from[0].min(to[0]),
        x1: from[0].max(to[0]),
        y0: from[1].min(to[1]),
        y1: from[1].max(to[1]),
    };
    if let Path::Arc(a) = path {
        // The arc stays within its sagitta `r (1 - cos h)` of the chord when
        // the half sweep `h` is at most π/2; `r h² / 2` bounds the sagitta
        // from above (`1 - cos h <= h² / 2`) without a `cos` per step. A
        // looser box only lets more walls through to the exact test, so the
        // answer is the same. Beyond π/2, the whole circle.
        let half = 0.5 * a.sweep.abs();
        if half <= std::f64::consts::FRAC_PI_2 {
            let s = 0.5 * a.r * (half * half);
            b = Rect {
                x0: b.x0 - s,
                x1: b.x1 + s,
                y0: b.y0 - s,
                y1: b.y1 + s,
            };
        } else {
            b = Rect {
                x0: a.c[0] - a.r,
                x1: a.c[0] + a.r,
                y0: a.c[1] - a.r,
                y1: a.c[1] + a.r,
            };
        }
    }
    b
}

/// Whether the disc of `radius` m swept along `path` (from `from` to `to`)
/// comes within `radius` of any wall of `maze`, i.e. strictly closer than
/// `radius` to a wall (a disc exactly tangent to a wall does not collide).
///
/// Inlined: the epoch loops call it once per step with points they have
/// just computed, which then stay in registers.
#[inline(always)]
pub fn collides(maze: &Maze, path: &Path, from: Vec2, to: Vec2, radius: f64) -> bool {
    let b = path_bounds(path, from, to);
    let (x0, x1, y0, y1) = (b.x0 - radius, b.x1 + radius, b.y0 - radius, b.y1 + radius);
    if let Some(chunks) = maze.box_chunks(x0, x1) {
        // The same broad phase on a chunk of walls at once, then the exact
        // test on the walls that pass.
        for c in chunks {
            let pass = |k: usize| (c.x0[k] < x1) & (c.x1[k] > x0) & (c.y0[k] < y1) & (c.y1[k] > y0);
            let mut any = false;
            for k in 0..BoxChunk::N {
                any |= pass(k);
            }
            if !any {
                continue; // the common case: one vector test per bound
            }
            for k in 0..BoxChunk::N {
                if pass(k)
                    && path_distance(path, from, &maze.walls[usize::from(c.wall[k])]) < radius
                {
                    return true;
                }
            }
        }
        return false;
    }
    maze.candidates(x0, x1).any(|i| {
        let wb = &maze.wall_boxes[i];
        // Broad phase: the wall's box against the path's box grown by the
        // radius, without branches (`&`: most walls fail it, unpredictably).
        // Only walls that pass it get the exact test.
        ((wb.x0 < x1) & (wb.x1 > x0) & (wb.y0 < y1) & (wb.y1 > y0))
            && path_distance(path, from, &maze.walls[i]) < radius
    })
}

/// A wheel command from a controller, as an `f64` in `[-1, 1]`; NaN counts
/// as 0 (a broken controller stops, it does not crash the simulator).
#[inline]
pub fn command(o: f32) -> f64 {
    if o.is_nan() {
        0.0
    } else {
        f64::from(o.clamp(-1.0, 1.0))
    }
}

/// One step's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepOutcome {
    /// The robot moved to this pose.
    Moved(Pose),
    /// The swept disc touched a wall: the robot stays where it was, frozen.
    Collided,
    /// The centre would have passed the open east end: frozen where it was.
    LeftMaze,
}

/// Move the robot one step: wheel commands `wheels` (left, right) in
/// `[-1, 1]` times `v_max`, times the motor noise multipliers `motor`.
pub fn step(
    maze: &Maze,
    robot: &RobotSpec,
    pose: Pose,
    wheels: [f64; 2],
    motor: [f64; 2],
) -> StepOutcome {
    step_sc(maze, robot, pose, sin_cos(pose.theta), wheels, motor).0
}

/// [`step`] given `sc = sin_cos(pose.theta)`, also returning the new
/// heading's `sin_cos` when [`advance_sc`] knows it: bitwise the same
/// outcome as [`step`]. Inlined into the epoch loops (its arguments, just
/// computed, then stay in registers instead of stalling on a reload).
#[inline(always)]
pub fn step_sc(
    maze: &Maze,
    robot: &RobotSpec,
    pose: Pose,
    sc: (f64, f64),
    wheels: [f64; 2],
    motor: [f64; 2],
) -> (StepOutcome, Option<(f64, f64)>) {
    let v_left = robot.v_max * wheels[0] * motor[0];
    let v_right = robot.v_max * wheels[1] * motor[1];
    let (next, path, sc1) = advance_sc(pose, sc, v_left, v_right, robot.axle, robot.dt);
    if collides(maze, &path, pose.pos(), next.pos(), robot.radius) {
        (StepOutcome::Collided, None)
    } else if maze.beyond_east_end(next.pos()) {
        (StepOutcome::LeftMaze, None)
    } else {
        (StepOutcome::Moved(next), sc1)
    }
}

/// The start pose: `(w/2, w/2)` heading east, plus the epoch's start offsets
/// `(dx m, dy m, dθ rad)`.
pub fn start_pose(maze: &Maze, offsets: [f64; 3]) -> Pose {
    let s = maze.start();
    Pose {
        x: s[0] + offsets[0],
        y: s[1] + offsets[1],
        theta: wrap_angle(offsets[2]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::MazeSpec;
    use std::f64::consts::{FRAC_PI_2, PI};

    const AXLE: f64 = 0.053;
    const DT: f64 = 0.05;

    fn at(x: f64, y: f64, theta: f64) -> Pose {
        Pose { x, y, theta }
    }

    #[test]
    fn straight_line() {
        let (p, path) = advance(at(1.0, 2.0, FRAC_PI_2), 0.4, 0.4, AXLE, DT);
        assert!((p.x - 1.0).abs() < 1e-15);
        assert!((p.y - 2.02).abs() < 1e-15);
        assert_eq!(p.theta, FRAC_PI_2);
        assert!(matches!(path, Path::Line(_)));
        // Below the threshold the motion is still straight.
        let (q, _) = advance(at(0.0, 0.0, 0.0), 1.0, 1.0 + 0.5e-6, AXLE, DT);
        assert_eq!(q.theta, 0.0);
        assert!((q.x - 0.05).abs() < 1e-7 && q.y == 0.0);
    }

    #[test]
    fn in_place_turn() {
        // v_r = -v_l = 0.2 m/s: ω = 0.4 / 0.053 rad/s, no translation.
        let (p, path) = advance(at(0.3, 0.4, 0.1), -0.2, 0.2, AXLE, DT);
        let want = 0.1 + 0.4 / AXLE * DT;
        assert!((p.theta - want).abs() < 1e-15);
        assert!((p.x - 0.3).abs() < 1e-15 && (p.y - 0.4).abs() < 1e-15);
        assert_eq!(path, Path::Still);
    }

    #[test]
    fn arc_of_known_radius() {
        // v_l = 0.2, v_r = 0.4: v = 0.3, ω = 0.2/0.053, radius v/ω = 0.0795 m,
        // centre of curvature to the left of the heading (north of (0,0)).
        let (vl, vr) = (0.2, 0.4);
        let omega = (vr - vl) / AXLE;
        let r = 0.3 / omega;
        let mut pose = at(0.0, 0.0, 0.0);
        for _ in 0..20 {
            let (p, path) = advance(pose, vl, vr, AXLE, DT);
            // Every pose stays on the circle of radius r about (0, r).
            let dist = (p.x * p.x + (p.y - r) * (p.y - r)).sqrt();
            assert!((dist - r).abs() < 1e-12, "{dist} vs {r}");
            if let Path::Arc(a) = path {
                assert!((a.r - r).abs() < 1e-15);
                assert!(a.c[0].abs() < 1e-12 && (a.c[1] - r).abs() < 1e-12);
            } else {
                panic!("expected an arc");
            }
            pose = p;
        }
        // After time t the heading is ω t (wrapped).
        let want = wrap_angle(omega * DT * 20.0);
        assert!((pose.theta - want).abs() < 1e-12);
        // A quarter turn lands at (r, r).
        let t = FRAC_PI_2 / omega;
        let (q, _) = advance(at(0.0, 0.0, 0.0), vl, vr, AXLE, t);
        assert!((q.x - r).abs() < 1e-12 && (q.y - r).abs() < 1e-12);
        // Turning right: centre to the south.
        let (q, _) = advance(at(0.0, 0.0, 0.0), vr, vl, AXLE, t);
        assert!((q.x - r).abs() < 1e-12 && (q.y + r).abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(0.5), 0.5);
        assert!((wrap_angle(PI) + PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI + 0.25) - (-PI + 0.25)).abs() < 1e-12);
        assert!((wrap_angle(-PI - 0.25) - (PI - 0.25)).abs() < 1e-12);
    }

    fn robot() -> RobotSpec {
        RobotSpec::default()
    }

    fn inside_corridors(maze: &Maze, p: Vec2) -> bool {
        let w = maze.width;
        (p[0] >= 0.0 && p[0] <= maze.x_end && p[1] >= 0.0 && p[1] <= w)
            || maze
                .branch_x
                .iter()
                .any(|&b| p[0] >= b && p[0] <= b + w && p[1] >= -maze.branch_length && p[1] <= 0.0)
    }

    #[test]
    fn collides_is_the_exact_test_on_every_wall() {
        // The broad phase (grid cell, path box with the sagitta bound) only
        // skips walls: over random poses and wheel speeds, including fast
        // turns whose half sweep passes π/2, `collides` answers exactly as
        // the exact distance test applied to every wall of the maze.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let spec = MazeSpec::default();
        let r = robot();
        let (mut hits, mut arcs_past_half_pi, mut cases) = (0, 0, 0);
        for m in 0..8 {
            let mut maze = Maze::new(&spec, 1.0 + m as f64, 0.5 + 0.3 * m as f64);
            maze.build_grid(r.radius + 0.05_f64.max(2.0 * r.v_max * r.dt));
            for _ in 0..4000 {
                let b = maze.bounds();
                let pose = at(
                    rng.random_range(b.x0..b.x1),
                    rng.random_range(b.y0..b.y1),
                    rng.random_range(-PI..PI),
                );
                let vmax = if rng.random_bool(0.1) { 40.0 } else { 1.0 } * r.v_max;
                let (vl, vr) = (rng.random_range(-vmax..vmax), rng.random_range(-vmax..vmax));
                let (next, path) = advance(pose, vl, vr, r.axle, r.dt);
                if let Path::Arc(a) = &path {
                    arcs_past_half_pi += usize::from(a.sweep.abs() > PI);
                }
                let brute = maze
                    .walls
                    .iter()
                    .any(|w| path_distance(&path, pose.pos(), w) < r.radius);
                let fast = collides(&maze, &path, pose.pos(), next.pos(), r.radius);
                assert_eq!(fast, brute, "pose {pose:?}, wheels {vl} {vr}");
                hits += usize::from(brute);
                cases += 1;
            }
        }
        assert!(
            hits > cases / 10 && hits < cases * 9 / 10,
            "{hits} of {cases}"
        );
        assert!(arcs_past_half_pi > 0);
    }

    #[test]
    fn no_tunnelling_at_v_max_in_many_directions() {
        // A robot in the middle of the avenue's start, 0.06 m from the west
        // wall, driven at v_max (0.05 m per step, more than the gap between
        // the disc and any wall) in 720 headings, with straight and curved
        // motions: it never ends a step overlapping a wall or across one.
        let maze = Maze::fixed(&MazeSpec::default());
        let r = robot();
        let mut hits = 0;
        for k in 0..720 {
            let theta = -PI + k as f64 * (2.0 * PI / 720.0);
            for wheels in [[1.0, 1.0], [1.0, 0.6], [0.6, 1.0], [-1.0, -1.0]] {
                let mut pose = at(0.06, 0.05, theta);
                for _ in 0..100 {
                    match step(&maze, &r, pose, wheels, [1.0, 1.0]) {
                        StepOutcome::Moved(p) => {
                            let clear = maze
                                .walls
                                .iter()
                                .map(|w| point_segment_distance(p.pos(), w))
                                .fold(f64::INFINITY, f64::min);
                            assert!(clear >= r.radius, "overlap at {p:?}");
                            assert!(inside_corridors(&maze, p.pos()), "escaped to {p:?}");
                            pose = p;
                        }
                        _ => {
                            hits += 1;
                            break;
                        }
                    }
                }
            }
        }
        // Every one of the 2,880 runs eventually hits a wall.
        assert_eq!(hits, 720 * 4);
    }

    #[test]
    fn no_tunnelling_at_corners() {
        // Drive at a branch's corner tips (wall end points) at v_max from
        // positions where the previous step is clear and the end point is
        // clear: the sweep must catch a tip grazed mid-step.
        let maze = Maze::fixed(&MazeSpec::default());
        let r = robot();
        let tip = [maze.branch_x[0], 0.0]; // west corner of branch 1
                                           // The path passes the tip at 0.02 m (< radius) mid-step: start and
                                           // end are 0.025 m before and after it, both farther than the radius.
        let y = tip[1] + 0.02;
        let from = at(tip[0] - 0.025, y, 0.0);
        let (to, path) = advance(from, 1.0, 1.0, r.axle, r.dt);
        assert!(point_segment_distance(from.pos(), &Segment::new(tip, tip)) > r.radius);
        assert!(point_segment_distance(to.pos(), &Segment::new(tip, tip)) > r.radius);
        assert!(collides(&maze, &path, from.pos(), to.pos(), r.radius));
        assert_eq!(
            step(&maze, &r, from, [1.0, 1.0], [1.0, 1.0]),
            StepOutcome::Collided
        );
        // The same on an arc: sample many arcs passing near each tip.
        let mut caught = 0;
        let mut total = 0;
        for &b in &maze.branch_x {
            for tip in [[b, 0.0], [b + maze.width, 0.0]] {
                for k in 0..200 {
                    let theta = -PI + k as f64 * (2.0 * PI / 200.0);
                    let from = at(
                        tip[0] - 0.04 * theta.cos(),
                        tip[1] - 0.04 * theta.sin(),
                        theta,
                    );
                    let (to, path) = advance(from, 1.0, 0.8, r.axle, r.dt);
                    let dense_min = (0..=1000)
                        .map(|i| {
                            let (p, _) = advance(from, 1.0, 0.8, r.axle, r.dt * i as f64 / 1000.0);
                            point_segment_distance(p.pos(), &Segment::new(tip, tip))
                        })
                        .fold(f64::INFINITY, f64::min);
                    if dense_min < r.radius - 1e-6 {
                        total += 1;
                        if collides(&maze, &path, from.pos(), to.pos(), r.radius) {
                            caught += 1;
                        }
                    }
                }
            }
        }
        assert!(
            total > 100,
            "the test must exercise grazing paths ({total})"
        );
        assert_eq!(caught, total);
    }

    #[test]
    fn crossing_a_thin_wall_is_a_collision() {
        // A step that would jump the branch-1 west wall (zero thickness)
        // from one side to the other collides.
        let maze = Maze::fixed(&MazeSpec::default());
        let r = robot();
        let b = maze.branch_x[0];
        let from = at(b - 0.03, -0.1, 0.0);
        assert_eq!(
            step(&maze, &r, from, [1.2, 1.2], [1.0, 1.0]),
            StepOutcome::Collided
        );
    }

    #[test]
    fn leaving_the_open_east_end_freezes() {
        let spec = MazeSpec::default();
        let maze = Maze::new(&spec, 10.0, 1.0);
        let r = robot();
        let from = at(maze.x_end - 0.01, 0.05, 0.0);
        assert_eq!(
            step(&maze, &r, from, [1.0, 1.0], [1.0, 1.0]),
            StepOutcome::LeftMaze
        );
        let closed = Maze::fixed(&spec);
        assert_eq!(
            step(&closed, &r, from, [1.0, 1.0], [1.0, 1.0]),
            StepOutcome::Collided
        );
    }

    #[test]
    fn commands_are_clamped() {
        assert_eq!(command(2.0), 1.0);
        assert_eq!(command(-3.0), -1.0);
        assert_eq!(command(f32::NAN), 0.0);
        assert_eq!(command(0.5), 0.5);
    }
}
