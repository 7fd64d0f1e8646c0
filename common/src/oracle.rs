//! A hand-written controller with explicit memory, to show that the task is
//! solvable with the robot's sensors (issue 2, item 10).
//!
//! It drives east along the avenue, keeping its left (north) reading at the
//! value it has on the corridor's centre line, and counts branch openings
//! with its right-side ray (ray 5, pointing south): a reading that drops to
//! about 0 is an opening, a reading back near the centre value is wall.
//! When the target branch's opening begins, it drives on to the branch's
//! centre by dead reckoning, turns in place to face south, goes down the
//! branch keeping centred between its walls, and stops when its front rays
//! see the dead end. Its memory is the opening counter and the phase.
//!
//! It is designed for SPEC's default geometry (a corridor narrow enough
//! that the side rays see both walls from the centre line); it reads only
//! the 8 sensors, like any evolved controller, and knows the robot's and the
//! maze's nominal dimensions, as its designer did.

use crate::controller::{Controller, N_SENSORS, N_WHEELS};
use crate::spec::ExperimentSpec;

/// What the oracle is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OraclePhase {
    /// Driving east, counting openings.
    Avenue,
    /// Past the start of the target opening: `left` steps to the branch's
    /// centre.
    Approach { left: u32 },
    /// Turning in place to face south: `left` steps.
    Turn { left: u32 },
    /// Going down the target branch.
    Descend,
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
    /// Side reading on the corridor's centre line (`1 - dist/R`).
    pub centre_reading: f64,
    /// Ray 5 below this: opening.
    pub open_below: f64,
    /// Ray 5 above this: wall again.
    pub wall_above: f64,
    /// Front reading (rays 2, 3) at which it stops in the branch.
    pub stop_front: f64,
    /// Metres per step at command 1 (`v_max dt`).
    pub step_len: f64,
    /// Sensor range `R`, m.
    pub range: f64,
    /// Heading change per step for a unit differential command (rad).
    pub turn_per_unit: f64,
    /// Distance from the branch's west edge to its centre, minus the ray
    /// 5 origin's lead over the centre, m.
    pub approach_dist: f64,
    // state
    /// Current phase.
    pub phase: OraclePhase,
    /// Openings counted so far.
    pub openings: u32,
    in_opening: bool,
    prev_err: Option<f64>,
    speed: f64,
}

impl Oracle {
    /// An oracle tuned for `spec`'s robot, sensors and maze.
    pub fn new(spec: &ExperimentSpec) -> Self {
        let u = spec.maze.unit;
        let w = spec.maze.width * u;
        let r = spec.robot.radius;
        let range = spec.sensors.range;
        let step_len = spec.robot.v_max * spec.robot.dt;
        let side_dist = 0.5 * w - r * 67.5f64.to_radians().sin();
        let centre_reading = (1.0 - side_dist / range).max(0.0);
        // Narrowest wall between two openings, and one opening's width.
        let wall_min = spec.maze.d_prime_min * u;
        let slow = (0.75 * wall_min / step_len).min(1.0);
        let fast = (0.9 * w / step_len).min(0.9);
        let lead = r * 67.5f64.to_radians().cos();
        Self {
            target_branch: spec.maze.target_branch as u32,
            fast,
            slow,
            descend: slow.max(0.5),
            centre_reading,
            open_below: 0.1,
            wall_above: 0.2_f64.min(0.5 * centre_reading),
            stop_front: 0.3,
            step_len,
            range,
            turn_per_unit: 2.0 * spec.robot.v_max * spec.robot.dt / spec.robot.axle,
            approach_dist: 0.5 * w + lead,
            phase: OraclePhase::Avenue,
            openings: 0,
            in_opening: false,
            prev_err: None,
            speed: fast,
        }
    }

    /// Steering (differential command, positive turns clockwise) from a
    /// side error with a PD law whose gains put the closed loop's poles
    /// near 0.6 at the current speed.
    fn steer(&mut self, err: f64, speed: f64) -> f64 {
        let s = (speed * self.step_len).max(1e-6);
        // d(reading)/d(offset) for a side ray is 1/R; the loop gain per unit
        // command is turn_per_unit.
        let k = self.turn_per_unit / self.range;
        let kd = 0.8 / (k * s);
        let kp = 0.16 / (k * s);
        let d = self.prev_err.map_or(0.0, |p| err - p);
        self.prev_err = Some(err);
        (kp * err + kd * d).clamp(-0.5, 0.5)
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
        self.prev_err = None;
        self.speed = self.fast;
    }

    fn step(&mut self, s: &[f32; N_SENSORS], wheels: &mut [f32; N_WHEELS]) {
        let s: [f64; N_SENSORS] = s.map(f64::from);
        match self.phase {
            OraclePhase::Avenue => {
                let right = s[5];
                if !self.in_opening && right < self.open_below {
                    self.in_opening = true;
                    self.openings += 1;
                    self.speed = self.slow;
                    if self.openings == self.target_branch {
                        // The ray crossed the opening's west edge during the
                        // last step: on average half a step ago.
                        let dist = self.approach_dist - 0.5 * self.slow_prev_len();
                        let per = self.slow * self.step_len;
                        let n = (dist / per).round().max(1.0) as u32;
                        self.phase = OraclePhase::Approach { left: n };
                        return self.step_approach(dist / n as f64, wheels);
                    }
                } else if self.in_opening && right > self.wall_above {
                    self.in_opening = false;
                }
                let speed = self.speed;
                let u = self.steer(s[0] - self.centre_reading, speed);
                set(wheels, speed + u, speed - u);
            }
            OraclePhase::Approach { .. } => {
                let per = self.approach_dist_per_step();
                self.step_approach(per, wheels);
            }
            OraclePhase::Turn { left } => {
                let cmd = std::f64::consts::FRAC_PI_2 / self.turn_per_unit / 2.0;
                set(wheels, cmd, -cmd);
                self.phase = if left > 1 {
                    OraclePhase::Turn { left: left - 1 }
                } else {
                    self.prev_err = None;
                    OraclePhase::Descend
                };
            }
            OraclePhase::Descend => {
                if s[2].max(s[3]) > self.stop_front {
                    self.phase = OraclePhase::Park;
                    set(wheels, 0.0, 0.0);
                    return;
                }
                let speed = self.descend;
                // Facing south: ray 0 sees the east wall, ray 5 the west one.
                let u = if s[0] > 0.1 && s[5] > 0.1 {
                    self.steer(0.5 * (s[0] - s[5]), speed)
                } else {
                    0.0
                };
                set(wheels, speed + u, speed - u);
            }
            OraclePhase::Park => set(wheels, 0.0, 0.0),
        }
    }
}

impl Oracle {
    fn slow_prev_len(&self) -> f64 {
        // The step before detection was taken at the speed in force then:
        // fast for the first opening, slow afterwards.
        let cmd = if self.target_branch == 1 {
            self.fast
        } else {
            self.slow
        };
        cmd * self.step_len
    }

    fn approach_dist_per_step(&self) -> f64 {
        let dist = self.approach_dist - 0.5 * self.slow_prev_len();
        let per = self.slow * self.step_len;
        let n = (dist / per).round().max(1.0);
        dist / n
    }

    fn step_approach(&mut self, per_step: f64, wheels: &mut [f32; N_WHEELS]) {
        let cmd = per_step / self.step_len;
        set(wheels, cmd, cmd);
        if let OraclePhase::Approach { left } = self.phase {
            self.phase = if left > 1 {
                OraclePhase::Approach { left: left - 1 }
            } else {
                OraclePhase::Turn { left: 2 }
            };
        }
    }
}
