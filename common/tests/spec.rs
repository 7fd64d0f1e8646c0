//! The experiment file: defaults equal SPEC's values; bad values and broken
//! files give errors that name the field.

use common::controller::ControllerSpec;
use common::spec::{ExperimentSpec, FitnessKind, MazeKind, SpecError};

#[test]
fn empty_file_gives_spec_defaults() {
    let s = ExperimentSpec::from_toml_str("").unwrap();
    assert_eq!(s, ExperimentSpec::default());
    // SPEC §0-1
    assert_eq!(s.maze.kind, MazeKind::Stochastic);
    assert_eq!(s.maze.unit, 0.1);
    assert_eq!(s.maze.width, 1.0);
    assert_eq!(s.maze.branch_length, 2.5);
    assert_eq!(s.maze.branches, 5);
    assert_eq!(s.maze.target_branch, 3);
    assert_eq!(s.maze.tail, 2.0);
    assert_eq!((s.maze.d_min, s.maze.d_max), (5.0, 16.0));
    assert_eq!(
        (s.maze.d_prime_min, s.maze.d_prime_max),
        (1.0 / 3.0, 5.0 / 3.0)
    );
    assert_eq!((s.maze.fixed_d, s.maze.fixed_d_prime), (10.0, 1.0));
    // SPEC §2
    assert_eq!(s.robot.radius, 0.0275);
    assert_eq!(s.robot.axle, 0.053);
    assert_eq!(s.robot.dt, 0.05);
    assert_eq!(s.robot.v_max, 1.0);
    assert_eq!(s.robot.motor_noise, 0.05);
    assert_eq!(s.robot.start_jitter, 0.05);
    assert_eq!(s.robot.start_heading_jitter_deg, 5.0);
    // SPEC §3
    assert_eq!(s.sensors.range, 0.05);
    assert_eq!(s.sensors.noise, 0.02);
    // SPEC §4, §6
    assert_eq!(s.epoch.steps, 200);
    assert_eq!(s.epoch.epochs, 16);
    // SPEC §5 (default fitness decided: F_i, no Vickrey)
    assert_eq!(s.fitness.kind, FitnessKind::FI);
    assert!(!s.fitness.vickrey);
    // SPEC §8: ESN N = 100 by default
    assert!(matches!(s.controller, ControllerSpec::Esn(ref e) if e.n == 100));
}

#[test]
fn a_full_file_parses() {
    let text = r#"
[maze]
kind = "fixed"
width = 1.2
[robot]
motor_noise = 0.0
[sensors]
noise = 0.01
[epoch]
steps = 150
epochs = 8
[fitness]
kind = "f_mse"
vickrey = true
[controller]
kind = "mlp"
"#;
    let s = ExperimentSpec::from_toml_str(text).unwrap();
    assert_eq!(s.maze.kind, MazeKind::Fixed);
    assert_eq!(s.maze.width, 1.2);
    assert_eq!(s.robot.motor_noise, 0.0);
    assert_eq!(s.sensors.noise, 0.01);
    assert_eq!((s.epoch.steps, s.epoch.epochs), (150, 8));
    assert_eq!(s.fitness.kind, FitnessKind::FMse);
    assert!(s.fitness.vickrey);
    assert!(matches!(s.controller, ControllerSpec::Mlp(_)));
    // Round trip through TOML.
    let back = toml::to_string(&s).unwrap();
    assert_eq!(ExperimentSpec::from_toml_str(&back).unwrap(), s);
    for (name, kind) in [("f_d", FitnessKind::FD), ("f_i", FitnessKind::FI)] {
        let s = ExperimentSpec::from_toml_str(&format!("[fitness]\nkind = \"{name}\"\n")).unwrap();
        assert_eq!(s.fitness.kind, kind);
    }
}

fn field_of(text: &str) -> String {
    match ExperimentSpec::from_toml_str(text) {
        Err(e) => {
            let f = e
                .field()
                .expect("a range error names its field")
                .to_string();
            assert!(e.to_string().contains(&f), "message {e} lacks {f}");
            f
        }
        Ok(_) => panic!("accepted: {text}"),
    }
}

#[test]
fn bad_values_name_their_field() {
    let cases = [
        ("[maze]\nwidth = 0.0", "maze.width"),
        ("[maze]\nwidth = -1.0", "maze.width"),
        ("[maze]\nwidth = nan", "maze.width"),
        ("[maze]\nunit = inf", "maze.unit"),
        ("[maze]\nbranch_length = 0.0", "maze.branch_length"),
        ("[maze]\ntail = -0.5", "maze.tail"),
        ("[maze]\nbranches = 0", "maze.branches"),
        ("[maze]\nbranches = 2", "maze.target_branch"),
        ("[maze]\ntarget_branch = 0", "maze.target_branch"),
        ("[maze]\nd_min = 0.0", "maze.d_min"),
        ("[maze]\nd_min = 10.0\nd_max = 5.0", "maze.d_max"),
        ("[maze]\nd_prime_min = -1.0", "maze.d_prime_min"),
        ("[maze]\nd_prime_max = 0.1", "maze.d_prime_max"),
        ("[maze]\nfixed_d = 0.0", "maze.fixed_d"),
        ("[robot]\nradius = 0.0", "robot.radius"),
        ("[robot]\nradius = 0.06", "robot.radius"),
        ("[robot]\naxle = -0.05", "robot.axle"),
        ("[robot]\ndt = 0.0", "robot.dt"),
        ("[robot]\nv_max = 0.0", "robot.v_max"),
        ("[robot]\nmotor_noise = -0.01", "robot.motor_noise"),
        ("[robot]\nstart_jitter = -1.0", "robot.start_jitter"),
        (
            "[robot]\nstart_heading_jitter_deg = 200.0",
            "robot.start_heading_jitter_deg",
        ),
        ("[sensors]\nrange = 0.0", "sensors.range"),
        ("[sensors]\nnoise = -0.02", "sensors.noise"),
        ("[epoch]\nsteps = 0", "epoch.steps"),
        ("[epoch]\nepochs = 0", "epoch.epochs"),
        ("[controller]\nkind = \"esn\"\nn = 0", "controller.n"),
        ("[controller]\nkind = \"esn\"\nrho = 0.0", "controller.rho"),
        ("[controller]\nkind = \"esn\"\nrho = 1.5", "controller.rho"),
    ];
    for (text, field) in cases {
        assert_eq!(field_of(text), field, "for {text:?}");
    }
    // The message gives the allowed range and the value got.
    let e = ExperimentSpec::from_toml_str("[maze]\nwidth = -1.0").unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("-1") && msg.contains("(0,"), "{msg}");
}

#[test]
fn broken_files_give_toml_errors_with_position() {
    // Syntax error: line and column.
    let e = ExperimentSpec::from_toml_str("[maze]\nwidth = = 1\n").unwrap_err();
    assert!(matches!(e, SpecError::Toml(_)));
    let msg = e.to_string();
    assert!(msg.contains("line 2"), "{msg}");
    // Wrong type: the offending line is shown.
    let e = ExperimentSpec::from_toml_str("[maze]\nwidth = \"wide\"\n").unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("line 2") && msg.contains("width"), "{msg}");
    // Unknown field: named.
    let e = ExperimentSpec::from_toml_str("[maze]\nwidht = 1.0\n").unwrap_err();
    assert!(e.to_string().contains("widht"), "{e}");
    let e = ExperimentSpec::from_toml_str("[mazes]\n").unwrap_err();
    assert!(e.to_string().contains("mazes"), "{e}");
    // Unknown fitness kind.
    let e = ExperimentSpec::from_toml_str("[fitness]\nkind = \"f_x\"\n").unwrap_err();
    assert!(e.to_string().contains("f_x"), "{e}");
}
