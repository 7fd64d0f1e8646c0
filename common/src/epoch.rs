//! Epochs (SPEC §4, §6): what a generation's `K` epochs are ([`EpochDesc`]:
//! a maze and its noise seed), how they are drawn ([`epochs`]), and the
//! runner that plays one controller through one epoch ([`run_epoch`]).
//!
//! Per step `t = 1..=T`: read the sensors (with step `t`'s noise), run the
//! controller, move (with step `t`'s motor noise and the swept collision
//! test). `x(t)` is the position after the move; the outcome's distances are
//! taken over `x(1)..x(T)`, in u².

use serde::{Deserialize, Serialize};

use crate::controller::{Controller, N_SENSORS, N_WHEELS};
use crate::maze::Maze;
use crate::noise::EpochNoise;
use crate::robot::{command, start_pose, step, Pose, StepOutcome};
use crate::seeds::{rng, uniform};
use crate::sensors::read;
use crate::spec::{ExperimentSpec, MazeKind};

/// One epoch: the maze `(d, d')` in u and the seed of its noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochDesc {
    /// Avenue west wall to the first branch's west edge, u.
    pub d: f64,
    /// Wall between two consecutive branch openings, u.
    pub d_prime: f64,
    /// Seed of the epoch's noise table (see [`crate::noise`]).
    pub seed: u64,
}

/// Why an epoch description was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EpochError {
    #[error("epoch {index}: {field} = {value} is invalid: allowed a finite number in (0, 1e6]")]
    Invalid {
        index: usize,
        field: &'static str,
        value: f64,
    },
    /// A prepared epoch whose noise table was built for another `T`.
    #[error(
        "epoch {index}: its noise table has {got} steps, the spec's epoch.steps is {expected}"
    )]
    StepsMismatch {
        index: usize,
        got: usize,
        expected: usize,
    },
}

impl EpochDesc {
    /// Check that the maze lengths are finite and positive (`index` names the
    /// epoch in the error).
    pub fn validate(&self, index: usize) -> Result<(), EpochError> {
        for (field, value) in [("d", self.d), ("d_prime", self.d_prime)] {
            if !(value.is_finite() && value > 0.0 && value <= 1e6) {
                return Err(EpochError::Invalid {
                    index,
                    field,
                    value,
                });
            }
        }
        Ok(())
    }
}

/// The `count` epochs of stream `(run_seed, tag, generation)`: epoch `k`
/// comes from [`crate::seeds::rng`]`(run_seed, tag, generation, k)`, which
/// draws, in order, `d ~ U[d_min, d_max]`, `d' ~ U[d_prime_min,
/// d_prime_max]` (by [`crate::seeds::uniform`]) and the noise seed (one
/// `u64`). For a fixed-maze spec, `d` and `d'` are replaced by the fixed
/// maze's (the draws still happen, so the noise seeds are the same as the
/// stochastic maze's).
pub fn epochs(
    spec: &ExperimentSpec,
    run_seed: u64,
    tag: &str,
    generation: u64,
    count: usize,
) -> Vec<EpochDesc> {
    use rand::RngCore;
    let m = &spec.maze;
    (0..count)
        .map(|k| {
            let mut r = rng(run_seed, tag, generation, k as u64);
            let d = uniform(&mut r, m.d_min, m.d_max);
            let d_prime = uniform(&mut r, m.d_prime_min, m.d_prime_max);
            let seed = r.next_u64();
            match m.kind {
                MazeKind::Stochastic => EpochDesc { d, d_prime, seed },
                MazeKind::Fixed => EpochDesc {
                    d: m.fixed_d,
                    d_prime: m.fixed_d_prime,
                    seed,
                },
            }
        })
        .collect()
}

/// An epoch ready to run: its maze and its noise table, built once and
/// shared by every genome of a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedEpoch {
    /// The description it was built from.
    pub desc: EpochDesc,
    /// The maze (east end closed for a fixed-maze spec).
    pub maze: Maze,
    /// The noise of all `T` steps.
    pub noise: EpochNoise,
}

impl PreparedEpoch {
    /// Build the maze and the noise table of `desc`. `spec` must be valid;
    /// `desc` is validated (`index` names it in the error).
    pub fn new(spec: &ExperimentSpec, desc: &EpochDesc, index: usize) -> Result<Self, EpochError> {
        desc.validate(index)?;
        Ok(Self {
            desc: *desc,
            maze: Self::maze(spec, desc),
            noise: EpochNoise::new(spec, desc.seed),
        })
    }

    /// Make this epoch [`Self::new`]`(spec, desc, index)` in place, in the
    /// memory of the epoch it replaces (its maze's vectors and grid, its
    /// noise table): the epochs of one generation become the next one's
    /// without allocating. On an invalid `desc` it is left unchanged.
    pub fn rebuild(
        &mut self,
        spec: &ExperimentSpec,
        desc: &EpochDesc,
        index: usize,
    ) -> Result<(), EpochError> {
        desc.validate(index)?;
        self.desc = *desc;
        let east_closed = Maze::closed_east(&spec.maze);
        self.maze
            .rebuild(&spec.maze, desc.d, desc.d_prime, east_closed);
        self.maze.build_grid(Self::grid_margin(spec));
        self.noise.redraw(spec, desc.seed);
        Ok(())
    }

    /// The maze of `desc` (valid) with its wall grid, as [`Self::new`]
    /// builds it.
    pub fn maze(spec: &ExperimentSpec, desc: &EpochDesc) -> Maze {
        let mut maze = Maze::new(&spec.maze, desc.d, desc.d_prime);
        maze.build_grid(Self::grid_margin(spec));
        maze
    }

    /// The wall grid's margin: the sensors' reach and a step at twice
    /// `v_max`.
    fn grid_margin(spec: &ExperimentSpec) -> f64 {
        let r = &spec.robot;
        r.radius + spec.sensors.range.max(2.0 * r.v_max * r.dt)
    }

    /// Check that this epoch was prepared for `spec`'s number of steps.
    pub fn check_steps(&self, spec: &ExperimentSpec, index: usize) -> Result<(), EpochError> {
        let expected = spec.epoch.steps as usize;
        let got = self.noise.motor.len().min(self.noise.sensor.len());
        if got == expected && self.noise.motor.len() == self.noise.sensor.len() {
            Ok(())
        } else {
            Err(EpochError::StepsMismatch {
                index,
                got,
                expected,
            })
        }
    }

    /// Prepare a slice of epochs.
    pub fn all(spec: &ExperimentSpec, descs: &[EpochDesc]) -> Result<Vec<Self>, EpochError> {
        Self::all_in(spec, descs, Vec::new())
    }

    /// [`Self::all`], rebuilding the epochs of `spare` in place
    /// ([`Self::rebuild`]) as far as they go: equal to it, in the memory of
    /// a set no longer used.
    pub fn all_in(
        spec: &ExperimentSpec,
        descs: &[EpochDesc],
        mut spare: Vec<Self>,
    ) -> Result<Vec<Self>, EpochError> {
        spare.truncate(descs.len());
        for (i, (p, d)) in spare.iter_mut().zip(descs).enumerate() {
            p.rebuild(spec, d, i)?;
        }
        let reused = spare.len();
        spare.reserve(descs.len() - reused);
        for (i, d) in descs.iter().enumerate().skip(reused) {
            spare.push(Self::new(spec, d, i)?);
        }
        Ok(spare)
    }
}

/// What one epoch gives (SPEC §4). Distances in u².
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochOutcome {
    /// `min_t |x(t) - x*|²`, u².
    pub min_d2_target: f64,
    /// `min_t |x(t) - z*|²`, u².
    pub min_d2_entry: f64,
    /// `(1/T) Σ_t |x(t) - x*|²`, u².
    pub mean_d2_target: f64,
    /// The first step at which the centre was in the target region.
    pub reached_at: Option<u32>,
    /// Whether the centre is in the target region at `t = T`.
    pub stayed: bool,
    /// Reached without first entering any other branch.
    pub direct: bool,
    /// The step at which the robot was frozen: its swept disc touched a wall,
    /// or (open east end) its centre would have left the maze.
    pub collided_at: Option<u32>,
}

/// A recorded epoch, for drawing: `poses[t]` is the pose after step `t`
/// (`poses[0]` the start, `T + 1` entries, frozen poses repeated);
/// `sensors[t - 1]` and `wheels[t - 1]` are what the controller read and
/// commanded at step `t`, for the steps actually simulated (none after a
/// freeze).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Trajectory {
    /// Poses `x(0)..x(T)`.
    pub poses: Vec<Pose>,
    /// Sensor readings per simulated step.
    pub sensors: Vec<[f32; N_SENSORS]>,
    /// Wheel commands per simulated step.
    pub wheels: Vec<[f32; N_WHEELS]>,
}

/// Play `controller` (reset first) through `epoch`; record into
/// `trajectory` when given (it is cleared first). Deterministic: the result
/// depends only on the spec, the epoch and the controller's behaviour.
///
/// `epoch` must have been prepared with the same spec (its noise table has
/// `spec.epoch.steps` steps; [`crate::eval::evaluate_prepared`] checks it);
/// a shorter table panics.
pub fn run_epoch(
    spec: &ExperimentSpec,
    epoch: &PreparedEpoch,
    controller: &mut dyn Controller,
    mut trajectory: Option<&mut Trajectory>,
) -> EpochOutcome {
    let maze = &epoch.maze;
    let noise = &epoch.noise;
    let robot = &spec.robot;
    let (radius, range) = (robot.radius, spec.sensors.range);
    let steps = spec.epoch.steps;

    controller.reset();
    let mut pose = start_pose(maze, noise.start);
    if let Some(tr) = trajectory.as_deref_mut() {
        tr.poses.clear();
        tr.sensors.clear();
        tr.wheels.clear();
        tr.poses.push(pose);
    }

    let mut min_t = f64::INFINITY;
    let mut min_z = f64::INFINITY;
    let mut sum_t = 0.0;
    let mut reached_at = None;
    let mut entered_other = false;
    let mut collided_at = None;
    let mut sensors = [0f32; N_SENSORS];
    let mut wheels = [0f32; N_WHEELS];

    for t in 1..=steps {
        let i = (t - 1) as usize;
        if collided_at.is_none() {
            read(maze, &pose, radius, range, &noise.sensor[i], &mut sensors);
            controller.step(&sensors, &mut wheels);
            let cmd = [command(wheels[0]), command(wheels[1])];
            match step(maze, robot, pose, cmd, noise.motor[i]) {
                StepOutcome::Moved(p) => pose = p,
                StepOutcome::Collided | StepOutcome::LeftMaze => collided_at = Some(t),
            }
            if let Some(tr) = trajectory.as_deref_mut() {
                tr.sensors.push(sensors);
                tr.wheels.push(wheels);
            }
        }
        // A frozen robot: nothing to simulate, the bookkeeping below repeats
        // at the frozen position, exactly as if it had been simulated.
        let p = pose.pos();
        let d2t = maze.d2_u(p, maze.target);
        let d2z = maze.d2_u(p, maze.entry);
        min_t = min_t.min(d2t);
        min_z = min_z.min(d2z);
        sum_t += d2t;
        if reached_at.is_none() {
            if maze.in_target_region(p) {
                reached_at = Some(t);
            } else if maze
                .entered_branch(p)
                .is_some_and(|b| b != maze.target_index)
            {
                entered_other = true;
            }
        }
        if let Some(tr) = trajectory.as_deref_mut() {
            tr.poses.push(pose);
        }
    }

    EpochOutcome {
        min_d2_target: min_t,
        min_d2_entry: min_z,
        mean_d2_target: sum_t / f64::from(steps),
        reached_at,
        stayed: maze.in_target_region(pose.pos()),
        direct: reached_at.is_some() && !entered_other,
        collided_at,
    }
}
