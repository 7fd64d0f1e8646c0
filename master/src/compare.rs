//! Pairwise comparisons of configurations, from their runs' final tests.
//!
//! Table I gives each configuration's best, median and mean; whether two
//! configurations differ by more than their runs' spread needs a test. For
//! every measure of [`MEASURES`] and every pair of configurations, this
//! module gives:
//!
//! - the two-sided **Mann–Whitney U** test (Wilcoxon rank-sum) on the runs'
//!   values: exact when no value is tied (the distribution of `U` counted
//!   for the two sizes, up to [`EXACT_MAX_N`] values in all), otherwise the
//!   normal approximation with the tie and continuity corrections; the same
//!   p-values as SciPy's `mannwhitneyu(x, y, method="exact")` and
//!   `method="asymptotic"` respectively (tested against them);
//! - the **Vargha–Delaney A12** effect size, the probability that a run of
//!   the first configuration scores higher than a run of the second (ties
//!   counting half): 0.5 is no effect; 0.56, 0.64 and 0.71 are the usual
//!   thresholds of a small, medium and large one;
//! - the **Holm** step-down adjustment of the p-values over the pairs of
//!   each measure, so that a table of ten pairs does not find a difference
//!   by chance one time in two.
//!
//! The test is unpaired: run `k` of every configuration shares its seed
//! (common random numbers), but two methods given the same seed do not
//! produce related champions, so a paired test would claim a pairing that
//! is not there. Runs whose value is undefined (no epoch reached the target,
//! so no time to target) are left out of that measure.

use std::collections::BTreeMap;

use crate::run::stats::{quantile, TestStats};

/// Exact p-values up to this many values in the two samples together (the
/// counts of the `U` distribution stay exact in `i128`).
pub const EXACT_MAX_N: usize = 100;

/// A Holm-adjusted p-value below this is called a difference.
pub const ALPHA: f64 = 0.05;

/// One measure of a champion's final test.
#[derive(Debug, Clone, Copy)]
pub struct Measure {
    /// Column name in `comparisons.csv`.
    pub key: &'static str,
    /// Heading in `comparisons.md`.
    pub title: &'static str,
    /// Axis title in `runs.png`.
    pub label: &'static str,
    /// Whether a higher value is better.
    pub higher_is_better: bool,
    /// The value of one final test (NaN: left out).
    pub value: fn(&TestStats) -> f64,
}

/// The measures compared, in the order of the report: the task's own
/// measures, which mean the same whatever the fitness function. (The
/// fitness is not among them: `F_d`, `F_i` and `F_mse` have scales of
/// their own, so two configurations' fitness values compare only when they
/// share the function.)
pub const MEASURES: &[Measure] = &[
    Measure {
        key: "success",
        title: "Success (% of the fresh mazes in which the champion reached the target)",
        label: "success (%)",
        higher_is_better: true,
        value: |t| 100.0 * t.success,
    },
    Measure {
        key: "stay",
        title: "Stay (% of the fresh mazes in which it was in the target at the end)",
        label: "stay (%)",
        higher_is_better: true,
        value: |t| 100.0 * t.stay,
    },
    Measure {
        key: "direct",
        title: "Direct (% of the fresh mazes in which it reached the target without entering another branch)",
        label: "direct (%)",
        higher_is_better: true,
        value: |t| 100.0 * t.direct,
    },
    Measure {
        key: "time",
        title: "Time to target (steps, over the mazes where it reached it)",
        label: "time to target (steps)",
        higher_is_better: false,
        value: |t| t.time_mean,
    },
];

/// The result of a Mann–Whitney U test of `x` against `y`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MannWhitney {
    /// `U` of the first sample: the pairs `(x_i, y_j)` with `x_i > y_j`,
    /// ties counting half.
    pub u: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// Whether `p` is exact (no ties) or the normal approximation.
    pub exact: bool,
}

impl MannWhitney {
    /// Vargha–Delaney A12 of `x` over `y`: `U / (n_x n_y)`.
    pub fn a12(&self, nx: usize, ny: usize) -> f64 {
        self.u / (nx * ny) as f64
    }
}

/// Two-sided Mann–Whitney U test of `x` against `y` (finite values; `None`
/// if either sample is empty or holds a non-finite value).
pub fn mann_whitney(x: &[f64], y: &[f64]) -> Option<MannWhitney> {
    let (n1, n2) = (x.len(), y.len());
    if n1 == 0 || n2 == 0 || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    // Mid-ranks of the pooled sample, and the tie groups' sizes.
    let mut pooled: Vec<(f64, bool)> = x
        .iter()
        .map(|&v| (v, true))
        .chain(y.iter().map(|&v| (v, false)))
        .collect();
    pooled.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = pooled.len();
    let mut rank_sum_x = 0.0;
    let mut tie_term = 0.0; // sum of t^3 - t over tie groups
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        // `==` so that -0.0 and 0.0 tie, as they do in SciPy.
        while j < n && pooled[j].0 == pooled[i].0 {
            j += 1;
        }
        let t = (j - i) as f64;
        let mid_rank = (i + j + 1) as f64 / 2.0; // ranks i+1 ..= j
        rank_sum_x += mid_rank * pooled[i..j].iter().filter(|p| p.1).count() as f64;
        tie_term += t * t * t - t;
        i = j;
    }
    let u1 = rank_sum_x - (n1 * (n1 + 1)) as f64 / 2.0;
    let u2 = (n1 * n2) as f64 - u1;
    let big = u1.max(u2);
    let ties = tie_term > 0.0;
    if !ties && n <= EXACT_MAX_N {
        // No ties: U is an integer, and P(U >= big) counted exactly.
        let counts = u_distribution(n1, n2);
        let total: i128 = counts.iter().sum();
        let at_least: i128 = counts[big as usize..].iter().sum();
        let p = (2.0 * (at_least as f64 / total as f64)).min(1.0);
        return Some(MannWhitney {
            u: u1,
            p,
            exact: true,
        });
    }
    let (n1f, n2f, nf) = (n1 as f64, n2 as f64, n as f64);
    let mu = n1f * n2f / 2.0;
    let var = n1f * n2f / 12.0 * ((nf + 1.0) - tie_term / (nf * (nf - 1.0)));
    let p = if var <= 0.0 {
        1.0 // every value equal: no evidence of a difference
    } else {
        let z = (big - mu - 0.5) / var.sqrt();
        libm::erfc(z / std::f64::consts::SQRT_2).min(1.0)
    };
    Some(MannWhitney {
        u: u1,
        p,
        exact: false,
    })
}

/// The number of orderings of `m + n` distinct values giving each `U` of the
/// first sample (`0 ..= m n`): the coefficients of the Gaussian binomial
/// `[m + n choose m]_q`, built as the product over `k = 1 ..= m` of
/// `(1 - q^(n + k)) / (1 - q^k)`. After each `k` the polynomial is
/// `[n + k choose k]_q`, whose coefficients are at most `C(n + k, k)`, so
/// `i128` holds them exactly for `m + n <= 100`.
fn u_distribution(m: usize, n: usize) -> Vec<i128> {
    let len = m * n + 1;
    let mut c = vec![0i128; len];
    c[0] = 1;
    for k in 1..=m {
        // times (1 - q^(n + k)), from the top down
        for u in (n + k..len).rev() {
            c[u] -= c[u - n - k];
        }
        // divided by (1 - q^k): running sums with stride k
        for u in k..len {
            c[u] += c[u - k];
        }
    }
    c
}

/// Holm's step-down adjustment of `p` (same order as given).
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut out = vec![0.0; m];
    let mut running: f64 = 0.0;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        out[i] = running;
    }
    out
}

/// One pair of configurations on one measure.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub measure: &'static str,
    pub a: String,
    pub b: String,
    pub n_a: usize,
    pub n_b: usize,
    pub median_a: f64,
    pub median_b: f64,
    /// `U` of `a`.
    pub u: f64,
    /// Vargha–Delaney A12 of `a` over `b`.
    pub a12: f64,
    pub p: f64,
    /// `p` after Holm's adjustment over the measure's pairs.
    pub p_holm: f64,
    pub exact: bool,
    /// The better configuration if `p_holm < ALPHA`.
    pub better: Option<String>,
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.5)
}

/// Every pair of `finals` (configuration → its runs' final tests) on every
/// measure, configurations in name order, measures in [`MEASURES`] order.
/// Pairs where a side has no defined value are left out.
pub fn compare(finals: &BTreeMap<String, Vec<TestStats>>) -> Vec<Comparison> {
    let names: Vec<&String> = finals.keys().collect();
    let mut out = Vec::new();
    for m in MEASURES {
        let values: Vec<Vec<f64>> = names
            .iter()
            .map(|n| {
                finals[*n]
                    .iter()
                    .map(m.value)
                    .filter(|v| v.is_finite())
                    .collect()
            })
            .collect();
        let mut rows = Vec::new();
        for i in 0..names.len() {
            for j in i + 1..names.len() {
                let (x, y) = (&values[i], &values[j]);
                let Some(t) = mann_whitney(x, y) else {
                    continue;
                };
                rows.push(Comparison {
                    measure: m.key,
                    a: names[i].clone(),
                    b: names[j].clone(),
                    n_a: x.len(),
                    n_b: y.len(),
                    median_a: median(x),
                    median_b: median(y),
                    u: t.u,
                    a12: t.a12(x.len(), y.len()),
                    p: t.p,
                    p_holm: f64::NAN,
                    exact: t.exact,
                    better: None,
                });
            }
        }
        let adjusted = holm(&rows.iter().map(|r| r.p).collect::<Vec<_>>());
        for (r, p_holm) in rows.iter_mut().zip(adjusted) {
            r.p_holm = p_holm;
            if p_holm < ALPHA && r.a12 != 0.5 {
                let a_higher = r.a12 > 0.5;
                r.better = Some(if a_higher == m.higher_is_better {
                    r.a.clone()
                } else {
                    r.b.clone()
                });
            }
        }
        out.extend(rows);
    }
    out
}

/// Columns of `comparisons.csv`.
pub const COMPARISONS_CSV_HEADER: &str =
    "measure,config_a,config_b,n_a,n_b,median_a,median_b,u,a12,p,p_holm,method,better";

/// The comparisons as CSV.
pub fn comparisons_csv(rows: &[Comparison]) -> String {
    let n = crate::run::files::num;
    let mut s = format!("{COMPARISONS_CSV_HEADER}\n");
    for r in rows {
        s.push_str(
            &[
                r.measure.to_string(),
                r.a.clone(),
                r.b.clone(),
                r.n_a.to_string(),
                r.n_b.to_string(),
                n(r.median_a),
                n(r.median_b),
                n(r.u),
                n(r.a12),
                n(r.p),
                n(r.p_holm),
                if r.exact { "exact" } else { "normal" }.to_string(),
                r.better.clone().unwrap_or_default(),
            ]
            .join(","),
        );
        s.push('\n');
    }
    s
}

/// A p-value cut (not rounded) to three significant digits, so that a value
/// shown below 0.05 is below it (0.04998 shows as 0.0499, not 0.0500);
/// below 0.001 in exponent form.
fn p_text(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.2e}")
    } else {
        let decimals = (2.0 - p.log10().floor()).max(0.0) as i32;
        let scale = 10f64.powi(decimals);
        // The factor keeps a p-value that is a short decimal (0.5, 1) whole.
        let cut = (p * scale * (1.0 + 1e-12)).floor() / scale;
        format!("{cut:.prec$}", prec = decimals as usize)
    }
}

fn median_text(x: f64) -> String {
    format!("{x:.1}")
}

/// The comparisons as Markdown: one table per measure.
pub fn comparisons_markdown(rows: &[Comparison]) -> String {
    let mut s = String::from(
        "# Pairwise comparisons of the configurations\n\n\
         Each row compares the champions' final tests of two configurations \
         (one value per run): the medians, the Vargha–Delaney A12 (the \
         probability that a run of A gives a higher value than a run of B; \
         0.5 is no effect, 0.71 or 0.29 a large one), the two-sided \
         Mann–Whitney U p-value (exact without ties, normal approximation \
         with ties), and that p-value after Holm's adjustment over the \
         measure's pairs, p-values cut to three digits. \"Better\" names \
         the better configuration where the adjusted p-value is below \
         0.05.\n",
    );
    for m in MEASURES {
        let mine: Vec<&Comparison> = rows.iter().filter(|r| r.measure == m.key).collect();
        if mine.is_empty() {
            continue;
        }
        s.push_str(&format!(
            "\n## {}\n\n| A | B | runs A | runs B | median A | median B | A12 | p | p (Holm) | better |\n|---|---|---|---|---|---|---|---|---|---|\n",
            m.title
        ));
        for r in mine {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {:.2} | {}{} | {} | {} |\n",
                r.a,
                r.b,
                r.n_a,
                r.n_b,
                median_text(r.median_a),
                median_text(r.median_b),
                r.a12,
                p_text(r.p),
                if r.exact { "" } else { "*" },
                p_text(r.p_holm),
                r.better.as_deref().unwrap_or("-"),
            ));
        }
    }
    if rows.iter().any(|r| !r.exact) {
        s.push_str("\n\\* normal approximation (tied values).\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-300) || (a - b).abs() < 1e-15
    }

    /// x, y, U, p, exact.
    type Case = (&'static [f64], &'static [f64], f64, f64, bool);

    /// p-values from SciPy 1.17.1, `scipy.stats.mannwhitneyu(x, y,
    /// alternative="two-sided", method=...)`; `U` is its `statistic`.
    #[test]
    fn mann_whitney_matches_scipy() {
        let cases: &[Case] = &[
            // No ties: method="exact".
            (
                &[1.1, 2.3, 0.4, 5.6, 3.3],
                &[4.4, 6.1, 7.2, 8.0, 2.0, 9.5],
                4.0,
                0.05194805194805195,
                true,
            ),
            (&[3.0], &[1.0, 2.0], 2.0, 0.6666666666666666, true),
            (
                &[
                    10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0, 19.0, 20.0,
                ],
                &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.5, 11.5],
                118.0,
                1.9845995078193222e-05,
                true,
            ),
            // Ties: method="asymptotic" (continuity and tie corrections).
            (
                &[99.6, 22.4, 40.0, 0.0, 0.0, 98.0, 12.5],
                &[99.9, 98.4, 99.0, 26.2, 98.4, 97.0],
                8.0,
                0.07335101899174512,
                false,
            ),
            (
                &[1.0, 1.0, 2.0, 2.0, 3.0],
                &[2.0, 3.0, 3.0, 4.0, 4.0, 4.0],
                3.0,
                0.030423784148462706,
                false,
            ),
        ];
        for &(x, y, u, p, exact) in cases {
            let t = mann_whitney(x, y).unwrap();
            assert_eq!(t.exact, exact, "{x:?} {y:?}");
            assert!(close(t.u, u), "U {} against SciPy's {u}", t.u);
            assert!(close(t.p, p), "p {} against SciPy's {p} ({x:?} {y:?})", t.p);
            // Swapping the samples gives the other U and the same p.
            let s = mann_whitney(y, x).unwrap();
            assert!(close(s.u, (x.len() * y.len()) as f64 - u));
            assert!(close(s.p, p));
        }
    }

    #[test]
    fn u_distribution_counts_every_ordering() {
        // Brute force: every choice of the first sample's ranks among m + n.
        for (m, n) in [(1, 1), (2, 3), (3, 3), (4, 5), (5, 2)] {
            let mut want = vec![0i128; m * n + 1];
            for mask in 0u32..(1 << (m + n)) {
                if mask.count_ones() as usize != m {
                    continue;
                }
                // U = pairs (x, y) with x above y: for each x, the y's below it.
                let mut u = 0;
                let mut ys_below = 0;
                for bit in 0..m + n {
                    if mask & (1 << bit) != 0 {
                        u += ys_below;
                    } else {
                        ys_below += 1;
                    }
                }
                want[u] += 1;
            }
            assert_eq!(u_distribution(m, n), want, "m {m} n {n}");
        }
        // The largest exact case stays exact: C(100, 50) orderings in all.
        let c = u_distribution(50, 50);
        assert_eq!(
            c.iter().sum::<i128>(),
            100_891_344_545_564_193_334_812_497_256
        );
        assert_eq!(c[0], 1);
        assert_eq!(c[2500], 1);
    }

    #[test]
    fn p_values_print_cut_to_three_significant_digits() {
        assert_eq!(p_text(0.049_977_9), "0.0499");
        assert_eq!(p_text(0.05), "0.0500");
        assert_eq!(p_text(0.049_56), "0.0495");
        assert_eq!(p_text(0.532_9), "0.532");
        assert_eq!(p_text(0.5), "0.500");
        assert_eq!(p_text(1.0), "1.00");
        assert_eq!(p_text(0.001_288), "0.00128");
        assert_eq!(p_text(5.528e-4), "5.53e-4");
    }

    #[test]
    fn degenerate_samples() {
        assert_eq!(mann_whitney(&[], &[1.0]), None);
        assert_eq!(mann_whitney(&[1.0, f64::NAN], &[1.0]), None);
        // All values equal: no evidence, A12 one half.
        let t = mann_whitney(&[5.0, 5.0, 5.0], &[5.0, 5.0]).unwrap();
        assert_eq!((t.p, t.a12(3, 2)), (1.0, 0.5));
        // Complete separation: A12 1 and 0.
        let t = mann_whitney(&[3.0, 4.0], &[1.0, 2.0]).unwrap();
        assert_eq!(t.a12(2, 2), 1.0);
        assert_eq!(
            mann_whitney(&[1.0, 2.0], &[3.0, 4.0]).unwrap().a12(2, 2),
            0.0
        );
    }

    /// Values from `statsmodels.stats.multitest.multipletests(p,
    /// method="holm")`.
    #[test]
    fn holm_matches_statsmodels() {
        let p = [0.01, 0.04, 0.03, 0.005, 0.5];
        let want = [0.04, 0.09, 0.09, 0.025, 0.5];
        let got = holm(&p);
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-15, "{got:?}");
        }
        assert_eq!(holm(&[0.6, 0.7]), vec![1.0, 1.0]);
        assert!(holm(&[]).is_empty());
    }

    fn stats(success: f64, direct: f64, time: f64) -> TestStats {
        TestStats {
            epochs: 1000,
            fitness: 1.0,
            success,
            stay: success / 2.0,
            direct,
            time_mean: time,
            time_sd: f64::NAN,
        }
    }

    #[test]
    fn compare_names_the_better_configuration() {
        let mut finals = BTreeMap::new();
        // "good" succeeds more, more directly, and is slower.
        finals.insert(
            "good".to_string(),
            (0..11)
                .map(|k| {
                    stats(
                        0.9 + k as f64 / 200.0,
                        0.5 + k as f64 / 100.0,
                        150.0 + k as f64,
                    )
                })
                .collect(),
        );
        finals.insert(
            "poor".to_string(),
            (0..11)
                .map(|k| {
                    // one run never reached the target: no time
                    let time = if k == 0 { f64::NAN } else { 40.0 + k as f64 };
                    stats(0.1 + k as f64 / 200.0, k as f64 / 100.0, time)
                })
                .collect(),
        );
        // A third configuration equal in law to "good" on success.
        finals.insert(
            "same".to_string(),
            (0..11)
                .map(|k| stats(0.9 + k as f64 / 200.0 + 1e-4, 0.0, 150.0 + k as f64))
                .collect(),
        );
        let rows = compare(&finals);
        let find = |m: &str, a: &str, b: &str| {
            rows.iter()
                .find(|r| r.measure == m && r.a == a && r.b == b)
                .unwrap_or_else(|| panic!("{m} {a} {b} missing"))
        };
        assert_eq!(rows.len(), MEASURES.len() * 3);
        let s = find("success", "good", "poor");
        assert_eq!((s.a12, s.better.as_deref()), (1.0, Some("good")));
        assert!(s.p_holm >= s.p && s.p_holm < ALPHA);
        assert_eq!(
            find("direct", "good", "poor").better.as_deref(),
            Some("good")
        );
        // Lower is better for the time to target.
        let t = find("time", "good", "poor");
        assert_eq!((t.n_a, t.n_b), (11, 10));
        assert_eq!(t.better.as_deref(), Some("poor"));
        // good against same on success: interleaved values, no difference.
        let e = find("success", "good", "same");
        assert!(e.p > 0.5 && e.better.is_none(), "{e:?}");
        assert!(close(e.median_a, 92.5) && close(e.median_b, 92.51));
        let md = comparisons_markdown(&rows);
        assert!(
            md.contains("| good | poor | 11 | 11 | 92.5 | 12.5 | 1.00 |"),
            "{md}"
        );
        let csv = comparisons_csv(&rows);
        assert_eq!(csv.lines().next(), Some(COMPARISONS_CSV_HEADER));
        assert_eq!(csv.lines().count(), rows.len() + 1);
        assert!(csv
            .lines()
            .all(|l| l.split(',').count() == COMPARISONS_CSV_HEADER.split(',').count()));
    }
}
