//! The eight infrared sensors (SPEC §3): single rays cast from the body's
//! perimeter at SIMBAD `KheperaRobot`'s angles, range `R` from the surface,
//! reading `1 - dist/R`, plus noise, clamped to `[0, 1]`, then cast to `f32`
//! for the controller.

use crate::controller::N_SENSORS;
use crate::geom::ray_segment;
use crate::math::sin_cos;
use crate::maze::{Maze, Rect, Segment, Vec2};
use crate::robot::Pose;

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Walls the reference's broad phase lists before it scans every wall.
const NEAR_CAP: usize = 32;

/// One ray: where it leaves the body and where it points, both relative to
/// the heading, rad, counter-clockwise positive, with their unit vectors
/// (`[cos, sin]`) in the robot's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Angle of the ray's origin on the body's perimeter.
    pub position: f64,
    /// Direction of the ray.
    pub direction: f64,
    /// `[cos, sin]` of `position`.
    pub position_unit: Vec2,
    /// `[cos, sin]` of `direction`.
    pub direction_unit: Vec2,
}

const C675: f64 = 0.382_683_432_365_089_8; // cos 67.5° = sin 22.5°
const S675: f64 = 0.923_879_532_511_286_7; // sin 67.5°
const R2: f64 = std::f64::consts::FRAC_1_SQRT_2;
const C15: f64 = 0.965_925_826_289_068_3;
const S15: f64 = 0.258_819_045_102_520_8;

/// SIMBAD's eight rays, in the controller's input order (SPEC §3 table).
pub const RAYS: [Ray; N_SENSORS] = [
    Ray {
        position: 67.5 * DEG,
        direction: 90.0 * DEG,
        position_unit: [C675, S675],
        direction_unit: [0.0, 1.0],
    },
    Ray {
        position: 45.0 * DEG,
        direction: 45.0 * DEG,
        position_unit: [R2, R2],
        direction_unit: [R2, R2],
    },
    Ray {
        position: 15.0 * DEG,
        direction: 0.0,
        position_unit: [C15, S15],
        direction_unit: [1.0, 0.0],
    },
    Ray {
        position: -15.0 * DEG,
        direction: 0.0,
        position_unit: [C15, -S15],
        direction_unit: [1.0, 0.0],
    },
    Ray {
        position: -45.0 * DEG,
        direction: -45.0 * DEG,
        position_unit: [R2, -R2],
        direction_unit: [R2, -R2],
    },
    Ray {
        position: -67.5 * DEG,
        direction: -90.0 * DEG,
        position_unit: [C675, -S675],
        direction_unit: [0.0, -1.0],
    },
    Ray {
        position: 202.5 * DEG,
        direction: 180.0 * DEG,
        position_unit: [-S675, -C675],
        direction_unit: [-1.0, 0.0],
    },
    Ray {
        position: 157.5 * DEG,
        direction: 180.0 * DEG,
        position_unit: [-S675, C675],
        direction_unit: [-1.0, 0.0],
    },
];

/// Each ray's `position_unit`, in [`RAYS`] order.
const RAY_POSITION: [Vec2; N_SENSORS] = ray_units(true);
/// Each ray's `direction_unit`, in [`RAYS`] order.
const RAY_DIRECTION: [Vec2; N_SENSORS] = ray_units(false);

const fn ray_units(position: bool) -> [Vec2; N_SENSORS] {
    let mut out = [[0.0; 2]; N_SENSORS];
    let mut k = 0;
    while k < N_SENSORS {
        out[k] = if position {
            RAYS[k].position_unit
        } else {
            RAYS[k].direction_unit
        };
        k += 1;
    }
    out
}

/// `1 / d` for each ray's world direction `d` (x components, then y), as
/// [`ray_world_rot`] computes `d`, when no component is zero: bitwise
/// `1.0 / d[0]`, `1.0 / d[1]` with four divisions instead of sixteen. The
/// eight directions of [`RAYS`] are, exactly, `±cos`, `±sin`, `±(cos·R2 -
/// sin·R2)` and `±(cos·R2 + sin·R2)` (a product with `0` or `±1` and a sum
/// with `±0` are exact, `x - (-y)` is `x + y`), and `1 / -x` is `-(1 / x)`.
#[inline(always)]
fn inverse_directions(sin: f64, cos: f64) -> ([f64; N_SENSORS], [f64; N_SENSORS]) {
    let base = [cos, sin, cos * R2 - sin * R2, cos * R2 + sin * R2];
    let mut inv = [0.0f64; 4];
    for k in 0..4 {
        inv[k] = 1.0 / base[k];
    }
    let [c, s, m, p] = inv;
    ([-s, m, c, c, p, s, -c, -c], [c, p, s, s, -m, -c, -s, -s])
}

/// Origin (m) and unit direction of ray `ray` for a robot of `radius` m at
/// `pose`: the robot-frame unit vectors rotated by the heading.
#[inline]
pub fn ray_world(pose: &Pose, radius: f64, ray: &Ray) -> (Vec2, Vec2) {
    let (s, c) = sin_cos(pose.theta);
    ray_world_rot(pose, radius, ray, s, c)
}

#[inline]
fn ray_world_rot(pose: &Pose, radius: f64, ray: &Ray, s: f64, c: f64) -> (Vec2, Vec2) {
    let [px, py] = ray.position_unit;
    let [dx, dy] = ray.direction_unit;
    (
        [
            pose.x + radius * (c * px - s * py),
            pose.y + radius * (s * px + c * py),
        ],
        [c * dx - s * dy, s * dx + c * dy],
    )
}

/// Distance (m) from each ray's origin to the first wall along it, if one
/// is within `range` m.
pub fn ray_distances(
    maze: &Maze,
    pose: &Pose,
    radius: f64,
    range: f64,
) -> [Option<f64>; N_SENSORS] {
    // Broad phase: only walls whose box meets the box of everything the rays
    // can reach.
    let reach = radius + range;
    let (bx0, bx1, by0, by1) = (
        pose.x - reach,
        pose.x + reach,
        pose.y - reach,
        pose.y + reach,
    );
    let mut near = [0usize; NEAR_CAP];
    let mut n_near = 0;
    let mut overflow = false;
    for i in maze.candidates(bx0, bx1) {
        let w = &maze.wall_boxes[i];
        if w.x0 <= bx1 && w.x1 >= bx0 && w.y0 <= by1 && w.y1 >= by0 {
            if n_near < near.len() {
                near[n_near] = i;
                n_near += 1;
            } else {
                overflow = true;
            }
        }
    }
    let mut out = [None; N_SENSORS];
    let (sin, cos) = sin_cos(pose.theta);
    for (k, ray) in RAYS.iter().enumerate() {
        let (o, d) = ray_world_rot(pose, radius, ray, sin, cos);
        // The ray's own box, to skip walls it cannot reach.
        let e = [o[0] + range * d[0], o[1] + range * d[1]];
        let (rx0, rx1) = (o[0].min(e[0]), o[0].max(e[0]));
        let (ry0, ry1) = (o[1].min(e[1]), o[1].max(e[1]));
        let inv = [1.0 / d[0], 1.0 / d[1]];
        let mut best: Option<f64> = None;
        let mut consider = |i: usize| {
            let b = &maze.wall_boxes[i];
            if b.x0 > rx1 || b.x1 < rx0 || b.y0 > ry1 || b.y1 < ry0 {
                return;
            }
            let limit = best.unwrap_or(range);
            if let Some(t) = ray_wall(o, d, inv, &maze.walls[i], b, limit) {
                if best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
        };
        if overflow {
            (0..maze.walls.len()).for_each(&mut consider);
        } else {
            near[..n_near].iter().for_each(|&i| consider(i));
        }
        out[k] = best;
    }
    out
}

/// Ray cast on one wall, with a fast path for axis-aligned walls (all of
/// SPEC's): one multiplication by the precomputed inverse direction instead
/// of the general solve. Same results as [`ray_segment`] up to rounding.
#[inline]
fn ray_wall(o: Vec2, d: Vec2, inv: Vec2, w: &Segment, b: &Rect, max: f64) -> Option<f64> {
    if w.a[1] == w.b[1] && d[1] != 0.0 {
        let t = (w.a[1] - o[1]) * inv[1];
        let x = o[0] + t * d[0];
        return (t >= 0.0 && t <= max && x >= b.x0 && x <= b.x1).then_some(t);
    }
    if w.a[0] == w.b[0] && d[0] != 0.0 {
        let t = (w.a[0] - o[0]) * inv[0];
        let y = o[1] + t * d[1];
        return (t >= 0.0 && t <= max && y >= b.y0 && y <= b.y1).then_some(t);
    }
    ray_segment(o, d, w, max)
}

/// The noiseless reading of a ray: `1 - dist/R` on a hit within `R`, else 0.
#[inline]
pub fn reading(dist: Option<f64>, range: f64) -> f64 {
    dist.map_or(0.0, |d| 1.0 - d / range)
}

/// The eight readings the controller sees: noiseless reading plus `noise`,
/// clamped to `[0, 1]`, cast to `f32`.
pub fn read(
    maze: &Maze,
    pose: &Pose,
    radius: f64,
    range: f64,
    noise: &[f64; N_SENSORS],
    out: &mut [f32; N_SENSORS],
) {
    let dists = ray_distances(maze, pose, radius, range);
    for k in 0..N_SENSORS {
        out[k] = (reading(dists[k], range) + noise[k]).clamp(0.0, 1.0) as f32;
    }
}

/// Bitwise the same readings as [`read`], computed faster: every wall of
/// the robot's grid cell ([`Maze::axis_walls`], pre-split into horizontal
/// and vertical walls) is tested against all eight rays at once (`[f64; 8]`
/// per quantity, which the compiler turns into vector instructions),
/// branch-free. Each ray's distance is the minimum, over the walls whose box
/// meets the ray's box and that the ray hits within `range`, of exactly the
/// expressions of the reference's axis-aligned path (same operations, same
/// order, no FMA). The reference takes the same minimum over a subset of
/// these walls (its broad phase only drops walls that cannot meet a ray's
/// box), and a minimum does not depend on the order of the walls, so the
/// readings are the reference's bit for bit (tested on random poses).
///
/// `sin_cos` is [`sin_cos`]`(pose.theta)`. Where the reference would take
/// another branch (a ray direction with an exactly zero component, a wall
/// that is not axis-aligned, a maze without its grid) this calls [`read`].
#[inline(always)]
pub fn read_fast(
    maze: &Maze,
    pose: &Pose,
    sin_cos: (f64, f64),
    radius: f64,
    range: f64,
    noise: &[f64; N_SENSORS],
    out: &mut [f32; N_SENSORS],
) {
    const N: usize = N_SENSORS;
    let reach = radius + range;
    let walls = match maze.axis_walls(pose.x - reach, pose.x + reach) {
        Some(w) if !w.other => w,
        _ => return read(maze, pose, radius, range, noise, out),
    };
    let (sin, cos) = sin_cos;
    let mut ox = [0.0f64; N];
    let mut oy = [0.0f64; N];
    let mut dx = [0.0f64; N];
    let mut dy = [0.0f64; N];
    // `ray_world_rot`'s expressions, one quantity for all rays at a time.
    for k in 0..N {
        let ([px, py], [ux, uy]) = (RAY_POSITION[k], RAY_DIRECTION[k]);
        ox[k] = pose.x + radius * (cos * px - sin * py);
        oy[k] = pose.y + radius * (sin * px + cos * py);
        dx[k] = cos * ux - sin * uy;
        dy[k] = sin * ux + cos * uy;
    }
    if dx.iter().chain(&dy).any(|&v| v == 0.0) {
        return read(maze, pose, radius, range, noise, out);
    }
    let mut rx0 = [0.0f64; N];
    let mut rx1 = [0.0f64; N];
    let mut ry0 = [0.0f64; N];
    let mut ry1 = [0.0f64; N];
    for k in 0..N {
        let (ex, ey) = (ox[k] + range * dx[k], oy[k] + range * dy[k]);
        (rx0[k], rx1[k]) = (ox[k].min(ex), ox[k].max(ex));
        (ry0[k], ry1[k]) = (oy[k].min(ey), oy[k].max(ey));
    }
    let (ix, iy) = inverse_directions(sin, cos);
    // The reference's broad phase, kept so that the sets of walls compared
    // are the same even at the last ulp of the reach.
    let (bx0, bx1, by0, by1) = (
        pose.x - reach,
        pose.x + reach,
        pose.y - reach,
        pose.y + reach,
    );
    let near = |b: &Rect| b.x0 <= bx1 && b.x1 >= bx0 && b.y0 <= by1 && b.y1 >= by0;
    let mut n_near = 0;
    let mut best = [f64::INFINITY; N];
    for (at, b) in walls.h {
        if !near(b) {
            continue;
        }
        n_near += 1;
        for k in 0..N {
            let miss = (b.x0 > rx1[k]) | (b.x1 < rx0[k]) | (b.y0 > ry1[k]) | (b.y1 < ry0[k]);
            let t = (at - oy[k]) * iy[k];
            let x = ox[k] + t * dx[k];
            let hit = !miss & (t >= 0.0) & (t <= range) & (x >= b.x0) & (x <= b.x1);
            best[k] = if hit & (t < best[k]) { t } else { best[k] };
        }
    }
    for (at, b) in walls.v {
        if !near(b) {
            continue;
        }
        n_near += 1;
        for k in 0..N {
            let miss = (b.x0 > rx1[k]) | (b.x1 < rx0[k]) | (b.y0 > ry1[k]) | (b.y1 < ry0[k]);
            let t = (at - ox[k]) * ix[k];
            let y = oy[k] + t * dy[k];
            let hit = !miss & (t >= 0.0) & (t <= range) & (y >= b.y0) & (y <= b.y1);
            best[k] = if hit & (t < best[k]) { t } else { best[k] };
        }
    }
    if n_near > NEAR_CAP {
        // The reference then scans every wall.
        return read(maze, pose, radius, range, noise, out);
    }
    for k in 0..N {
        let r = if best[k] <= range {
            1.0 - best[k] / range
        } else {
            0.0
        };
        out[k] = (r + noise[k]).clamp(0.0, 1.0) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::MazeSpec;

    #[test]
    fn inverse_directions_are_bitwise_one_over_the_directions() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let pose = Pose::default();
        let mut headings: Vec<f64> = (0..200_000)
            .map(|_| rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
            .collect();
        // Multiples of 45° and their neighbours, where components cancel.
        for k in -8..=8 {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            headings.extend([a, a.next_up(), a.next_down()]);
        }
        let mut checked = 0;
        for theta in headings {
            let (s, c) = theta.sin_cos();
            let (ix, iy) = inverse_directions(s, c);
            let dirs: Vec<Vec2> = RAYS
                .iter()
                .map(|r| ray_world_rot(&pose, 0.03, r, s, c).1)
                .collect();
            if dirs.iter().any(|d| d[0] == 0.0 || d[1] == 0.0) {
                continue; // `read_fast` hands these to `read`
            }
            for (k, d) in dirs.iter().enumerate() {
                assert_eq!(
                    (1.0 / d[0]).to_bits(),
                    ix[k].to_bits(),
                    "x of ray {k} at {theta}"
                );
                assert_eq!(
                    (1.0 / d[1]).to_bits(),
                    iy[k].to_bits(),
                    "y of ray {k} at {theta}"
                );
            }
            checked += 1;
        }
        assert!(checked > 199_000);
    }

    #[test]
    fn read_fast_is_bitwise_read() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let spec = MazeSpec::default();
        let (radius, range) = (0.0275f64, 0.05f64);
        let mut mazes = vec![Maze::fixed(&spec)];
        for _ in 0..6 {
            mazes.push(Maze::new(
                &spec,
                rng.random_range(1.0..12.0),
                rng.random_range(0.2..3.0),
            ));
        }
        let (mut poses, mut with_hits) = (0, 0);
        for mut m in mazes {
            m.build_grid(radius + range.max(0.02));
            let b = m.bounds();
            for i in 0..40_000 {
                // Mostly anywhere in the maze's box; every 8th pose heading
                // exactly along an axis (the fallback).
                let theta = if i % 8 == 0 {
                    [0.0, std::f64::consts::FRAC_PI_2, -std::f64::consts::PI][i % 3]
                } else {
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
                };
                let pose = Pose {
                    x: rng.random_range(b.x0 - 0.05..b.x1 + 0.05),
                    y: rng.random_range(b.y0 - 0.05..b.y1 + 0.05),
                    theta,
                };
                let noise: [f64; N_SENSORS] = std::array::from_fn(|_| rng.random_range(-0.1..0.1));
                let (mut want, mut got) = ([0f32; N_SENSORS], [9f32; N_SENSORS]);
                read(&m, &pose, radius, range, &noise, &mut want);
                read_fast(
                    &m,
                    &pose,
                    sin_cos(pose.theta),
                    radius,
                    range,
                    &noise,
                    &mut got,
                );
                let bits = |v: &[f32; N_SENSORS]| v.map(f32::to_bits);
                assert_eq!(bits(&got), bits(&want), "{pose:?}");
                poses += 1;
                if ray_distances(&m, &pose, radius, range)
                    .iter()
                    .any(Option::is_some)
                {
                    with_hits += 1;
                }
            }
        }
        // The comparison covered many poses that see walls.
        assert!(with_hits * 5 > poses, "{with_hits} of {poses}");
    }

    #[test]
    fn ray_units_match_their_angles() {
        for r in RAYS {
            assert!((r.position_unit[0] - r.position.cos()).abs() < 1e-15);
            assert!((r.position_unit[1] - r.position.sin()).abs() < 1e-15);
            assert!((r.direction_unit[0] - r.direction.cos()).abs() < 1e-15);
            assert!((r.direction_unit[1] - r.direction.sin()).abs() < 1e-15);
        }
    }

    #[test]
    fn centred_in_the_avenue_by_hand() {
        // Centre (0.5, 0.05) heading east in a 0.1 m corridor, far from any
        // branch: rays 0 and 5 hit the north/south walls at
        // 0.05 - 0.0275 sin(67.5°); the others see nothing within 0.05 m
        // except rays 1 and 4 (45°), at (0.05 - 0.0275 sin 45°) √2.
        let m = Maze::new(&MazeSpec::default(), 10.0, 1.0);
        let pose = Pose {
            x: 0.5,
            y: 0.05,
            theta: 0.0,
        };
        let d = ray_distances(&m, &pose, 0.0275, 0.05);
        let side = 0.05 - 0.0275 * (67.5 * DEG).sin();
        let diag = (0.05 - 0.0275 * (45.0 * DEG).sin()) * 2f64.sqrt();
        assert!((d[0].unwrap() - side).abs() < 1e-12);
        assert!((d[5].unwrap() - side).abs() < 1e-12);
        assert!((d[1].unwrap() - diag).abs() < 1e-12);
        assert!((d[4].unwrap() - diag).abs() < 1e-12);
        assert_eq!(d[2], None);
        assert_eq!(d[3], None);
        assert_eq!(d[6], None);
        assert_eq!(d[7], None);
        assert!((reading(d[0], 0.05) - (1.0 - side / 0.05)).abs() < 1e-15);
        // Facing the west wall 0.04 m away: front-back rays 6 and 7 see
        // nothing, but turned round rays 2 and 3 see it at
        // 0.04 - 0.0275 cos 15°.
        let back = Pose {
            x: 0.04,
            y: 0.05,
            theta: std::f64::consts::PI,
        };
        let d = ray_distances(&m, &back, 0.0275, 0.05);
        let front = 0.04 - 0.0275 * (15.0 * DEG).cos();
        assert!((d[2].unwrap() - front).abs() < 1e-12);
        assert!((d[3].unwrap() - front).abs() < 1e-12);
    }

    #[test]
    fn readings_clamp_and_cast() {
        let m = Maze::new(&MazeSpec::default(), 10.0, 1.0);
        let pose = Pose {
            x: 0.5,
            y: 0.05,
            theta: 0.0,
        };
        let mut out = [0f32; 8];
        let mut noise = [0.0; 8];
        noise[0] = 1.0; // pushes ray 0 above 1
        noise[2] = -0.3; // pushes ray 2 (no hit: 0) below 0
        noise[3] = 0.25;
        read(&m, &pose, 0.0275, 0.05, &noise, &mut out);
        assert_eq!(out[0], 1.0);
        assert_eq!(out[2], 0.0);
        assert_eq!(out[3], 0.25);
        let side = 1.0 - (0.05 - 0.0275 * (67.5 * DEG).sin()) / 0.05;
        assert_eq!(out[5], side as f32);
    }
}
