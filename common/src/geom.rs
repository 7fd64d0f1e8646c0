//! Plane geometry in `f64`: distances between points, segments and circular
//! arcs, and ray casts on segments. Used by the swept collision test and the
//! sensors.

use crate::maze::{Segment, Vec2};

#[inline]
fn sub(a: Vec2, b: Vec2) -> Vec2 {
    [a[0] - b[0], a[1] - b[1]]
}
#[inline]
fn dot(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
#[inline]
fn cross(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}
#[inline]
fn norm2(a: Vec2) -> f64 {
    dot(a, a)
}

/// Distance from point `p` to segment `s`.
#[inline]
pub fn point_segment_distance(p: Vec2, s: &Segment) -> f64 {
    let ab = sub(s.b, s.a);
    let ap = sub(p, s.a);
    let l2 = norm2(ab);
    let t = if l2 > 0.0 {
        (dot(ap, ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [s.a[0] + t * ab[0], s.a[1] + t * ab[1]];
    norm2(sub(p, q)).sqrt()
}

/// Whether segments `p` and `q` intersect (touching included).
fn segments_intersect(p: &Segment, q: &Segment) -> bool {
    let d1 = cross(sub(q.b, q.a), sub(p.a, q.a));
    let d2 = cross(sub(q.b, q.a), sub(p.b, q.a));
    let d3 = cross(sub(p.b, p.a), sub(q.a, p.a));
    let d4 = cross(sub(p.b, p.a), sub(q.b, p.a));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    // Collinear or touching cases are covered by the endpoint distances
    // being zero.
    false
}

/// Distance between segments `p` and `q` (0 when they cross).
pub fn segment_segment_distance(p: &Segment, q: &Segment) -> f64 {
    if segments_intersect(p, q) {
        return 0.0;
    }
    point_segment_distance(p.a, q)
        .min(point_segment_distance(p.b, q))
        .min(point_segment_distance(q.a, p))
        .min(point_segment_distance(q.b, p))
}

/// A circular arc: centre `c`, radius `r > 0`, from angle `start` sweeping
/// `sweep` radians (counter-clockwise when positive). The unit directions
/// and end points are cached at construction, so distance queries need no
/// trigonometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arc {
    /// Centre, m.
    pub c: Vec2,
    /// Radius, m.
    pub r: f64,
    /// Angle of the first end seen from the centre, rad.
    pub start: f64,
    /// Signed swept angle, rad.
    pub sweep: f64,
    u0: Vec2,
    u1: Vec2,
    e0: Vec2,
    e1: Vec2,
}

impl Arc {
    /// The arc from angle `start` sweeping `sweep` on the circle `(c, r)`.
    pub fn new(c: Vec2, r: f64, start: f64, sweep: f64) -> Self {
        let (s0, c0) = crate::math::sin_cos(start);
        let (s1, c1) = crate::math::sin_cos(start + sweep);
        Self::with_ends(c, r, start, sweep, [c0, s0], [c1, s1])
    }

    /// The same, with the unit directions of the two ends from the centre
    /// given (when the caller knows them without trigonometry).
    pub fn with_ends(c: Vec2, r: f64, start: f64, sweep: f64, u0: Vec2, u1: Vec2) -> Self {
        Self {
            c,
            r,
            start,
            sweep,
            u0,
            u1,
            e0: [c[0] + r * u0[0], c[1] + r * u0[1]],
            e1: [c[0] + r * u1[0], c[1] + r * u1[1]],
        }
    }

    /// The point at angle `phi` on the arc's circle.
    #[inline]
    pub fn point_at(&self, phi: f64) -> Vec2 {
        [
            self.c[0] + self.r * crate::math::cos(phi),
            self.c[1] + self.r * crate::math::sin(phi),
        ]
    }

    /// The arc's end points.
    #[inline]
    pub fn ends(&self) -> (Vec2, Vec2) {
        (self.e0, self.e1)
    }

    /// Whether direction `v` from the centre (any length > 0) lies within
    /// the swept angular range (ends included).
    #[inline]
    fn covers_direction(&self, v: Vec2) -> bool {
        let sign = if self.sweep >= 0.0 { 1.0 } else { -1.0 };
        let a = self.sweep.abs();
        if a >= std::f64::consts::TAU {
            true
        } else if a <= std::f64::consts::PI {
            sign * cross(self.u0, v) >= 0.0 && sign * cross(v, self.u1) >= 0.0
        } else {
            // Outside exactly when strictly inside the complementary arc
            // (from u1 on to u0, less than π).
            !(sign * cross(self.u1, v) > 0.0 && sign * cross(v, self.u0) > 0.0)
        }
    }

    /// Distance from point `p` to the arc.
    pub fn point_distance(&self, p: Vec2) -> f64 {
        let v = sub(p, self.c);
        let n = norm2(v).sqrt();
        let (e0, e1) = self.ends();
        let ends = norm2(sub(p, e0)).sqrt().min(norm2(sub(p, e1)).sqrt());
        if n > 0.0 && self.covers_direction(v) {
            (n - self.r).abs().min(ends)
        } else {
            ends
        }
    }

    /// Distance between the arc and segment `s` (0 when they cross). Exact:
    /// the minimum over the end points of each to the other, the interior
    /// critical pair (the arc points along the segment's normal through the
    /// centre), and crossings of the segment with the arc.
    pub fn segment_distance(&self, s: &Segment) -> f64 {
        let (e0, e1) = self.ends();
        let mut best = point_segment_distance(e0, s)
            .min(point_segment_distance(e1, s))
            .min(self.point_distance(s.a))
            .min(self.point_distance(s.b));
        let ab = sub(s.b, s.a);
        let l2 = norm2(ab);
        if l2 == 0.0 {
            return best;
        }
        // Projection of the centre on the segment's line.
        let t = dot(sub(self.c, s.a), ab) / l2;
        let q = [s.a[0] + t * ab[0], s.a[1] + t * ab[1]];
        let cq = sub(q, self.c);
        let h = norm2(cq).sqrt();
        if (0.0..=1.0).contains(&t) {
            // Interior critical pair: arc points c ± r n̂, segment point q.
            if h > 0.0 {
                let nh = [cq[0] / h, cq[1] / h];
                if self.covers_direction(nh) {
                    best = best.min((h - self.r).abs());
                }
                if self.covers_direction([-nh[0], -nh[1]]) {
                    best = best.min(h + self.r);
                }
            } else {
                // The line passes through the centre: the arc points along
                // the line's normal are at distance r from q.
                let nh = [-ab[1], ab[0]];
                if self.covers_direction(nh) || self.covers_direction([ab[1], -ab[0]]) {
                    best = best.min(self.r);
                }
            }
        }
        // Crossings of the segment's line with the circle, inside both.
        if h <= self.r {
            let half = (self.r * self.r - h * h).max(0.0).sqrt() / l2.sqrt();
            for tt in [t - half, t + half] {
                if (0.0..=1.0).contains(&tt) {
                    let x = [s.a[0] + tt * ab[0], s.a[1] + tt * ab[1]];
                    if self.covers_direction(sub(x, self.c)) {
                        return 0.0;
                    }
                }
            }
        }
        best
    }
}

/// Distance along a ray from `origin` in unit direction `dir` to the first
/// point of segment `s`, if it is at most `max_dist`. A ray parallel to the
/// segment hits it only when collinear with it (then at its nearest point
/// ahead).
#[inline]
pub fn ray_segment(origin: Vec2, dir: Vec2, s: &Segment, max_dist: f64) -> Option<f64> {
    let e = sub(s.b, s.a);
    let denom = cross(dir, e);
    let ao = sub(s.a, origin);
    if denom != 0.0 {
        let t = cross(ao, e) / denom;
        let u = cross(ao, dir) / denom;
        if t >= 0.0 && t <= max_dist && (0.0..=1.0).contains(&u) {
            return Some(t);
        }
        return None;
    }
    // Parallel: a hit only if collinear.
    if cross(ao, dir) != 0.0 {
        return None;
    }
    let ta = dot(ao, dir);
    let tb = dot(sub(s.b, origin), dir);
    let (lo, hi) = if ta <= tb { (ta, tb) } else { (tb, ta) };
    if hi < 0.0 {
        return None;
    }
    let t = lo.max(0.0);
    (t <= max_dist).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn seg(ax: f64, ay: f64, bx: f64, by: f64) -> Segment {
        Segment::new([ax, ay], [bx, by])
    }

    #[test]
    fn point_segment_by_hand() {
        let s = seg(0.0, 0.0, 1.0, 0.0);
        assert_eq!(point_segment_distance([0.5, 2.0], &s), 2.0);
        assert_eq!(point_segment_distance([-3.0, 4.0], &s), 5.0);
        assert_eq!(point_segment_distance([4.0, -4.0], &s), 5.0);
        assert_eq!(point_segment_distance([0.25, 0.0], &s), 0.0);
    }

    #[test]
    fn segment_segment_by_hand() {
        let s = seg(0.0, 0.0, 1.0, 0.0);
        assert_eq!(segment_segment_distance(&s, &seg(0.5, -1.0, 0.5, 1.0)), 0.0);
        assert_eq!(
            segment_segment_distance(&s, &seg(2.0, 1.0, 2.0, 3.0)),
            2f64.sqrt()
        );
        assert_eq!(segment_segment_distance(&s, &seg(0.0, 0.5, 1.0, 0.5)), 0.5);
    }

    #[test]
    fn ray_segment_by_hand() {
        let s = seg(1.0, -1.0, 1.0, 1.0);
        assert_eq!(ray_segment([0.0, 0.0], [1.0, 0.0], &s, 5.0), Some(1.0));
        assert_eq!(ray_segment([0.0, 0.0], [1.0, 0.0], &s, 0.5), None);
        assert_eq!(ray_segment([0.0, 0.0], [-1.0, 0.0], &s, 5.0), None);
        let d = [0.6, 0.8];
        assert_eq!(ray_segment([0.0, 0.0], d, &s, 5.0), None); // passes above (1, 1)
        let tall = seg(1.0, -1.0, 1.0, 2.0);
        let t = ray_segment([0.0, 0.0], d, &tall, 5.0).unwrap();
        assert!((t - 1.0 / 0.6).abs() < 1e-15);
        // collinear
        let h = seg(2.0, 0.0, 3.0, 0.0);
        assert_eq!(ray_segment([0.0, 0.0], [1.0, 0.0], &h, 5.0), Some(2.0));
    }

    #[test]
    fn arc_distance_by_hand() {
        // Quarter circle of radius 1 about the origin from (1,0) to (0,1).
        let a = Arc::new([0.0, 0.0], 1.0, 0.0, std::f64::consts::FRAC_PI_2);
        // A vertical segment at x = 2 spanning the arc's height.
        assert!((a.segment_distance(&seg(2.0, -1.0, 2.0, 1.0)) - 1.0).abs() < 1e-15);
        // A segment through the arc.
        assert_eq!(a.segment_distance(&seg(0.0, 0.0, 2.0, 2.0)), 0.0);
        // A horizontal segment below the arc's span: nearest is (1,0).
        assert!((a.segment_distance(&seg(-1.0, -0.5, 1.0, -0.5)) - 0.5).abs() < 1e-15);
        // The centre side: the segment x = 0.5 inside the circle, y in
        // [-0.2, 0.2]: nearest is its end (0.5, 0.2), at 1 - sqrt(0.29).
        let want = 1.0 - 0.29f64.sqrt();
        assert!((a.segment_distance(&seg(0.5, -0.2, 0.5, 0.2)) - want).abs() < 1e-15);
        // Clockwise sweep covers the other quadrant: (1,0) to (0,-1).
        let b = Arc::new([0.0, 0.0], 1.0, 0.0, -std::f64::consts::FRAC_PI_2);
        assert!((b.segment_distance(&seg(-1.0, 1.5, 1.0, 1.5)) - 1.5).abs() < 1e-15);
        assert!((b.point_distance([0.0, -2.0]) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn arc_distance_matches_dense_sampling() {
        let mut rng = crate::seeds::rng(1, "geom-test", 0, 0);
        for _ in 0..2_000 {
            // Sweeps beyond ±π exercise the complementary-arc test.
            let arc = Arc::new(
                [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
                rng.random_range(0.05..1.0),
                rng.random_range(-4.0..4.0),
                rng.random_range(-6.0..6.0),
            );
            let s = seg(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
            let exact = arc.segment_distance(&s);
            let n = 4_000;
            let sampled = (0..=n)
                .map(|i| {
                    let phi = arc.start + arc.sweep * i as f64 / n as f64;
                    point_segment_distance(arc.point_at(phi), &s)
                })
                .fold(f64::INFINITY, f64::min);
            // Sampling can only overestimate, by at most the half spacing.
            let spacing = arc.r * arc.sweep.abs() / n as f64;
            assert!(
                exact <= sampled + 1e-12,
                "exact {exact} > sampled {sampled}"
            );
            assert!(
                sampled - exact <= spacing,
                "exact {exact}, sampled {sampled}"
            );
        }
    }
}
