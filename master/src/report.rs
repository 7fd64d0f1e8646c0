//! Reports from result files alone: Table I (Markdown and CSV, the paper's
//! numbers beside ours), figure 6 (fitness, success and time to target
//! against evaluations; PNG and SVG) and trajectory pictures of champions.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use plotters::prelude::*;

use crate::run::stats::{mean_sd, quantile, TestStats};
use crate::run::ChampionFile;

/// The paper's Table I, by our configuration name: fitness best, median;
/// success best, median, mean, sd; time best, median, mean, sd.
pub const PAPER_TABLE1: &[(&str, [f64; 10])] = &[
    (
        "neat-fd",
        [
            4.6e-2, 0.97, 98.0, 78.0, 57.4, 37.2, 44.0, 49.0, 59.6, 21.26,
        ],
    ),
    (
        "esn-fd",
        [
            4.5e-2, 0.18, 99.0, 70.0, 59.06, 31.52, 40.0, 47.0, 47.7, 5.43,
        ],
    ),
    (
        "neat-fi",
        [1e-2, 0.94, 95.0, 76.0, 72.87, 14.8, 45.0, 51.0, 58.6, 14.89],
    ),
    (
        "esn-fi",
        [
            9.33e-4, 0.84, 98.0, 24.0, 43.75, 32.0, 40.0, 46.0, 46.45, 4.86,
        ],
    ),
    (
        "esn-fi-vickrey",
        [
            1e-3, 7.1e-2, 98.0, 91.0, 68.0, 31.5, 39.0, 44.0, 45.25, 5.73,
        ],
    ),
];

/// One run's result files, read back.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub dir: PathBuf,
    pub champion: Option<ChampionFile>,
    /// `monitor.csv` rows: evaluations, train fitness, test fitness, success,
    /// stay, direct, time mean.
    pub monitor: Vec<[f64; 7]>,
}

/// Every configuration folder of `dir`, with its runs in index order.
pub fn read_results(dir: &Path) -> Result<BTreeMap<String, Vec<RunResult>>> {
    let mut out = BTreeMap::new();
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    let mut configs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    configs.sort();
    for cdir in configs {
        let name = cdir
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let mut runs: Vec<(u32, PathBuf)> = std::fs::read_dir(&cdir)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter_map(|p| {
                let k = p
                    .file_name()?
                    .to_str()?
                    .strip_prefix("run-")?
                    .parse()
                    .ok()?;
                Some((k, p))
            })
            .collect();
        runs.sort();
        let mut results = Vec::new();
        for (_, rdir) in runs {
            if !rdir.join("monitor.csv").exists() {
                continue;
            }
            let champion = match std::fs::read(rdir.join("champion.json")) {
                Ok(b) => Some(serde_json::from_slice(&b).with_context(|| {
                    format!("{}/champion.json is not a champion file", rdir.display())
                })?),
                Err(_) => None,
            };
            let monitor = read_monitor(&rdir.join("monitor.csv"))?;
            results.push(RunResult {
                dir: rdir,
                champion,
                monitor,
            });
        }
        if !results.is_empty() {
            out.insert(name, results);
        }
    }
    Ok(out)
}

fn parse_num(s: &str) -> f64 {
    if s.is_empty() {
        f64::NAN
    } else {
        s.parse().unwrap_or(f64::NAN)
    }
}

fn read_monitor(path: &Path) -> Result<Vec<[f64; 7]>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    if header != crate::run::MONITOR_HEADER.join(",") {
        bail!("{}: unexpected header {header:?}", path.display());
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != crate::run::MONITOR_HEADER.len() {
            bail!(
                "{} line {}: {} fields, expected {}",
                path.display(),
                i + 2,
                f.len(),
                crate::run::MONITOR_HEADER.len()
            );
        }
        rows.push([
            parse_num(f[0]),
            parse_num(f[2]),
            parse_num(f[3]),
            parse_num(f[4]),
            parse_num(f[5]),
            parse_num(f[6]),
            parse_num(f[7]),
        ]);
    }
    Ok(rows)
}

/// Table I figures of one configuration, over its finished runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Table1Row {
    pub config: String,
    pub runs: usize,
    pub fitness_best: f64,
    pub fitness_median: f64,
    pub success: [f64; 4],
    pub time: [f64; 4],
    pub stay: [f64; 3],
    pub direct: [f64; 3],
}

fn best_median_mean_sd(mut xs: Vec<f64>, higher_is_best: bool) -> [f64; 4] {
    xs.retain(|x| !x.is_nan());
    xs.sort_by(f64::total_cmp);
    if xs.is_empty() {
        return [f64::NAN; 4];
    }
    let best = if higher_is_best {
        xs[xs.len() - 1]
    } else {
        xs[0]
    };
    let (m, sd) = mean_sd(&xs);
    [best, quantile(&xs, 0.5), m, sd]
}

/// The Table I rows of every configuration with finished runs, from their
/// final tests ([`final_tests`]).
pub fn table1_rows(finals: &BTreeMap<String, Vec<TestStats>>) -> Vec<Table1Row> {
    let mut rows = Vec::new();
    for (name, finals) in finals {
        let fit = best_median_mean_sd(finals.iter().map(|t| t.fitness).collect(), false);
        let pct =
            |f: &dyn Fn(&TestStats) -> f64| finals.iter().map(|t| 100.0 * f(t)).collect::<Vec<_>>();
        let success = best_median_mean_sd(pct(&|t| t.success), true);
        let time = best_median_mean_sd(finals.iter().map(|t| t.time_mean).collect(), false);
        let stay = best_median_mean_sd(pct(&|t| t.stay), true);
        let direct = best_median_mean_sd(pct(&|t| t.direct), true);
        rows.push(Table1Row {
            config: name.clone(),
            runs: finals.len(),
            fitness_best: fit[0],
            fitness_median: fit[1],
            success,
            time,
            stay: [stay[1], stay[2], stay[3]],
            direct: [direct[1], direct[2], direct[3]],
        });
    }
    rows
}

fn g(x: f64) -> String {
    if x.is_nan() {
        "-".into()
    } else if x != 0.0 && (x.abs() < 1e-2 || x.abs() >= 1e4) {
        format!("{x:.2e}")
    } else {
        format!("{x:.3}")
    }
}
fn p1(x: f64) -> String {
    if x.is_nan() {
        "-".into()
    } else {
        format!("{x:.1}")
    }
}
fn pm(m: f64, sd: f64) -> String {
    format!("{} ± {}", p1(m), p1(sd))
}

/// Table I as Markdown, ours beside the paper's.
pub fn table1_markdown(rows: &[Table1Row]) -> String {
    let mut s = String::from(
        "| config | source | runs | fitness best | median | success best | median | mean ± sd | time best | median | mean ± sd | stay median | mean ± sd | direct median | mean ± sd |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | ours | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.config,
            r.runs,
            g(r.fitness_best),
            g(r.fitness_median),
            p1(r.success[0]),
            p1(r.success[1]),
            pm(r.success[2], r.success[3]),
            p1(r.time[0]),
            p1(r.time[1]),
            pm(r.time[2], r.time[3]),
            p1(r.stay[0]),
            pm(r.stay[1], r.stay[2]),
            p1(r.direct[0]),
            pm(r.direct[1], r.direct[2]),
        ));
        if let Some((_, p)) = PAPER_TABLE1.iter().find(|(n, _)| *n == r.config) {
            s.push_str(&format!(
                "| {} | paper | 11 | {} | {} | {} | {} | {} | {} | {} | {} | - | - | - | - |\n",
                r.config,
                g(p[0]),
                g(p[1]),
                p1(p[2]),
                p1(p[3]),
                pm(p[4], p[5]),
                p1(p[6]),
                p1(p[7]),
                pm(p[8], p[9]),
            ));
        }
    }
    s
}

/// Columns of `table1.csv`.
pub const TABLE1_CSV_HEADER: &str = "config,source,runs,fitness_best,fitness_median,success_best,success_median,success_mean,success_sd,time_best,time_median,time_mean,time_sd,stay_median,stay_mean,stay_sd,direct_median,direct_mean,direct_sd";

/// Table I as CSV (ours and the paper's rows).
pub fn table1_csv(rows: &[Table1Row]) -> String {
    let n = crate::run::files::num;
    let mut s = format!("{TABLE1_CSV_HEADER}\n");
    for r in rows {
        let mut f = vec![
            r.config.clone(),
            "ours".into(),
            r.runs.to_string(),
            n(r.fitness_best),
            n(r.fitness_median),
        ];
        f.extend(r.success.iter().map(|&x| n(x)));
        f.extend(r.time.iter().map(|&x| n(x)));
        f.extend(r.stay.iter().map(|&x| n(x)));
        f.extend(r.direct.iter().map(|&x| n(x)));
        s.push_str(&f.join(","));
        s.push('\n');
        if let Some((_, p)) = PAPER_TABLE1.iter().find(|(name, _)| *name == r.config) {
            let mut f = vec![r.config.clone(), "paper".into(), "11".into()];
            f.extend(p.iter().map(|&x| n(x)));
            f.extend(std::iter::repeat_n(String::new(), 6));
            s.push_str(&f.join(","));
            s.push('\n');
        }
    }
    s
}

/// Per configuration and monitoring index: evaluations, and the median,
/// first and third quartile across runs of one monitor column.
/// (evaluations, median, first quartile, third quartile).
type Band = (f64, f64, f64, f64);

fn bands(runs: &[RunResult], col: usize) -> Vec<Band> {
    let len = runs.iter().map(|r| r.monitor.len()).max().unwrap_or(0);
    let mut out = Vec::new();
    for i in 0..len {
        let mut evals = Vec::new();
        let mut xs = Vec::new();
        for r in runs {
            if let Some(row) = r.monitor.get(i) {
                evals.push(row[0]);
                if !row[col].is_nan() {
                    xs.push(row[col]);
                }
            }
        }
        if xs.is_empty() {
            continue;
        }
        xs.sort_by(f64::total_cmp);
        evals.sort_by(f64::total_cmp);
        out.push((
            quantile(&evals, 0.5),
            quantile(&xs, 0.5),
            quantile(&xs, 0.25),
            quantile(&xs, 0.75),
        ));
    }
    out
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Figure 6: three panels against evaluations, one curve per configuration
/// (median across runs, shaded first to third quartile).
pub fn figure6<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    results: &BTreeMap<String, Vec<RunResult>>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    common::draw::ensure_font().map_err(|e| anyhow::anyhow!("{e}"))?;
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let panels = root.split_evenly((1, 3));
    let max_evals = results
        .values()
        .flat_map(|rs| rs.iter().flat_map(|r| r.monitor.iter().map(|m| m[0])))
        .fold(1.0f64, f64::max);
    let specs: [(&str, usize, bool); 3] = [
        ("training fitness of the monitored best (log)", 1, true),
        ("success rate on 100 fresh mazes (%)", 3, false),
        ("time to target (steps)", 6, false),
    ];
    for (panel, (title, col, log)) in panels.iter().zip(specs) {
        let all: Vec<(String, Vec<Band>)> = results
            .iter()
            .map(|(n, rs)| {
                let mut b = bands(rs, col);
                if col == 3 {
                    for x in &mut b {
                        x.1 *= 100.0;
                        x.2 *= 100.0;
                        x.3 *= 100.0;
                    }
                }
                (n.clone(), b)
            })
            .collect();
        let ys: Vec<f64> = all
            .iter()
            .flat_map(|(_, b)| b.iter().flat_map(|x| [x.1, x.2, x.3]))
            .filter(|y| y.is_finite() && (!log || *y > 0.0))
            .collect();
        let (lo, hi) = ys
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
                (a.min(y), b.max(y))
            });
        let (lo, hi) = if ys.is_empty() { (1e-3, 1.0) } else { (lo, hi) };
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e:?}");
        if log {
            let mut chart = ChartBuilder::on(panel)
                .caption(title, ("sans-serif", 18))
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d(
                    0f64..max_evals,
                    // Whole decades, so that the log axis always has labels.
                    (10f64.powf(lo.max(1e-9).log10().floor())
                        ..10f64.powf(hi.max(1e-9).log10().ceil() + 1e-9))
                        .log_scale(),
                )
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("evaluations")
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(e)?;
            for (i, (name, b)) in all.iter().enumerate() {
                let c = PALETTE[i % PALETTE.len()];
                let band: Vec<(f64, f64)> = b
                    .iter()
                    .map(|x| (x.0, x.3.max(1e-9)))
                    .chain(b.iter().rev().map(|x| (x.0, x.2.max(1e-9))))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(band, c.mix(0.15))))
                    .map_err(e)?;
                chart
                    .draw_series(
                        b.iter()
                            .map(|x| Circle::new((x.0, x.1.max(1e-9)), 3, c.filled())),
                    )
                    .map_err(e)?;
                chart
                    .draw_series(LineSeries::new(
                        b.iter().map(|x| (x.0, x.1.max(1e-9))),
                        c.stroke_width(2),
                    ))
                    .map_err(e)?
                    .label(name.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(e)?;
        } else {
            let (lo, hi) = if col == 3 {
                (0.0, 100.0)
            } else {
                (0.0, hi.max(1.0) * 1.1)
            };
            let mut chart = ChartBuilder::on(panel)
                .caption(title, ("sans-serif", 18))
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(50)
                .build_cartesian_2d(0f64..max_evals, lo..hi)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("evaluations")
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(e)?;
            for (i, (_, b)) in all.iter().enumerate() {
                let c = PALETTE[i % PALETTE.len()];
                let band: Vec<(f64, f64)> = b
                    .iter()
                    .map(|x| (x.0, x.3))
                    .chain(b.iter().rev().map(|x| (x.0, x.2)))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(band, c.mix(0.15))))
                    .map_err(e)?;
                chart
                    .draw_series(b.iter().map(|x| Circle::new((x.0, x.1), 3, c.filled())))
                    .map_err(e)?;
                chart
                    .draw_series(LineSeries::new(
                        b.iter().map(|x| (x.0, x.1)),
                        c.stroke_width(2),
                    ))
                    .map_err(e)?;
            }
        }
    }
    root.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}

/// `runs.png`: each run's champion on each measure of
/// [`crate::compare::MEASURES`], one dot per run and a bar at the median,
/// one column per configuration (colours as in figure 6): the spread that
/// `comparisons.md` tests.
pub fn runs_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    finals: &BTreeMap<String, Vec<TestStats>>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    common::draw::ensure_font().map_err(|e| anyhow::anyhow!("{e}"))?;
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e:?}");
    let names: Vec<&String> = finals.keys().collect();
    let k = names.len() as f64;
    let panels = root.split_evenly((2, 2));
    for (panel, m) in panels.iter().zip(crate::compare::MEASURES) {
        let columns: Vec<Vec<f64>> = names
            .iter()
            .map(|n| {
                let mut v: Vec<f64> = finals[*n]
                    .iter()
                    .map(m.value)
                    .filter(|v| v.is_finite())
                    .collect();
                v.sort_by(f64::total_cmp);
                v
            })
            .collect();
        let top = if m.key == "time" {
            columns.iter().flatten().fold(1.0f64, |a, &b| a.max(b)) * 1.1
        } else {
            100.0
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{}: each run's champion", m.label),
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.5f64..k - 0.5, 0.0..top)
            .map_err(e)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .max_light_lines(1)
            .x_labels(names.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                    names[i as usize].clone()
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(e)?;
        for (i, v) in columns.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            let x = i as f64;
            // Sorted values spread across the column, so that equal ones
            // stay apart.
            let n = v.len().max(1) as f64;
            chart
                .draw_series(v.iter().enumerate().map(|(j, &y)| {
                    let dx = 0.5 * ((j as f64 + 0.5) / n - 0.5);
                    Circle::new((x + dx, y), 4, c.filled())
                }))
                .map_err(e)?;
            if !v.is_empty() {
                let med = quantile(v, 0.5);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x - 0.35, med), (x + 0.35, med)],
                        BLACK.stroke_width(2),
                    )))
                    .map_err(e)?;
            }
        }
    }
    root.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}

/// Each configuration's final tests, one per finished run (those with a
/// champion file), configurations in name order.
pub fn final_tests(results: &BTreeMap<String, Vec<RunResult>>) -> BTreeMap<String, Vec<TestStats>> {
    results
        .iter()
        .map(|(name, runs)| {
            let finals: Vec<_> = runs
                .iter()
                .filter_map(|r| r.champion.as_ref())
                .map(|c| c.final_test.clone())
                .collect();
            (name.clone(), finals)
        })
        .filter(|(_, finals)| !finals.is_empty())
        .collect()
}

/// The pairwise comparisons of every configuration in `dirs` (result
/// folders), as `write_report` makes them for one folder. An error names a
/// configuration found in two folders, a folder with no finished run, and
/// fewer than two configurations in all.
pub fn compare_dirs(dirs: &[PathBuf]) -> Result<Vec<crate::compare::Comparison>> {
    let mut all = BTreeMap::new();
    let mut from: BTreeMap<String, &PathBuf> = BTreeMap::new();
    for dir in dirs {
        let finals = final_tests(&read_results(dir)?);
        if finals.is_empty() {
            bail!(
                "{} holds no finished run (<config>/run-<k>/champion.json)",
                dir.display()
            );
        }
        for (name, tests) in finals {
            if let Some(first) = from.get(&name) {
                bail!(
                    "configuration {name} is in both {} and {}; compare folders whose configurations differ",
                    first.display(),
                    dir.display()
                );
            }
            from.insert(name.clone(), dir);
            all.insert(name, tests);
        }
    }
    if all.len() < 2 {
        bail!(
            "nothing to compare: the folders hold one configuration ({}); give folders with two or more",
            all.keys().cloned().collect::<Vec<_>>().join(", ")
        );
    }
    Ok(crate::compare::compare(&all))
}

/// Write `comparisons.md` and `comparisons.csv` of `rows` into `dir`;
/// returns the two paths.
pub fn write_comparisons(dir: &Path, rows: &[crate::compare::Comparison]) -> Result<[PathBuf; 2]> {
    let md = dir.join("comparisons.md");
    std::fs::write(&md, crate::compare::comparisons_markdown(rows))
        .with_context(|| format!("cannot write {}", md.display()))?;
    let csv = dir.join("comparisons.csv");
    std::fs::write(&csv, crate::compare::comparisons_csv(rows))
        .with_context(|| format!("cannot write {}", csv.display()))?;
    Ok([md, csv])
}

/// Write the report of `dir`: `table1.md`, `table1.csv`; with two or more
/// configurations `comparisons.md`, `comparisons.csv` (their pairwise
/// tests, [`crate::compare`]) and `runs.png` ([`runs_figure`]);
/// `figure6.png`, `figure6.svg`, and `trajectories-<config>.png` of each
/// configuration's best champion. Returns the files written.
pub fn write_report(dir: &Path) -> Result<Vec<PathBuf>> {
    let results = read_results(dir)?;
    if results.is_empty() {
        bail!(
            "{} holds no run folders (<config>/run-<k>/monitor.csv)",
            dir.display()
        );
    }
    let mut written = Vec::new();
    let finals = final_tests(&results);
    let rows = table1_rows(&finals);
    let md = dir.join("table1.md");
    std::fs::write(&md, table1_markdown(&rows))?;
    written.push(md);
    let csv = dir.join("table1.csv");
    std::fs::write(&csv, table1_csv(&rows))?;
    written.push(csv);
    if finals.len() >= 2 {
        written.extend(write_comparisons(dir, &crate::compare::compare(&finals))?);
        let png = dir.join("runs.png");
        runs_figure(
            BitMapBackend::new(&png, (1400, 900)).into_drawing_area(),
            &finals,
        )?;
        written.push(png);
    }
    let png = dir.join("figure6.png");
    figure6(
        BitMapBackend::new(&png, (1800, 520)).into_drawing_area(),
        &results,
    )?;
    written.push(png);
    let svg = dir.join("figure6.svg");
    figure6(
        SVGBackend::new(&svg, (1800, 520)).into_drawing_area(),
        &results,
    )?;
    written.push(svg);
    for (name, runs) in &results {
        let best = runs
            .iter()
            .filter_map(|r| r.champion.as_ref().map(|c| (r, c)))
            .max_by(|a, b| {
                let (x, y) = (&a.1.final_test, &b.1.final_test);
                x.success
                    .total_cmp(&y.success)
                    .then(y.fitness.total_cmp(&x.fitness))
            });
        if let Some((run, _)) = best {
            let out = dir.join(format!("trajectories-{name}.png"));
            let fixed = name.contains("fixed");
            replay(&run.dir.join("champion.json"), 4, fixed, 7, 0, &out)?;
            written.push(out);
            if name.starts_with("mlp") {
                let other = dir.join(format!(
                    "trajectories-{name}-{}.png",
                    if fixed { "stochastic" } else { "fixed" }
                ));
                replay(&run.dir.join("champion.json"), 4, !fixed, 7, 0, &other)?;
                written.push(other);
            }
        }
    }
    Ok(written)
}

/// Draw a champion's trajectories in `mazes` fresh mazes (or the fixed maze)
/// to `out` (PNG, or SVG for an `.svg` name), one panel per maze.
pub fn replay(
    champion: &Path,
    mazes: u32,
    fixed: bool,
    seed: u64,
    test: u32,
    out: &Path,
) -> Result<Option<String>> {
    use common::draw::{Layer, Panel};
    use common::epoch::{run_epoch, PreparedEpoch, Trajectory};
    let bytes =
        std::fs::read(champion).with_context(|| format!("cannot read {}", champion.display()))?;
    let ch: ChampionFile = serde_json::from_slice(&bytes)
        .with_context(|| format!("{} is not a champion.json", champion.display()))?;
    let mut spec = ch.experiment.clone();
    spec.maze.kind = if fixed {
        common::spec::MazeKind::Fixed
    } else {
        common::spec::MazeKind::Stochastic
    };
    // The reservoir depends on the run's seed only, not on the maze kind.
    let experiment = common::experiment::Experiment::new(spec.clone(), ch.run_seed)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut controller =
        common::controller::build(&spec.controller, experiment.context(), &ch.champion.genome)
            .map_err(|e| anyhow::anyhow!("{}: the champion's genome: {e}", champion.display()))?;
    let n = if fixed {
        1
    } else {
        mazes.clamp(1, 64) as usize
    };
    let descs = common::epoch::epochs(&spec, seed, "replay", 0, n);
    let mut runs = Vec::new();
    for (k, d) in descs.iter().enumerate() {
        let prepared = PreparedEpoch::new(&spec, d, k).map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut tr = Trajectory::default();
        let outcome = run_epoch(&spec, &prepared, controller.as_mut(), Some(&mut tr));
        runs.push((prepared, tr, outcome));
    }
    let panels: Vec<Panel> = runs
        .iter()
        .map(|(p, tr, o)| {
            let what = match (o.reached_at, o.collided_at) {
                (Some(t), _) if o.stayed => format!("reached at t = {t}, stayed"),
                (Some(t), _) => format!("reached at t = {t}, left again"),
                (None, Some(t)) => format!("collided at t = {t}"),
                (None, None) => "did not reach".to_string(),
            };
            let title = format!(
                "{} run {} in {}: d = {:.2} u, d' = {:.2} u",
                ch.config,
                ch.run,
                if fixed {
                    "the fixed maze"
                } else {
                    "a fresh maze"
                },
                p.desc.d,
                p.desc.d_prime
            );
            Panel {
                layers: vec![Layer {
                    trajectory: tr,
                    label: what,
                    collided_at: o.collided_at,
                }],
                ..Panel::new(&p.maze, title, spec.robot.radius, spec.sensors.range)
            }
        })
        .collect();
    common::draw::save(out, &panels, 1400)
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", out.display()))?;
    if test == 0 {
        return Ok(None);
    }
    let descs = common::epoch::epochs(&spec, seed, "replay-test", 0, test as usize);
    let eval = common::eval::evaluate_batch(
        &experiment,
        &descs,
        std::slice::from_ref(&ch.champion.genome),
    )
    .map_err(|e| anyhow::anyhow!("testing the champion: {e}"))?
    .remove(0);
    let t = TestStats::from_outcomes(&eval.outcomes, eval.fitness);
    Ok(Some(format!(
        "test on {test} fresh {} mazes (seed {seed}): success {:.1}%, stay {:.1}%, direct {:.1}%, time to target {}, fitness {:.4}",
        if fixed { "fixed" } else { "stochastic" },
        100.0 * t.success,
        100.0 * t.stay,
        100.0 * t.direct,
        crate::progress::steps(t.time_mean),
        t.fitness
    )))
}
