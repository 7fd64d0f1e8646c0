//! The eight infrared sensors (SPEC §3): single rays cast from the body's
//! perimeter at SIMBAD `KheperaRobot`'s angles, range `R` from the surface,
//! reading `1 - dist/R`, plus noise, clamped to `[0, 1]`, then cast to `f32`
//! for the controller.

use crate::controller::N_SENSORS;
use crate::geom::ray_segment;
use crate::maze::{Maze, Vec2};
use crate::robot::Pose;

const DEG: f64 = std::f64::consts::PI / 180.0;

/// One ray: where it leaves the body and where it points, both relative to
/// the heading, rad, counter-clockwise positive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Angle of the ray's origin on the body's perimeter.
    pub position: f64,
    /// Direction of the ray.
    pub direction: f64,
}

/// SIMBAD's eight rays, in the controller's input order (SPEC §3 table).
pub const RAYS: [Ray; N_SENSORS] = [
    Ray {
        position: 67.5 * DEG,
        direction: 90.0 * DEG,
    },
    Ray {
        position: 45.0 * DEG,
        direction: 45.0 * DEG,
    },
    Ray {
        position: 15.0 * DEG,
        direction: 0.0,
    },
    Ray {
        position: -15.0 * DEG,
        direction: 0.0,
    },
    Ray {
        position: -45.0 * DEG,
        direction: -45.0 * DEG,
    },
    Ray {
        position: -67.5 * DEG,
        direction: -90.0 * DEG,
    },
    Ray {
        position: 202.5 * DEG,
        direction: 180.0 * DEG,
    },
    Ray {
        position: 157.5 * DEG,
        direction: 180.0 * DEG,
    },
];

/// Origin (m) and unit direction of ray `ray` for a robot of `radius` m at
/// `pose`.
#[inline]
pub fn ray_world(pose: &Pose, radius: f64, ray: &Ray) -> (Vec2, Vec2) {
    let (sp, cp) = (pose.theta + ray.position).sin_cos();
    let (sd, cd) = (pose.theta + ray.direction).sin_cos();
    ([pose.x + radius * cp, pose.y + radius * sp], [cd, sd])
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
    let mut near = [0usize; 64];
    let mut n_near = 0;
    let mut overflow = false;
    for (i, w) in maze.walls.iter().enumerate() {
        if w.a[0].min(w.b[0]) <= bx1
            && w.a[0].max(w.b[0]) >= bx0
            && w.a[1].min(w.b[1]) <= by1
            && w.a[1].max(w.b[1]) >= by0
        {
            if n_near < near.len() {
                near[n_near] = i;
                n_near += 1;
            } else {
                overflow = true;
            }
        }
    }
    let mut out = [None; N_SENSORS];
    for (k, ray) in RAYS.iter().enumerate() {
        let (o, d) = ray_world(pose, radius, ray);
        let mut best: Option<f64> = None;
        let mut consider = |i: usize| {
            let limit = best.unwrap_or(range);
            if let Some(t) = ray_segment(o, d, &maze.walls[i], limit) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::MazeSpec;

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
