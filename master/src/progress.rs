//! Progress display: an indicatif bar per run on a terminal (evaluations of
//! budget, ETA, evaluations/s, best F, latest success rate), one line per
//! event otherwise; tracing logs under `RUST_LOG`.

use std::io::IsTerminal;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::run::stats::TestStats;
use crate::run::{GenerationEvent, Observer};

/// Logs to stderr, filtered by `RUST_LOG` (default `warn`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// The progress of one run.
pub struct Progress {
    label: String,
    bar: Option<ProgressBar>,
    best: f64,
    success: Option<f64>,
}

impl Progress {
    /// A bar when stderr is a terminal (in `group`, when runs go side by
    /// side), plain lines otherwise.
    pub fn new(label: &str, budget: u64, group: Option<&MultiProgress>) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = match group {
                Some(g) => g.add(ProgressBar::new(budget)),
                None => ProgressBar::new(budget),
            };
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{bar:30.cyan/blue}] {pos}/{len} evals  {per_sec}  eta {eta}  {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar.set_prefix(label.to_string());
            bar
        });
        if bar.is_none() {
            eprintln!("{label}: started, budget {budget} evaluations");
        }
        Self {
            label: label.to_string(),
            bar,
            best: f64::INFINITY,
            success: None,
        }
    }

    fn message(&self) -> String {
        match self.success {
            Some(s) => format!("best F {:.4}  success {:.0}%", self.best, 100.0 * s),
            None => format!("best F {:.4}", self.best),
        }
    }

    /// The run ended with this final test.
    pub fn finish(&mut self, final_test: &TestStats) {
        let line = format!(
            "{}: done; champion's final test on {} mazes: success {:.1}%, stay {:.1}%, time to target {}",
            self.label,
            final_test.epochs,
            100.0 * final_test.success,
            100.0 * final_test.stay,
            steps(final_test.time_mean)
        );
        match &self.bar {
            Some(bar) => bar.finish_with_message(line),
            None => eprintln!("{line}"),
        }
    }
}

impl Observer for Progress {
    fn generation(&mut self, g: &GenerationEvent) {
        self.best = self.best.min(g.best);
        if let Some(bar) = &self.bar {
            bar.set_position(g.evaluations.min(g.budget));
            bar.set_message(self.message());
        }
    }

    fn monitor(&mut self, evaluations: u64, test: &TestStats) {
        self.success = Some(test.success);
        match &self.bar {
            Some(bar) => bar.set_message(self.message()),
            None => eprintln!(
                "{}: {evaluations} evals, best F {:.4}, test F {:.4}, success {:.0}%, stay {:.0}%, time to target {}",
                self.label,
                self.best,
                test.fitness,
                100.0 * test.success,
                100.0 * test.stay,
                steps(test.time_mean)
            ),
        }
    }
}

/// A time to target for a line of text; `-` when no epoch reached the
/// target (the mean is then undefined).
pub(crate) fn steps(time_mean: f64) -> String {
    if time_mean.is_finite() {
        format!("{time_mean:.1} steps")
    } else {
        "-".to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::steps;

    #[test]
    fn undefined_time_to_target_shows_as_a_dash() {
        assert_eq!(steps(f64::NAN), "-");
        assert_eq!(steps(41.94), "41.9 steps");
    }
}
