//! Cross-check of the sensor ray casts against parry2d (f64): for 10,000
//! random poses in random mazes, every ray's hit distance (or miss) equals
//! parry's ray cast on the same wall segments to 1e-6 m.

use common::epoch::epochs;
use common::maze::Maze;
use common::robot::Pose;
use common::seeds::{rng, uniform};
use common::sensors::{ray_distances, ray_world, RAYS};
use common::spec::ExperimentSpec;
use parry2d_f64::math::{Point, Vector};
use parry2d_f64::query::{Ray, RayCast};
use parry2d_f64::shape::Segment as PSegment;

fn parry_distance(maze: &Maze, origin: [f64; 2], dir: [f64; 2], range: f64) -> Option<f64> {
    let ray = Ray::new(
        Point::new(origin[0], origin[1]),
        Vector::new(dir[0], dir[1]),
    );
    maze.walls
        .iter()
        .filter_map(|w| {
            let s = PSegment::new(Point::new(w.a[0], w.a[1]), Point::new(w.b[0], w.b[1]));
            s.cast_local_ray(&ray, range, true)
        })
        .min_by(|a, b| a.total_cmp(b))
}

/// A random pose: 70% inside the corridors (avenue or a branch), 30%
/// anywhere in the maze's bounding box (rays then start outside the walls
/// too, which both implementations must handle alike).
fn random_pose(maze: &Maze, r: &mut impl rand::RngCore) -> Pose {
    let theta = uniform(r, -std::f64::consts::PI, std::f64::consts::PI);
    let pick = uniform(r, 0.0, 1.0);
    let w = maze.width;
    let (x, y) = if pick < 0.4 {
        (uniform(r, 0.0, maze.x_end), uniform(r, 0.0, w))
    } else if pick < 0.7 {
        let b = maze.branch_x
            [(uniform(r, 0.0, maze.branch_x.len() as f64) as usize).min(maze.branch_x.len() - 1)];
        (uniform(r, b, b + w), uniform(r, -maze.branch_length, 0.0))
    } else {
        let bb = maze.bounds();
        (
            uniform(r, bb.x0 - 0.05, bb.x1 + 0.05),
            uniform(r, bb.y0 - 0.05, bb.y1 + 0.05),
        )
    };
    Pose { x, y, theta }
}

#[test]
fn rays_match_parry2d_on_10000_random_poses() {
    let spec = ExperimentSpec::default();
    let radius = spec.robot.radius;
    let descs = epochs(&spec, 2024, "parry-test", 0, 100);
    let mut r = rng(2024, "parry-poses", 0, 0);
    let (mut hits, mut rays, mut worst) = (0usize, 0usize, 0.0f64);
    for (m, desc) in descs.iter().enumerate() {
        // Alternate open and closed east ends.
        let maze = Maze::with_east_end(&spec.maze, desc.d, desc.d_prime, m % 2 == 1);
        for _ in 0..100 {
            let pose = random_pose(&maze, &mut r);
            // The sensors' range, and a longer one to exercise far hits.
            for range in [spec.sensors.range, 0.5] {
                let ours = ray_distances(&maze, &pose, radius, range);
                for (k, ray) in RAYS.iter().enumerate() {
                    let (o, d) = ray_world(&pose, radius, ray);
                    let theirs = parry_distance(&maze, o, d, range);
                    rays += 1;
                    match (ours[k], theirs) {
                        (None, None) => {}
                        (Some(a), Some(b)) => {
                            hits += 1;
                            worst = worst.max((a - b).abs());
                            assert!(
                                (a - b).abs() <= 1e-6,
                                "ray {k} at {pose:?}, range {range}: ours {a}, parry {b}"
                            );
                        }
                        (a, b) => {
                            panic!("ray {k} at {pose:?}, range {range}: ours {a:?}, parry {b:?}")
                        }
                    }
                }
            }
        }
    }
    assert_eq!(rays, 100 * 100 * 2 * 8);
    // The comparison must be about real hits, not only misses.
    assert!(hits > rays / 4, "only {hits} hits of {rays} rays");
    assert!(worst <= 1e-6);
}
