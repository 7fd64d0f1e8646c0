//! Run configuration: an experiment file (TOML) or a named preset, read and
//! then validated into a [`RunConfig`], with errors that name the field.
//!
//! A configuration file has four parts; all but `name` have defaults:
//!
//! ```toml
//! name = "my-experiment"          # names the results folder
//! description = "free text"
//! [experiment]                    # common::spec::ExperimentSpec (maze, robot, ...)
//! fitness = { kind = "f_i", vickrey = true }
//! [optimizer]                     # kind = "cma" | "neat"
//! kind = "cma"
//! sigma0 = 0.05
//! [run]                           # budget, runs, seed, monitoring
//! budget = 200000
//! ```
//!
//! The presets are such files, kept in the repository's `presets/` folder and
//! embedded in the binary: `master presets` lists them, and each is a template
//! to copy.

use serde::{Deserialize, Serialize};

use common::spec::ExperimentSpec;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("unknown preset `{name}`; the presets are: {}", known.join(", "))]
    UnknownPreset { name: String, known: Vec<String> },
    #[error("cannot read {origin}: {source}")]
    Toml {
        origin: String,
        #[source]
        source: toml::de::Error,
    },
    #[error("{origin}: experiment.{source}")]
    Experiment {
        origin: String,
        #[source]
        source: common::spec::SpecError,
    },
    #[error("{origin}: {field} = {value} is invalid: allowed {allowed}")]
    OutOfRange {
        origin: String,
        field: String,
        allowed: String,
        value: String,
    },
    #[error("cannot write configuration {name} as TOML: {message}")]
    Template { name: String, message: String },
    #[error("cannot read config file {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// A whole run configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Names the results folder `DIR/<name>/`; letters, digits, `-`, `_`, `.`.
    pub name: String,
    /// One line for `master presets` and the reports.
    #[serde(default)]
    pub description: String,
    /// The experiment (SPEC §0-8).
    #[serde(default)]
    pub experiment: ExperimentSpec,
    /// The optimiser.
    #[serde(default)]
    pub optimizer: OptimizerConfig,
    /// Budget, repetitions, seed, monitoring.
    #[serde(default)]
    pub run: RunSettings,
}

/// Which optimiser, with its options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum OptimizerConfig {
    /// CMA-ES on the dense genome (MLP weights, ESN readout), `x0 = 0`.
    Cma(CmaConfig),
    /// NEAT on network genomes.
    Neat(NeatConfig),
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        OptimizerConfig::Cma(CmaConfig::default())
    }
}

/// CMA-ES options (SPEC §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CmaConfig {
    /// Initial step size (SPEC: 0.05 for ESN readouts, 0.5 for the MLP).
    pub sigma0: f64,
    /// Population size; default `4 + ⌊3 ln n⌋`.
    pub lambda: Option<usize>,
    /// Diagonal covariance (for large genomes).
    pub separable: bool,
    /// IPOP restarts when the core stops before the budget is spent.
    pub ipop: bool,
}

impl Default for CmaConfig {
    fn default() -> Self {
        Self {
            sigma0: 0.05,
            lambda: None,
            separable: false,
            ipop: false,
        }
    }
}

/// NEAT options (SPEC §9): a parameter preset and overrides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NeatConfig {
    /// `tolman` (default), `stanley2002` or `p2nv`.
    pub preset: String,
    /// Any NEAT parameter by name, overriding the preset.
    pub overrides: toml::Table,
}

impl Default for NeatConfig {
    fn default() -> Self {
        Self {
            preset: "tolman".into(),
            overrides: toml::Table::new(),
        }
    }
}

/// Budget, repetitions and monitoring (SPEC §7, §9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSettings {
    /// Fitness evaluations per run (one evaluation = `K` epochs); default
    /// 200,000, the paper's.
    pub budget: u64,
    /// Independent runs of this configuration (the paper: 11).
    pub runs: u32,
    /// Base seed; run `k` uses a seed derived from it (tag "run").
    pub seed: u64,
    /// Monitor the latest generation's best every this many evaluations
    /// (default 2,000).
    pub monitor_every: u64,
    /// Fresh epochs of each monitoring test (default 100, the paper's).
    pub test_epochs: u32,
    /// Fresh epochs of the champion's final test (default 1,000).
    pub final_test_epochs: u32,
    /// Write a checkpoint every this many generations; unset (the
    /// default), at monitoring points (every `monitor_every` evaluations)
    /// at least `checkpoint_seconds` apart, and at the end. A checkpoint
    /// holds the optimiser's whole state (CMA-ES's 200 x 200 covariance is
    /// about 2 MB of JSON), so writing it every few of CMA-ES's short
    /// generations costs more than it saves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_every: Option<u64>,
    /// With `checkpoint_every` unset: the least wall time, in seconds,
    /// between two checkpoints at monitoring points (unset: 10; `0`: one at
    /// every monitoring point). A run killed loses at most this much work
    /// plus one monitoring interval; which checkpoints were written never
    /// changes a result (a resumed run writes the same files).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_seconds: Option<f64>,
}

/// The default of [`RunSettings::checkpoint_seconds`].
pub const DEFAULT_CHECKPOINT_SECONDS: f64 = 10.0;

impl RunSettings {
    /// The least time between checkpoints at monitoring points (see
    /// [`RunSettings::checkpoint_seconds`]).
    pub fn checkpoint_interval(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(
            self.checkpoint_seconds
                .unwrap_or(DEFAULT_CHECKPOINT_SECONDS)
                .clamp(0.0, 1e9),
        )
    }
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            budget: 200_000,
            runs: 1,
            seed: 1,
            monitor_every: 2_000,
            test_epochs: 100,
            final_test_epochs: 1_000,
            checkpoint_every: None,
            checkpoint_seconds: None,
        }
    }
}

/// The presets shipped in `presets/`, embedded at build time.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "esn-fi-vickrey",
        include_str!("../../presets/esn-fi-vickrey.toml"),
    ),
    ("esn-fi", include_str!("../../presets/esn-fi.toml")),
    ("esn-fd", include_str!("../../presets/esn-fd.toml")),
    ("neat-fi", include_str!("../../presets/neat-fi.toml")),
    ("neat-fd", include_str!("../../presets/neat-fd.toml")),
    (
        "neat-fi-vickrey",
        include_str!("../../presets/neat-fi-vickrey.toml"),
    ),
    (
        "esn50-fi-vickrey",
        include_str!("../../presets/esn50-fi-vickrey.toml"),
    ),
    (
        "esn200-fi-vickrey",
        include_str!("../../presets/esn200-fi-vickrey.toml"),
    ),
    (
        "mlp-fixed-fmse",
        include_str!("../../presets/mlp-fixed-fmse.toml"),
    ),
    ("mlp-fi", include_str!("../../presets/mlp-fi.toml")),
    ("esn-fmse", include_str!("../../presets/esn-fmse.toml")),
    ("neat-fmse", include_str!("../../presets/neat-fmse.toml")),
    ("mlp-fmse", include_str!("../../presets/mlp-fmse.toml")),
];

/// The paper's five Table I configurations, in the paper's row order.
pub const TABLE1: &[&str] = &["neat-fd", "esn-fd", "neat-fi", "esn-fi", "esn-fi-vickrey"];

/// The default of `master run` with no arguments.
pub const DEFAULT_PRESET: &str = "esn-fi-vickrey";

impl RunConfig {
    /// Parse and validate a configuration; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: RunConfig = toml::from_str(text).map_err(|source| ConfigError::Toml {
            origin: origin.to_string(),
            source,
        })?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// A preset by name.
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        let (_, text) =
            PRESETS
                .iter()
                .find(|(n, _)| *n == name)
                .ok_or_else(|| ConfigError::UnknownPreset {
                    name: name.to_string(),
                    known: PRESETS.iter().map(|(n, _)| n.to_string()).collect(),
                })?;
        Self::from_toml_str(text, &format!("preset {name}"))
    }

    /// The configuration as a file with every field written out, defaults
    /// included, under a comment saying how to use it: what `master
    /// presets NAME` prints. Reading it back gives `self` again.
    pub fn template(&self) -> Result<String, ConfigError> {
        let mut body = toml::to_string(self).map_err(|e| ConfigError::Template {
            name: self.name.clone(),
            message: e.to_string(),
        })?;
        // The optional run settings, unset, as comments at the end of `[run]`.
        let r = &self.run;
        let mut optional = String::new();
        if r.checkpoint_seconds.is_none() {
            optional.push_str(&format!(
                "# checkpoint_seconds = {DEFAULT_CHECKPOINT_SECONDS:?}  # unset: {DEFAULT_CHECKPOINT_SECONDS} s at least between checkpoints at monitoring points (0: at every one)\n"
            ));
        }
        if r.checkpoint_every.is_none() {
            optional.push_str(
                "# checkpoint_every = 50  # unset: as checkpoint_seconds says; set: every this many generations\n",
            );
        }
        let line = format!("final_test_epochs = {}\n", r.final_test_epochs);
        if let Some(at) = body
            .find("[run]\n")
            .and_then(|run| body[run..].find(&line).map(|i| run + i + line.len()))
        {
            body.insert_str(at, &optional);
        }
        Ok(format!(
            "# {}: {}\n# Every field, defaults included. Edit, rename (`name` names the\n\
             # results folder) and run with `master run --config FILE`.\n{body}",
            self.name,
            self.description.replace('\n', " ")
        ))
    }

    /// A configuration file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Range checks and the rules tying sections together.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, allowed: &str, value: String| ConfigError::OutOfRange {
            origin: origin.to_string(),
            field: field.to_string(),
            allowed: allowed.to_string(),
            value,
        };
        if self.name.is_empty()
            || self.name.len() > 64
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
            || self.name.starts_with('.')
        {
            return Err(bad(
                "name",
                "1-64 characters of letters, digits, '-', '_', '.', not starting with '.'",
                format!("{:?}", self.name),
            ));
        }
        self.experiment
            .validate()
            .map_err(|source| ConfigError::Experiment {
                origin: origin.to_string(),
                source,
            })?;
        let r = &self.run;
        if r.budget == 0 {
            return Err(bad(
                "run.budget",
                "at least 1 evaluation",
                r.budget.to_string(),
            ));
        }
        if r.runs == 0 || r.runs > 10_000 {
            return Err(bad(
                "run.runs",
                "an integer in [1, 10000]",
                r.runs.to_string(),
            ));
        }
        if r.monitor_every == 0 {
            return Err(bad(
                "run.monitor_every",
                "at least 1",
                r.monitor_every.to_string(),
            ));
        }
        if r.test_epochs == 0 || r.test_epochs > 1_000_000 {
            return Err(bad(
                "run.test_epochs",
                "an integer in [1, 1000000]",
                r.test_epochs.to_string(),
            ));
        }
        if r.final_test_epochs == 0 || r.final_test_epochs > 1_000_000 {
            return Err(bad(
                "run.final_test_epochs",
                "an integer in [1, 1000000]",
                r.final_test_epochs.to_string(),
            ));
        }
        if r.checkpoint_every == Some(0) {
            return Err(bad(
                "run.checkpoint_every",
                "at least 1 generation (or unset: at every monitoring point)",
                "0".to_string(),
            ));
        }
        if let Some(secs) = r.checkpoint_seconds {
            if !(secs.is_finite() && (0.0..=1e9).contains(&secs)) {
                return Err(bad(
                    "run.checkpoint_seconds",
                    "a number of seconds in [0, 1e9] (0: at every monitoring point)",
                    secs.to_string(),
                ));
            }
        }
        use common::controller::ControllerSpec;
        match (&self.optimizer, &self.experiment.controller) {
            (OptimizerConfig::Cma(c), ControllerSpec::Mlp(_) | ControllerSpec::Esn(_)) => {
                if !(c.sigma0.is_finite() && c.sigma0 > 0.0) {
                    return Err(bad(
                        "optimizer.sigma0",
                        "a finite number > 0",
                        c.sigma0.to_string(),
                    ));
                }
                if let Some(l) = c.lambda {
                    if !(2..=100_000).contains(&l) {
                        return Err(bad(
                            "optimizer.lambda",
                            "an integer in [2, 100000]",
                            l.to_string(),
                        ));
                    }
                }
            }
            (OptimizerConfig::Neat(_), ControllerSpec::Neat(_)) => {}
            (OptimizerConfig::Cma(_), ControllerSpec::Neat(_)) => {
                return Err(bad(
                    "optimizer.kind",
                    "\"neat\" for a NEAT controller (CMA-ES evolves dense genomes: mlp, esn)",
                    "\"cma\"".into(),
                ))
            }
            (OptimizerConfig::Neat(_), _) => {
                return Err(bad(
                    "optimizer.kind",
                    "\"cma\" for an mlp or esn controller (NEAT evolves neat controllers)",
                    "\"neat\"".into(),
                ))
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_names_itself() {
        for (name, _) in PRESETS {
            let cfg = RunConfig::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(&cfg.name, name, "preset file name and `name` agree");
            assert!(!cfg.description.is_empty(), "{name} has a description");
        }
        for name in TABLE1 {
            assert!(RunConfig::preset(name).is_ok());
        }
    }

    #[test]
    fn every_preset_template_holds_the_defaults_and_reads_back_as_the_preset() {
        for (name, text) in PRESETS {
            let cfg = RunConfig::preset(name).unwrap();
            let template = cfg.template().unwrap();
            let back = RunConfig::from_toml_str(&template, "template")
                .unwrap_or_else(|e| panic!("{name}'s template: {e}"));
            assert_eq!(back, cfg, "{name}'s template reads back as the preset");
            assert!(template.starts_with(&format!("# {name}: ")), "{template}");
            // Every section is written out, those the file leaves to the
            // defaults too (the default preset sets none of these).
            for field in [
                "[experiment.maze]",
                "[experiment.robot]",
                "monitor_every = ",
            ] {
                assert!(template.contains(field), "{name}'s template lacks {field}");
                if *name == DEFAULT_PRESET {
                    assert!(!text.contains(field), "{name}'s file sets {field}");
                }
            }
        }
    }

    #[test]
    fn default_preset_is_esn_fi_vickrey_with_the_papers_budget() {
        let cfg = RunConfig::preset(DEFAULT_PRESET).unwrap();
        assert!(cfg.experiment.fitness.vickrey);
        assert_eq!(cfg.experiment.fitness.kind, common::spec::FitnessKind::FI);
        assert_eq!(cfg.run.budget, 200_000);
        assert_eq!(cfg.run.monitor_every, 2_000);
        assert_eq!(cfg.run.test_epochs, 100);
        assert_eq!(cfg.run.final_test_epochs, 1_000);
        assert!(
            matches!(cfg.optimizer, OptimizerConfig::Cma(CmaConfig { sigma0, .. }) if sigma0 == 0.05)
        );
    }

    #[test]
    fn unknown_preset_lists_the_presets() {
        let err = RunConfig::preset("esn-fx").unwrap_err().to_string();
        assert!(err.contains("unknown preset `esn-fx`"), "{err}");
        assert!(
            err.contains("esn-fi-vickrey") && err.contains("neat-fd"),
            "{err}"
        );
    }

    #[test]
    fn bad_values_name_their_field() {
        let cases = [
            ("name = \"x\"\n[run]\nbudget = 0\n", "run.budget"),
            ("name = \"x\"\n[run]\nruns = 0\n", "run.runs"),
            (
                "name = \"x\"\n[run]\ncheckpoint_every = 0\n",
                "run.checkpoint_every",
            ),
            (
                "name = \"x\"\n[run]\ncheckpoint_seconds = -1.0\n",
                "run.checkpoint_seconds",
            ),
            (
                "name = \"x\"\n[run]\ncheckpoint_seconds = nan\n",
                "run.checkpoint_seconds",
            ),
            ("name = \"x\"\n[optimizer]\nkind = \"cma\"\nsigma0 = -1.0\n", "optimizer.sigma0"),
            ("name = \"a/b\"\n", "name"),
            ("name = \"x\"\n[experiment.maze]\nwidth = 0.0\n", "maze.width"),
            (
                "name = \"x\"\n[experiment.controller]\nkind = \"neat\"\n[optimizer]\nkind = \"cma\"\n",
                "optimizer.kind",
            ),
        ];
        for (text, field) in cases {
            let err = RunConfig::from_toml_str(text, "test.toml")
                .unwrap_err()
                .to_string();
            assert!(err.contains(field), "{text:?} -> {err}");
            assert!(err.contains("test.toml"), "the error names the file: {err}");
        }
    }

    #[test]
    fn broken_toml_and_unknown_fields_are_refused_with_position() {
        let err = RunConfig::from_toml_str("name = \"x\"\n[run\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("f.toml") && err.contains("line 2"), "{err}");
        let err = RunConfig::from_toml_str("name = \"x\"\n[run]\nbudgett = 5\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("budgett"), "{err}");
    }
}
