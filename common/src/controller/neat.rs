//! NEAT networks as controllers: 8 inputs (plus an optional bias node), 2
//! outputs; an output `y ∈ [0, 1]` drives its wheel at `2y - 1` (SPEC §8).
//! The update semantics are those of [`crate::neat_net`]: links along the
//! acyclic order carry this step's values, links closing a cycle the
//! previous step's.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Controller, ControllerError, ControllerSpecError, N_SENSORS, N_WHEELS};
use crate::neat_net::{NeatLimits, NeatLink, NeatNetwork, NeatNetworkDesc, NeatNode, NeatNodeKind};

/// Upper bound on the configurable caps (nodes and links).
pub const MAX_CAP: usize = 10_000_000;

/// NEAT controller options: the size caps of an accepted network.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NeatSpec {
    pub limits: NeatLimits,
}

impl NeatSpec {
    /// `limits.max_nodes` must leave room for the 8 inputs, the bias and the
    /// 2 outputs; both caps at most [`MAX_CAP`].
    pub fn validate(&self) -> Result<(), ControllerSpecError> {
        let min_nodes = N_SENSORS + 1 + N_WHEELS;
        let l = &self.limits;
        if l.max_nodes < min_nodes || l.max_nodes > MAX_CAP {
            return Err(ControllerSpecError::new(
                "limits.max_nodes",
                format!("must be in {min_nodes}..={MAX_CAP}, got {}", l.max_nodes),
            ));
        }
        if l.max_links > MAX_CAP {
            return Err(ControllerSpecError::new(
                "limits.max_links",
                format!("must be at most {MAX_CAP}, got {}", l.max_links),
            ));
        }
        Ok(())
    }
}

/// A NEAT network driving the two wheels.
#[derive(Debug, Clone, PartialEq)]
pub struct NeatController {
    net: NeatNetwork,
    out: [f32; N_WHEELS],
}

impl NeatController {
    /// Validate and compile `desc` (8 inputs, 2 outputs, at most one bias,
    /// within `spec.limits`).
    pub fn new(spec: &NeatSpec, desc: &NeatNetworkDesc) -> Result<Self, ControllerError> {
        spec.validate()?;
        let net = NeatNetwork::from_desc(desc, N_SENSORS, N_WHEELS, &spec.limits)?;
        Ok(Self {
            net,
            out: [0.0; N_WHEELS],
        })
    }

    /// The compiled network.
    pub fn network(&self) -> &NeatNetwork {
        &self.net
    }
}

impl Controller for NeatController {
    fn reset(&mut self) {
        self.net.reset();
    }

    fn step(&mut self, sensors: &[f32; N_SENSORS], wheels: &mut [f32; N_WHEELS]) {
        self.net.step(sensors, &mut self.out);
        for (w, y) in wheels.iter_mut().zip(&self.out) {
            *w = 2.0 * y - 1.0;
        }
    }
}

/// A random network for benchmarks and tests: inputs `0..8`, bias `8`,
/// outputs `9, 10`, `hidden` hidden nodes `11..`, each hidden and output node
/// fed by `fan_in` distinct random sources (any input, bias or hidden node;
/// so recurrent links occur), weights uniform in `[-1, 1)`.
pub fn random_desc(hidden: usize, fan_in: usize, seed: u64) -> NeatNetworkDesc {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut nodes: Vec<NeatNode> = (0..8)
        .map(|id| NeatNode {
            id,
            kind: NeatNodeKind::Input,
        })
        .collect();
    nodes.push(NeatNode {
        id: 8,
        kind: NeatNodeKind::Bias,
    });
    for id in [9, 10] {
        nodes.push(NeatNode {
            id,
            kind: NeatNodeKind::Output,
        });
    }
    for h in 0..hidden as u32 {
        nodes.push(NeatNode {
            id: 11 + h,
            kind: NeatNodeKind::Hidden,
        });
    }
    let sources: Vec<u32> = (0..9).chain(11..11 + hidden as u32).collect();
    let mut links = Vec::new();
    for to in (9..11).chain(11..11 + hidden as u32) {
        let mut chosen: Vec<u32> = Vec::new();
        while chosen.len() < fan_in.min(sources.len()) {
            let from = sources[rng.random_range(0..sources.len())];
            if !chosen.contains(&from) {
                chosen.push(from);
                links.push(NeatLink {
                    from,
                    to,
                    weight: 2.0 * rng.random::<f64>() - 1.0,
                    enabled: true,
                });
            }
        }
    }
    NeatNetworkDesc { nodes, links }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neat_net::steepened_sigmoid as sig;

    fn node(id: u32, kind: NeatNodeKind) -> NeatNode {
        NeatNode { id, kind }
    }
    fn link(from: u32, to: u32, weight: f64) -> NeatLink {
        NeatLink {
            from,
            to,
            weight,
            enabled: true,
        }
    }
    fn base_nodes() -> Vec<NeatNode> {
        let mut nodes: Vec<NeatNode> = (0..8).map(|i| node(i, NeatNodeKind::Input)).collect();
        nodes.push(node(8, NeatNodeKind::Bias));
        nodes.push(node(9, NeatNodeKind::Output));
        nodes.push(node(10, NeatNodeKind::Output));
        nodes
    }

    #[test]
    fn neat_controller_recurrent_link_is_delayed_one_step() {
        // s0 -> h(11) -> left(9); left(9) -> h(11) closes a cycle, so h
        // sees the left output of the previous step. bias -> right(10), and
        // right(10) -> right(10) is a self-loop (previous value).
        let mut nodes = base_nodes();
        nodes.push(node(11, NeatNodeKind::Hidden));
        let desc = NeatNetworkDesc {
            nodes,
            links: vec![
                link(0, 11, 1.0),
                link(11, 9, 2.0),
                link(9, 11, -3.0),
                link(8, 10, 0.5),
                link(10, 10, 1.5),
            ],
        };
        let mut c = NeatController::new(&NeatSpec::default(), &desc).unwrap();
        let mut s = [0.0f32; 8];
        s[0] = 0.6;
        let mut w = [0.0; 2];
        // Step 1: previous values are 0.
        c.step(&s, &mut w);
        let h1 = sig(0.6);
        let l1 = sig(2.0 * h1);
        let r1 = sig(0.5);
        assert_eq!(w, [2.0 * l1 - 1.0, 2.0 * r1 - 1.0]);
        // Step 2: h reads l1 (delayed), right reads r1 (delayed).
        c.step(&s, &mut w);
        let h2 = sig(0.6 + -3.0 * l1);
        let l2 = sig(2.0 * h2);
        let r2 = sig(0.5 + 1.5 * r1);
        assert_eq!(w, [2.0 * l2 - 1.0, 2.0 * r2 - 1.0]);
        assert_ne!(l2, l1, "the recurrent link changed the output");
        // Reset: back to step 1.
        c.reset();
        c.step(&s, &mut w);
        assert_eq!(w, [2.0 * l1 - 1.0, 2.0 * r1 - 1.0]);
    }

    #[test]
    fn neat_controller_maps_outputs_to_wheels_and_checks_shape() {
        // No links: both outputs are sig(0) = 0.5, wheels 0.
        let desc = NeatNetworkDesc {
            nodes: base_nodes(),
            links: vec![],
        };
        let mut c = NeatController::new(&NeatSpec::default(), &desc).unwrap();
        let mut w = [1.0; 2];
        c.step(&[0.3; 8], &mut w);
        assert_eq!(w, [0.0, 0.0]);
        let mut bad = desc.clone();
        bad.nodes.pop();
        assert!(matches!(
            NeatController::new(&NeatSpec::default(), &bad),
            Err(ControllerError::Neat(
                crate::neat_net::NetError::WrongOutputs {
                    got: 1,
                    expected: 2
                }
            ))
        ));
        let spec = NeatSpec {
            limits: NeatLimits {
                max_nodes: 5,
                max_links: 10,
            },
        };
        assert_eq!(
            spec.validate().unwrap_err().to_string(),
            "controller.limits.max_nodes must be in 11..=10000000, got 5"
        );
    }

    #[test]
    fn neat_random_desc_has_the_requested_size() {
        let desc = random_desc(50, 5, 1);
        let c = NeatController::new(&NeatSpec::default(), &desc).unwrap();
        assert_eq!(c.network().hidden_nodes(), 50);
        assert_eq!(c.network().enabled_links(), 52 * 5);
    }
}
