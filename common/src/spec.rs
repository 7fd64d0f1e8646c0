//! The experiment specification (SPEC §0-6): a TOML file, read with serde,
//! then validated in a second step.
//!
//! Every field has a default equal to SPEC's value, so an empty file is the
//! paper's experiment (with SPEC's decided values). Units are given on each
//! field: maze lengths are in maze units `u` (`maze.unit` metres each, SPEC
//! §0), everything else is SI (metres, seconds), except the start heading
//! jitter, in degrees.
//!
//! ```
//! use common::spec::{ExperimentSpec, FitnessKind};
//! let spec = ExperimentSpec::from_toml_str(
//!     "[fitness]\nkind = \"f_d\"\nvickrey = true\n[epoch]\nsteps = 150\n",
//! )
//! .unwrap();
//! assert_eq!(spec.fitness.kind, FitnessKind::FD);
//! assert_eq!(spec.epoch.steps, 150);
//! assert_eq!(spec.epoch.epochs, 16);
//!
//! let err = ExperimentSpec::from_toml_str("[maze]\nwidth = -1.0\n").unwrap_err();
//! assert!(err.to_string().contains("maze.width"));
//! ```

use serde::{Deserialize, Serialize};

use crate::controller::{ControllerSpec, ControllerSpecError};

/// Why an experiment specification was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// The file is not valid TOML, or a field has the wrong type or an
    /// unknown name. The message is toml's, with line and column.
    #[error("cannot read the experiment file: {0}")]
    Toml(#[from] toml::de::Error),
    /// A field's value is outside its allowed range.
    #[error("{field} = {value} is invalid: allowed {allowed}")]
    OutOfRange {
        /// Dotted field name, e.g. `maze.width`.
        field: String,
        /// The allowed range or rule, in words.
        allowed: String,
        /// The value found.
        value: String,
    },
    /// An invalid controller parameter (`controller.*`), from
    /// [`ControllerSpec::validate`].
    #[error(transparent)]
    Controller(#[from] ControllerSpecError),
}

impl SpecError {
    /// An out-of-range error for `field`.
    pub fn out_of_range(
        field: impl Into<String>,
        allowed: impl Into<String>,
        value: impl ToString,
    ) -> Self {
        SpecError::OutOfRange {
            field: field.into(),
            allowed: allowed.into(),
            value: value.to_string(),
        }
    }

    /// The dotted name of the offending field, when there is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            SpecError::OutOfRange { field, .. } => Some(field),
            SpecError::Controller(e) => Some(&e.field),
            SpecError::Toml(_) => None,
        }
    }
}

/// The whole experiment: maze, robot, sensors, epochs, fitness, controller.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExperimentSpec {
    /// The maze (SPEC §1).
    pub maze: MazeSpec,
    /// The robot (SPEC §2).
    pub robot: RobotSpec,
    /// The infrared sensors (SPEC §3).
    pub sensors: SensorSpec,
    /// Steps per epoch and epochs per evaluation (SPEC §4, §6).
    pub epoch: EpochSpec,
    /// The fitness (SPEC §5).
    pub fitness: FitnessSpec,
    /// The controller architecture (SPEC §8).
    pub controller: ControllerSpec,
}

/// Which maze the epochs are drawn in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MazeKind {
    /// `d` and `d'` drawn per epoch, east end open (SPEC §1).
    #[default]
    Stochastic,
    /// The paper's section III-B maze: `d = fixed_d`, `d' = fixed_d_prime`,
    /// east end closed by a wall.
    Fixed,
}

/// Maze geometry (SPEC §1). Lengths in maze units `u`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MazeSpec {
    /// Stochastic or fixed maze.
    pub kind: MazeKind,
    /// Metres per maze unit `u` (default 0.1 m).
    pub unit: f64,
    /// Corridor width `w` of the avenue and the branches, u (default 1).
    pub width: f64,
    /// Branch length `L`, from the avenue's south edge to the dead end, u
    /// (default 2.5).
    pub branch_length: f64,
    /// Number of branches `n_b` (default 5).
    pub branches: usize,
    /// The target branch, 1-based (default 3, the paper's).
    pub target_branch: usize,
    /// Avenue length past the last branch's east edge, u (default 2).
    pub tail: f64,
    /// Lower bound of `d ~ U[d_min, d_max]`, u (default 5, the paper's).
    pub d_min: f64,
    /// Upper bound of `d`, u (default 16, the paper's).
    pub d_max: f64,
    /// Lower bound of `d' ~ U[d_prime_min, d_prime_max]`, u (default 1/3).
    pub d_prime_min: f64,
    /// Upper bound of `d'`, u (default 5/3).
    pub d_prime_max: f64,
    /// `d` of the fixed maze, u (default 10).
    pub fixed_d: f64,
    /// `d'` of the fixed maze, u (default 1).
    pub fixed_d_prime: f64,
}

impl Default for MazeSpec {
    fn default() -> Self {
        Self {
            kind: MazeKind::Stochastic,
            unit: 0.1,
            width: 1.0,
            branch_length: 2.5,
            branches: 5,
            target_branch: 3,
            tail: 2.0,
            d_min: 5.0,
            d_max: 16.0,
            d_prime_min: 1.0 / 3.0,
            d_prime_max: 5.0 / 3.0,
            fixed_d: 10.0,
            fixed_d_prime: 1.0,
        }
    }
}

/// The Khepera robot (SPEC §2). SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotSpec {
    /// Body radius, m (default 0.0275, SIMBAD's `KheperaRobot`).
    pub radius: f64,
    /// Distance between the wheels, m (default 0.053, Khepera II).
    pub axle: f64,
    /// Time step, s (default 0.05: SIMBAD's 20 Hz).
    pub dt: f64,
    /// Wheel speed at command 1, m/s (default 1).
    pub v_max: f64,
    /// Standard deviation of each wheel's speed multiplier `1 + N(0, σ²)`
    /// (default 0.05).
    pub motor_noise: f64,
    /// Start position noise: U[-j, j] on each axis, u (default 0.05).
    pub start_jitter: f64,
    /// Start heading noise: U[-h, h], degrees (default 5).
    pub start_heading_jitter_deg: f64,
}

impl Default for RobotSpec {
    fn default() -> Self {
        Self {
            radius: 0.0275,
            axle: 0.053,
            dt: 0.05,
            v_max: 1.0,
            motor_noise: 0.05,
            start_jitter: 0.05,
            start_heading_jitter_deg: 5.0,
        }
    }
}

/// The infrared sensors (SPEC §3). The 8 ray angles are SIMBAD's and fixed
/// (see [`crate::sensors::RAYS`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSpec {
    /// Ray range `R` from the body surface, m (default 0.05).
    pub range: f64,
    /// Standard deviation of the additive reading noise `N(0, σ²)`
    /// (default 0.02; readings are in [0, 1]).
    pub noise: f64,
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            range: 0.05,
            noise: 0.02,
        }
    }
}

/// Epoch length and count (SPEC §4, §6).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpochSpec {
    /// Steps per epoch `T` (default 200, the paper's).
    pub steps: u32,
    /// Epochs per fitness evaluation `K` (default 16, the paper's).
    pub epochs: u32,
}

impl Default for EpochSpec {
    fn default() -> Self {
        Self {
            steps: 200,
            epochs: 16,
        }
    }
}

/// Which fitness (SPEC §5); all are minimised, distances in u².
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum FitnessKind {
    /// `F_mse = (1/T) Σ_t |x(t) - x*|²`.
    #[serde(rename = "f_mse")]
    FMse,
    /// `F_d = (min_t |x(t) - z*|² + 1) × min_t |x(t) - x*|²`.
    #[serde(rename = "f_d")]
    FD,
    /// `F_i = min_t |x(t) - x*|²` (the default, decided here: the paper's
    /// best configuration, with Vickrey, uses it).
    #[default]
    #[serde(rename = "f_i")]
    FI,
}

/// The fitness and the Vickrey option (SPEC §5).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitnessSpec {
    /// `f_mse`, `f_d` or `f_i` (default `f_i`).
    pub kind: FitnessKind,
    /// Tell the optimiser `max(F*_g, F)` (default false). Applied by the
    /// master; the simulator always computes the raw fitness.
    pub vickrey: bool,
}

/// Caps that keep a hostile file from asking for absurd work or memory.
const MAX_STEPS: u32 = 1_000_000;
const MAX_EPOCHS: u32 = 100_000;
const MAX_BRANCHES: usize = 1_000;
const MAX_LENGTH_U: f64 = 1e6;

fn check_pos(field: &str, v: f64) -> Result<(), SpecError> {
    if v.is_finite() && v > 0.0 && v <= MAX_LENGTH_U {
        Ok(())
    } else {
        Err(SpecError::out_of_range(
            field,
            format!("a finite number in (0, {MAX_LENGTH_U:e}]"),
            v,
        ))
    }
}

fn check_nonneg(field: &str, v: f64) -> Result<(), SpecError> {
    if v.is_finite() && (0.0..=MAX_LENGTH_U).contains(&v) {
        Ok(())
    } else {
        Err(SpecError::out_of_range(
            field,
            format!("a finite number in [0, {MAX_LENGTH_U:e}]"),
            v,
        ))
    }
}

impl ExperimentSpec {
    /// Parse a TOML experiment file and validate it.
    pub fn from_toml_str(text: &str) -> Result<Self, SpecError> {
        let spec: ExperimentSpec = toml::from_str(text)?;
        spec.validate()?;
        Ok(spec)
    }

    /// Check every field's range and the rules that tie fields together
    /// (the robot fits in the corridor, the target branch exists, ...).
    pub fn validate(&self) -> Result<(), SpecError> {
        self.maze.validate()?;
        self.robot.validate(&self.maze)?;
        self.sensors.validate()?;
        self.epoch.validate()?;
        self.controller.validate()?;
        Ok(())
    }
}

impl MazeSpec {
    /// Range checks of the maze section (field names `maze.*`).
    pub fn validate(&self) -> Result<(), SpecError> {
        check_pos("maze.unit", self.unit)?;
        check_pos("maze.width", self.width)?;
        check_pos("maze.branch_length", self.branch_length)?;
        check_nonneg("maze.tail", self.tail)?;
        if !(1..=MAX_BRANCHES).contains(&self.branches) {
            return Err(SpecError::out_of_range(
                "maze.branches",
                format!("an integer in [1, {MAX_BRANCHES}]"),
                self.branches,
            ));
        }
        if !(1..=self.branches).contains(&self.target_branch) {
            return Err(SpecError::out_of_range(
                "maze.target_branch",
                format!("an integer in [1, maze.branches = {}]", self.branches),
                self.target_branch,
            ));
        }
        check_pos("maze.d_min", self.d_min)?;
        check_pos("maze.d_max", self.d_max)?;
        if self.d_max < self.d_min {
            return Err(SpecError::out_of_range(
                "maze.d_max",
                format!("at least maze.d_min = {}", self.d_min),
                self.d_max,
            ));
        }
        check_pos("maze.d_prime_min", self.d_prime_min)?;
        check_pos("maze.d_prime_max", self.d_prime_max)?;
        if self.d_prime_max < self.d_prime_min {
            return Err(SpecError::out_of_range(
                "maze.d_prime_max",
                format!("at least maze.d_prime_min = {}", self.d_prime_min),
                self.d_prime_max,
            ));
        }
        check_pos("maze.fixed_d", self.fixed_d)?;
        check_pos("maze.fixed_d_prime", self.fixed_d_prime)?;
        Ok(())
    }
}

impl RobotSpec {
    /// Range checks of the robot section (`robot.*`); the robot, with its
    /// start jitter, must fit in the maze's corridor.
    pub fn validate(&self, maze: &MazeSpec) -> Result<(), SpecError> {
        check_pos("robot.radius", self.radius)?;
        check_pos("robot.axle", self.axle)?;
        check_pos("robot.dt", self.dt)?;
        check_pos("robot.v_max", self.v_max)?;
        check_nonneg("robot.motor_noise", self.motor_noise)?;
        check_nonneg("robot.start_jitter", self.start_jitter)?;
        let h = self.start_heading_jitter_deg;
        if !(h.is_finite() && (0.0..=180.0).contains(&h)) {
            return Err(SpecError::out_of_range(
                "robot.start_heading_jitter_deg",
                "a number of degrees in [0, 180]",
                h,
            ));
        }
        let half_width_m = 0.5 * maze.width * maze.unit;
        let jitter_m = self.start_jitter * maze.unit;
        if self.radius + jitter_m >= half_width_m {
            return Err(SpecError::out_of_range(
                "robot.radius",
                format!(
                    "below half the corridor width minus the start jitter \
                     ({half_width_m} m - {jitter_m} m), so the robot starts clear of the walls"
                ),
                self.radius,
            ));
        }
        Ok(())
    }
}

impl SensorSpec {
    /// Range checks of the sensors section (`sensors.*`).
    pub fn validate(&self) -> Result<(), SpecError> {
        check_pos("sensors.range", self.range)?;
        check_nonneg("sensors.noise", self.noise)?;
        Ok(())
    }
}

impl EpochSpec {
    /// Range checks of the epoch section (`epoch.*`).
    pub fn validate(&self) -> Result<(), SpecError> {
        if !(1..=MAX_STEPS).contains(&self.steps) {
            return Err(SpecError::out_of_range(
                "epoch.steps",
                format!("an integer in [1, {MAX_STEPS}]"),
                self.steps,
            ));
        }
        if !(1..=MAX_EPOCHS).contains(&self.epochs) {
            return Err(SpecError::out_of_range(
                "epoch.epochs",
                format!("an integer in [1, {MAX_EPOCHS}]"),
                self.epochs,
            ));
        }
        Ok(())
    }
}
