//! The reactive MLP baseline: 8 -> 4 tanh -> 2 tanh, biases on both layers,
//! 46 weights (SPEC §8).
//!
//! Genome layout (`h` hidden units, `11h + 2` reals; `h = 4` gives 46):
//!
//! | slice                | meaning                                   |
//! |----------------------|-------------------------------------------|
//! | `[0, 8h)`            | `W1`, row-major `h x 8`: `W1[i][k]` at `8i + k` |
//! | `[8h, 9h)`           | `b1`, hidden biases                        |
//! | `[9h, 11h)`          | `W2`, row-major `2 x h`: `W2[o][i]` at `9h + h·o + i` |
//! | `[11h, 11h + 2)`     | `b2`, output biases (left, right)          |
//!
//! Arithmetic (`f32`, no FMA), the order a lane version must keep:
//! `z_i = ((..((0 + W1[i][0]·s0) + W1[i][1]·s1) ..) + W1[i][7]·s7) + b1[i]`,
//! `y_i = tanh(z_i)`; `u_o = ((0 + W2[o][0]·y0) + ..) + b2[o]`,
//! `wheel_o = tanh(u_o)`, with [`super::tanh::tanh`].

use serde::{Deserialize, Serialize};

use super::tanh::tanh;
use super::{dense_f32, Controller, ControllerError, ControllerSpecError, N_SENSORS, N_WHEELS};

/// Largest accepted hidden width.
pub const MAX_HIDDEN: usize = 1024;

/// MLP architecture. Only the hidden width is configurable (default 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpSpec {
    /// Hidden tanh units (paper: 4, giving 46 weights).
    pub hidden: usize,
}

impl Default for MlpSpec {
    fn default() -> Self {
        Self { hidden: 4 }
    }
}

impl MlpSpec {
    /// `11h + 2` (46 for `h = 4`).
    pub fn genome_len(&self) -> usize {
        (N_SENSORS + 1 + N_WHEELS) * self.hidden + N_WHEELS
    }

    /// `hidden` must be in `1..=MAX_HIDDEN`.
    pub fn validate(&self) -> Result<(), ControllerSpecError> {
        if self.hidden == 0 || self.hidden > MAX_HIDDEN {
            return Err(ControllerSpecError::new(
                "hidden",
                format!("must be in 1..={MAX_HIDDEN}, got {}", self.hidden),
            ));
        }
        Ok(())
    }
}

/// A built MLP (stateless between steps).
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    hidden: usize,
    /// `W1` row-major `h x 8`.
    w1: Vec<f32>,
    b1: Vec<f32>,
    /// `W2` row-major `2 x h`.
    w2: Vec<f32>,
    b2: [f32; N_WHEELS],
    /// Hidden activations (scratch).
    y: Vec<f32>,
}

impl Mlp {
    /// Build from a genome laid out as in the module docs.
    pub fn new(spec: &MlpSpec, genome: &[f64]) -> Result<Self, ControllerError> {
        spec.validate()?;
        let expected = spec.genome_len();
        if genome.len() != expected {
            return Err(ControllerError::WrongLength {
                controller: "mlp",
                got: genome.len(),
                expected,
            });
        }
        let g = dense_f32(genome)?;
        let h = spec.hidden;
        let (w1, rest) = g.split_at(N_SENSORS * h);
        let (b1, rest) = rest.split_at(h);
        let (w2, b2) = rest.split_at(N_WHEELS * h);
        Ok(Self {
            hidden: h,
            w1: w1.to_vec(),
            b1: b1.to_vec(),
            w2: w2.to_vec(),
            b2: [b2[0], b2[1]],
            y: vec![0.0; h],
        })
    }

    /// Hidden width `h`.
    pub fn hidden(&self) -> usize {
        self.hidden
    }
}

impl Controller for Mlp {
    fn reset(&mut self) {}

    fn step(&mut self, sensors: &[f32; N_SENSORS], wheels: &mut [f32; N_WHEELS]) {
        for ((y, row), b) in self
            .y
            .iter_mut()
            .zip(self.w1.chunks_exact(N_SENSORS))
            .zip(&self.b1)
        {
            let mut z = 0.0f32;
            for (w, s) in row.iter().zip(sensors) {
                z += w * s;
            }
            *y = tanh(z + b);
        }
        for ((out, row), b) in wheels
            .iter_mut()
            .zip(self.w2.chunks_exact(self.hidden))
            .zip(&self.b2)
        {
            let mut u = 0.0f32;
            for (w, y) in row.iter().zip(&self.y) {
                u += w * y;
            }
            *out = tanh(u + b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mlp_genome_has_46_weights_for_4_hidden() {
        assert_eq!(MlpSpec::default().genome_len(), 46);
        assert_eq!(MlpSpec { hidden: 1 }.genome_len(), 13);
    }

    #[test]
    fn mlp_layout_matches_the_documented_slices() {
        // Only W1[2][5], b1[2], W2[1][2] and b2 are non-zero: the left wheel
        // sees only its bias, the right one the path through hidden unit 2.
        let h = 4;
        let mut g = vec![0.0; 46];
        g[8 * 2 + 5] = 0.7; // W1[2][5]
        g[8 * h + 2] = -0.2; // b1[2]
        g[9 * h + h + 2] = 1.5; // W2[1][2]
        g[11 * h] = 0.3; // b2[0]
        g[11 * h + 1] = -0.1; // b2[1]
        let mut mlp = Mlp::new(&MlpSpec::default(), &g).unwrap();
        let mut s = [0.0f32; 8];
        s[5] = 0.5;
        let mut w = [0.0; 2];
        mlp.step(&s, &mut w);
        let y2 = tanh(0.7f32 * 0.5 + -0.2);
        assert_eq!(w[0], tanh(0.3));
        assert_eq!(w[1], tanh(1.5 * y2 + -0.1));
        // Against f64 tanh, within the documented error propagated.
        let y2d = (0.7f64 * 0.5 - 0.2).tanh();
        assert!((w[1] as f64 - (1.5 * y2d - 0.1).tanh()).abs() < 1e-5);
    }

    #[test]
    fn mlp_rejects_wrong_length_and_non_finite_genes() {
        let spec = MlpSpec::default();
        assert_eq!(
            Mlp::new(&spec, &[0.0; 45]),
            Err(ControllerError::WrongLength {
                controller: "mlp",
                got: 45,
                expected: 46
            })
        );
        let mut g = vec![0.0; 46];
        g[7] = f64::INFINITY;
        assert!(matches!(
            Mlp::new(&spec, &g),
            Err(ControllerError::NonFinite { index: 7, .. })
        ));
        g[7] = 1e300;
        assert!(matches!(
            Mlp::new(&spec, &g),
            Err(ControllerError::OutOfRange { index: 7, .. })
        ));
        let err = MlpSpec { hidden: 0 }.validate().unwrap_err();
        assert_eq!(err.field, "controller.hidden");
        assert_eq!(
            err.to_string(),
            "controller.hidden must be in 1..=1024, got 0"
        );
    }
}
