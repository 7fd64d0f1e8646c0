//! The oracle in 3 random stochastic mazes and in the fixed maze, beside a
//! random (unevolved) ESN, drawn to one picture:
//! `cargo run --release -p common --features draw --example draw -- --out maze.png`
//! (`.png` or `.svg`; also `--seed <u64>`, `--width <px>`, `--rays-every <steps>`,
//! `--view x0,x1,y0,y1` to zoom on a window in metres).

use std::path::PathBuf;

use anyhow::{bail, Context};
use common::controller::{build, Controller};
use common::draw::{self, Layer, Panel};
use common::epoch::{epochs, run_epoch, EpochOutcome, PreparedEpoch, Trajectory};
use common::maze::Rect;
use common::oracle::Oracle;
use common::seeds::{rng, uniform};
use common::spec::MazeKind;
use common::{Experiment, ExperimentSpec, Genome};

fn main() -> anyhow::Result<()> {
    let (mut out, mut seed, mut width, mut rays_every) =
        (PathBuf::from("maze.png"), 1u64, 1600u32, 25usize);
    let mut view = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--out" => out = PathBuf::from(value()?),
            "--seed" => seed = value()?.parse().context("--seed")?,
            "--width" => width = value()?.parse().context("--width")?,
            "--rays-every" => rays_every = value()?.parse().context("--rays-every")?,
            "--view" => {
                let v: Vec<f64> = value()?
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .context("--view x0,x1,y0,y1 (metres)")?;
                let [x0, x1, y0, y1] = v[..] else {
                    bail!("--view needs 4 numbers x0,x1,y0,y1, got {}", v.len())
                };
                if !(x0 < x1 && y0 < y1) {
                    bail!("--view needs x0 < x1 and y0 < y1");
                }
                view = Some(Rect { x0, x1, y0, y1 });
            }
            other => bail!("unknown argument {other:?} (expected --out, --seed, --width, --rays-every, --view)"),
        }
    }
    if rays_every == 0 {
        bail!("--rays-every must be at least 1");
    }

    let stochastic = ExperimentSpec::default();
    let mut fixed = ExperimentSpec::default();
    fixed.maze.kind = MazeKind::Fixed;

    // (spec, epoch) for the four panels: 3 random mazes, then the fixed one.
    let mut cases: Vec<(ExperimentSpec, PreparedEpoch, String)> = Vec::new();
    for (k, e) in epochs(&stochastic, seed, "draw", 0, 3).iter().enumerate() {
        let p = PreparedEpoch::new(&stochastic, e, k)?;
        let title = format!(
            "stochastic maze {}: d = {:.2} u, d' = {:.2} u",
            k + 1,
            e.d,
            e.d_prime
        );
        cases.push((stochastic.clone(), p, title));
    }
    let e = epochs(&fixed, seed, "draw", 0, 1)[0];
    let p = PreparedEpoch::new(&fixed, &e, 0)?;
    cases.push((
        fixed.clone(),
        p,
        format!(
            "fixed maze: d = {} u, d' = {} u, east end closed",
            e.d, e.d_prime
        ),
    ));

    // A random ESN readout, the same for every panel.
    let exp = Experiment::new(stochastic.clone(), seed)?;
    let n = exp
        .spec()
        .controller
        .genome_len()
        .context("the default controller has a dense genome")?;
    let mut r = rng(seed, "draw-genome", 0, 0);
    let genome = Genome::Dense((0..n).map(|_| uniform(&mut r, -1.0, 1.0)).collect());
    let mut esn = build(&exp.spec().controller, exp.context(), &genome)?;

    let mut runs: Vec<[(Trajectory, EpochOutcome); 2]> = Vec::new();
    for (spec, epoch, _) in &cases {
        let mut oracle = Oracle::new(spec);
        let a = record(spec, epoch, &mut oracle);
        let b = record(spec, epoch, esn.as_mut());
        runs.push([a, b]);
    }

    let panels: Vec<Panel> = cases
        .iter()
        .zip(&runs)
        .map(|((spec, epoch, title), [(ta, oa), (tb, ob)])| {
            let summary = |o: &EpochOutcome| match (o.reached_at, o.collided_at) {
                (Some(t), _) => format!("reached at t = {t}"),
                (None, Some(t)) => format!("collided at t = {t}"),
                (None, None) => "did not reach".to_string(),
            };
            let steps = ta.poses.len().max(tb.poses.len());
            Panel {
                layers: vec![
                    Layer {
                        trajectory: ta,
                        label: format!("oracle: {}", summary(oa)),
                        collided_at: oa.collided_at,
                    },
                    Layer {
                        trajectory: tb,
                        label: format!("random ESN-100: {}", summary(ob)),
                        collided_at: ob.collided_at,
                    },
                ],
                rays_at: (0..steps).step_by(rays_every).collect(),
                view,
                ..Panel::new(
                    &epoch.maze,
                    title.clone(),
                    spec.robot.radius,
                    spec.sensors.range,
                )
            }
        })
        .collect();
    draw::save(&out, &panels, width)?;
    for ((_, _, title), [(_, oa), (_, ob)]) in cases.iter().zip(&runs) {
        println!("{title}: oracle {oa:?}; random esn {ob:?}");
    }
    println!("wrote {}", out.display());
    Ok(())
}

fn record(
    spec: &ExperimentSpec,
    epoch: &PreparedEpoch,
    c: &mut dyn Controller,
) -> (Trajectory, EpochOutcome) {
    let mut tr = Trajectory::default();
    let out = run_epoch(spec, epoch, c, Some(&mut tr));
    (tr, out)
}
