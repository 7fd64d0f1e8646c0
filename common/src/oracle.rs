//! A hand-written controller with explicit memory, to show that the task is
//! solvable with the robot's sensors (issue 2, item 10).
//!
//! It drives east along the avenue, estimating its heading and its distance
//! to the north wall with a small extended Kalman filter (motion from its
//! own commands, measurements from its side and diagonal rays through the
//! ray geometry) and steering back to the centre line, and counts branch
//! openings with its right-side ray (ray 5, pointing south): a reading that
//! drops to about 0 is an opening, a reading back near the centre value is
//! wall. When the target branch's opening begins, it drives on to the
//! branch's centre by dead reckoning, turns in place to face south
//! (correcting for its estimated heading), goes down the branch keeping
//! centred between its walls, and stops when its front rays see the dead
//! end. Its memory is the opening counter, the phase and the pose estimate.
//!
//! It is designed for SPEC's default geometry (a corridor narrow enough
//! that the side rays see both walls from the centre line); it reads only
//! the 8 sensors, like any evolved controller, and knows the robot's and the
//! maze's nominal dimensions, as its designer did.

use crate::controller::{Controller, N_SENSORS, N_WHEELS};
use crate::math;
use crate::spec::ExperimentSpec;

/// What the oracle is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OraclePhase {
    /// Driving east, counting openings.
    Avenue,
    /// Past the start of the target opening: `left` steps of `per_step` m to
    /// the branch's centre.
    Approach { left: u32, per_step: f64 },
    /// Turning in place to face down the branch: `left` steps of `cmd`.
    Turn { left: u32, cmd: f64 },
    /// Going down the target branch (`steps` taken so far).
    Descend { steps: u32 },
    /// Stopped at the dead end.
    Park,
}

/// The oracle controller. Fields are public so that its tuning can be
/// inspected and varied; [`Oracle::new`] derives them from the spec.
#[derive(Debug, Clone, PartialEq)]
pub struct Oracle {
    /// 1-based target branch.
    pub target_branch: u32,
    /// Wheel command before the first opening.
    pub fast: f64,
    /// Wheel command once openings are being counted: each step must be
    /// shorter than the narrowest wall between two openings.
    pub slow: f64,
    /// Wheel command going down the branch.
    pub descend: f64,
    /// Ray 5 below this fraction of its expected wall reading: opening.
    pub open_below: f64,
    /// Ray 5 above this fraction of its expected wall reading: wall again.
    pub wall_above: f64,
    /// Expected wall reading below which ray 5 cannot tell wall from
    /// opening (the state is then kept).
    pub min_contrast: f64,
    /// Front reading (rays 2, 3) at which it stops in the branch.
    pub stop_front: f64,
    /// Corridor width, m.
    pub width: f64,
    /// Body radius, m.
    pub radius: f64,
    /// Sensor range `R`, m.
    pub range: f64,
    /// Metres per step at command 1 (`v_max dt`).
    pub step_len: f64,
    /// Heading change per step for a unit differential command (rad).
    pub turn_per_unit: f64,
    // state
    /// Current phase.
    pub phase: OraclePhase,
    /// Openings counted so far.
    pub openings: u32,
    /// Estimated heading relative to the corridor's axis, rad (CCW).
    pub phi: f64,
    /// Estimated distance from the centre to the left wall, m.
    pub h: f64,
    /// Covariance of `(h, phi)`.
    pub cov: [[f64; 2]; 2],
    /// Standard deviation of the reading noise (for the filter).
    pub sensor_sd: f64,
    /// Standard deviation of the motor noise multipliers (for the filter).
    pub motor_sd: f64,
    in_opening: bool,
    speed: f64,
}

const DEG: f64 = std::f64::consts::PI / 180.0;
/// Ray (position, direction) angles relative to the heading, rad.
const GEOM: [(f64, f64); N_SENSORS] = [
    (67.5 * DEG, 90.0 * DEG),
    (45.0 * DEG, 45.0 * DEG),
    (15.0 * DEG, 0.0),
    (-15.0 * DEG, 0.0),
    (-45.0 * DEG, -45.0 * DEG),
    (-67.5 * DEG, -90.0 * DEG),
    (202.5 * DEG, 180.0 * DEG),
    (157.5 * DEG, 180.0 * DEG),
];

impl Oracle {
    /// Start covariance of `(h, phi)`: a few mm and a few degrees.
    const START_COV: [[f64; 2]; 2] = [[0.005 * 0.005, 0.0], [0.0, 0.1 * 0.1]];

    /// An oracle tuned for `spec`'s robot, sensors and maze.
    pub fn new(spec: &ExperimentSpec) -> Self {
        let u = spec.maze.unit;
        let w = spec.maze.width * u;
        let step_len = spec.robot.v_max * spec.robot.dt;
        // Narrowest wall between two openings, and one opening's width.
        let wall_min = spec.maze.d_prime_min * u;
        let slow = (0.75 * wall_min / step_len).min(1.0);
        let fast = (0.9 * w / step_len).min(0.7);
        Self {
            target_branch: spec.maze.target_branch as u32,
            fast,
            slow,
            descend: slow.max(0.5),
            open_below: 0.3,
            wall_above: 0.7,
            min_contrast: 0.12,
            stop_front: 0.3,
            width: w,
            radius: spec.robot.radius,
            range: spec.sensors.range,
            step_len,
            turn_per_unit: 2.0 * spec.robot.v_max * spec.robot.dt / spec.robot.axle,
            phase: OraclePhase::Avenue,
            openings: 0,
            phi: 0.0,
            h: 0.5 * w,
            cov: Self::START_COV,
            sensor_sd: spec.sensors.noise,
            motor_sd: spec.robot.motor_noise,
            in_opening: false,
            speed: fast,
        }
    }

    /// Predicted distance along ray `k` in a straight corridor of the
    /// oracle's width, for heading `phi` to its axis and distance `h` to its
    /// left wall.
    fn predict(&self, k: usize, h: f64, phi: f64) -> f64 {
        let (p, a) = GEOM[k];
        let lat_origin = self.radius * math::sin(p + phi);
        let lat_dir = math::sin(a + phi);
        if lat_dir > 1e-9 {
            (h - lat_origin) / lat_dir
        } else if lat_dir < -1e-9 {
            (-(self.width - h) - lat_origin) / lat_dir
        } else {
            f64::INFINITY
        }
    }

    /// Kalman update of `(h, phi)` from the readings of `rays` that hit a
    /// wall (one extended-Kalman step per ray, linearised at the current
    /// estimate; reading noise `sensor_sd`).
    fn estimate(&mut self, s: &[f64; N_SENSORS], rays: &[usize]) {
        let var = (self.sensor_sd * self.range).powi(2) + 1e-8;
        for &k in rays {
            if !(s[k] > 0.03 && s[k] < 0.97) {
                continue;
            }
            let d = (1.0 - s[k]) * self.range;
            let f = self.predict(k, self.h, self.phi);
            let eps = 1e-7;
            let jh = (self.predict(k, self.h + eps, self.phi) - f) / eps;
            let jp = (self.predict(k, self.h, self.phi + eps) - f) / eps;
            if !(f.is_finite() && jh.is_finite() && jp.is_finite()) {
                continue;
            }
            let [[p11, p12], [_, p22]] = self.cov;
            // S = J P J^T + var; K = P J^T / S.
            let ph = p11 * jh + p12 * jp;
            let pp = p12 * jh + p22 * jp;
            let sv = jh * ph + jp * pp + var;
            let (k1, k2) = (ph / sv, pp / sv);
            let r = d - f;
            // Gate the diagonal rays only: far from the prediction, they
            // have hit another wall (a branch's side, a corner). The side
            // rays always see the corridor's walls, and must not be gated,
            // or one surprise would blind the filter for good.
            if (k == 1 || k == 4) && r * r > 25.0 * sv {
                continue;
            }
            self.h += k1 * r;
            self.phi += k2 * r;
            self.cov = [
                [p11 - k1 * ph, p12 - k1 * pp],
                [p12 - k1 * pp, p22 - k2 * pp],
            ];
        }
        self.h = self.h.clamp(0.0, self.width);
        self.phi = self.phi.clamp(-0.6, 0.6);
    }

    /// Kalman prediction over one step at command `speed` with
    /// differential command `u`: the heading turns by `-turn_per_unit u`,
    /// the distance to the left wall shrinks by `step sin(phi)`.
    fn propagate(&mut self, speed: f64, u: f64) {
        let step = speed * self.step_len;
        let (sp, cp) = math::sin_cos(self.phi);
        self.h -= step * sp;
        self.phi -= self.turn_per_unit * u;
        // F = [[1, -step cos phi], [0, 1]]; Q from the motor noise.
        let f12 = -step * cp;
        let [[p11, p12], [_, p22]] = self.cov;
        let q_phi = (2.0
            * self.motor_sd
            * std::f64::consts::SQRT_2
            * 0.5
            * self.turn_per_unit
            * (speed.abs() + u.abs()))
        .powi(2)
            + 1e-6;
        let q_h = (self.motor_sd * step).powi(2) + 1e-8;
        let n11 = p11 + 2.0 * f12 * p12 + f12 * f12 * p22 + q_h;
        let n12 = p12 + f12 * p22;
        let n22 = p22 + q_phi;
        self.cov = [[n11, n12], [n12, n22]];
    }

    /// Steering towards the centre line (differential command, positive
    /// turns clockwise), and the heading estimate moved by it.
    fn steer(&mut self, speed: f64) -> f64 {
        let s = (speed * self.step_len).max(1e-6);
        // Aim at the centre line over about 3 steps, correct 60% of the
        // heading error per step.
        let phi_d = ((self.h - 0.5 * self.width) / (3.0 * s)).clamp(-0.25, 0.25);
        let u = (0.6 * (self.phi - phi_d) / self.turn_per_unit).clamp(-0.5, 0.5);
        self.propagate(speed, u);
        u
    }

    /// How far ray 5's hit on the right wall's line is ahead of the centre.
    fn ray5_lead(&self) -> f64 {
        let (p, _) = GEOM[5];
        let phi = self.phi;
        let ox = self.radius * math::cos(p + phi);
        let oy = (self.width - self.h) + self.radius * math::sin(p + phi);
        ox + oy.max(0.0) * math::tan(phi)
    }
}

fn set(wheels: &mut [f32; N_WHEELS], left: f64, right: f64) {
    wheels[0] = left.clamp(-1.0, 1.0) as f32;
    wheels[1] = right.clamp(-1.0, 1.0) as f32;
}

impl Controller for Oracle {
    fn reset(&mut self) {
        self.phase = OraclePhase::Avenue;
        self.openings = 0;
        self.in_opening = false;
        self.phi = 0.0;
        self.h = 0.5 * self.width;
        self.cov = Self::START_COV;
        self.speed = self.fast;
    }

    fn step(&mut self, s: &[f32; N_SENSORS], wheels: &mut [f32; N_WHEELS]) {
        let s: [f64; N_SENSORS] = s.map(f64::from);
        match self.phase {
            OraclePhase::Avenue => {
                if self.in_opening || s[5] < 0.2 {
                    self.estimate(&s, &[0, 1]);
                } else {
                    self.estimate(&s, &[0, 1, 4, 5]);
                }
                // The reading ray 5 would give on wall, from the pose
                // estimate; ambiguous (no change) when that is too low to
                // tell wall from opening.
                let on_wall = (1.0 - self.predict(5, self.h, self.phi) / self.range).max(0.0);
                let right = s[5];
                let known = on_wall >= self.min_contrast;
                if known && !self.in_opening && right < self.open_below * on_wall {
                    self.in_opening = true;
                    self.openings += 1;
                    let last_step = self.speed * self.step_len;
                    self.speed = self.slow;
                    if self.openings == self.target_branch {
                        // The ray's hit crossed the opening's west edge
                        // during the last step: on average half a step ago.
                        let dist = 0.5 * self.width + self.ray5_lead() - 0.5 * last_step;
                        let per = self.slow * self.step_len;
                        let n = (dist / per).round().max(1.0) as u32;
                        self.phase = OraclePhase::Approach {
                            left: n,
                            per_step: dist.max(0.0) / f64::from(n),
                        };
                        return self.step(&s.map(|v| v as f32), wheels);
                    }
                } else if known && self.in_opening && right > self.wall_above * on_wall {
                    self.in_opening = false;
                }
                let speed = self.speed;
                let u = self.steer(speed);
                set(wheels, speed + u, speed - u);
            }
            OraclePhase::Approach { left, per_step } => {
                if left == 0 {
                    // Turn right by a quarter turn plus the heading error.
                    let angle = std::f64::consts::FRAC_PI_2 + self.phi;
                    let cmd = angle / self.turn_per_unit / 2.0;
                    self.phase = OraclePhase::Turn { left: 2, cmd };
                    return self.step(&s.map(|v| v as f32), wheels);
                }
                self.estimate(&s, &[0, 1]);
                let speed = per_step / self.step_len;
                let u = self.steer(speed);
                set(wheels, speed + u, speed - u);
                self.phase = OraclePhase::Approach {
                    left: left - 1,
                    per_step,
                };
            }
            OraclePhase::Turn { left, cmd } => {
                set(wheels, cmd, -cmd);
                self.phase = if left > 1 {
                    OraclePhase::Turn {
                        left: left - 1,
                        cmd,
                    }
                } else {
                    // Now in the branch's frame: facing down it, centred.
                    self.phi = 0.0;
                    self.h = 0.5 * self.width;
                    self.cov = Self::START_COV;
                    OraclePhase::Descend { steps: 0 }
                };
            }
            OraclePhase::Descend { steps } => {
                if s[2].max(s[3]) > self.stop_front {
                    self.phase = OraclePhase::Park;
                    set(wheels, 0.0, 0.0);
                    return;
                }
                if steps >= 1 {
                    self.estimate(&s, &[0, 1, 4, 5]);
                }
                let speed = self.descend;
                let u = self.steer(speed);
                set(wheels, speed + u, speed - u);
                self.phase = OraclePhase::Descend { steps: steps + 1 };
            }
            OraclePhase::Park => set(wheels, 0.0, 0.0),
        }
    }
}
