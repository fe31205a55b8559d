//! `nao-kick dmp imitate` and `nao-kick plot-dmp`.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use nao_kick_sim::io::write_atomic;
use nao_kick_sim::motion::demo_io::read_demo_csv;
use nao_kick_sim::motion::{DerivativeSource, Dmp, DmpSettings, Integrator};
use plotters::prelude::*;
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// DMP tools.
#[derive(Subcommand)]
pub enum DmpCommand {
    /// Learn DMP weights from a demonstration and write the rollout.
    Imitate(ImitateArgs),
}

/// Options of `dmp imitate`.
#[derive(Args)]
pub struct ImitateArgs {
    /// Demonstration CSV: t,x,y,z[,vx,vy,vz,ax,ay,az].
    #[arg(long)]
    demo: PathBuf,
    /// Basis functions per dimension.
    #[arg(long, default_value_t = 35)]
    weights: usize,
    /// Basis overlap.
    #[arg(long, default_value_t = 0.15)]
    overlap: f64,
    /// Phase value at the end of the movement.
    #[arg(long, default_value_t = 0.1)]
    final_phase: f64,
    /// Control cycle, s.
    #[arg(long, default_value_t = 0.01)]
    dt: f64,
    /// Integration substeps per cycle.
    #[arg(long, default_value_t = 4)]
    substeps: usize,
    /// Integrator: euler or rk4.
    #[arg(long, default_value = "euler")]
    integrator: String,
    /// Ridge coefficient; without it, per-basis locally weighted regression.
    #[arg(long)]
    ridge: Option<f64>,
    /// Which derivative columns of the demo to use: given, from-velocity (accelerations by
    /// differences of the given velocities) or from-position (both by differences).
    #[arg(long, default_value = "given")]
    derivatives: String,
    /// Goal velocity for the rollout, VX,VY,VZ (demo units).
    #[arg(long, value_delimiter = ',', num_args = 1)]
    goal_velocity: Option<Vec<f64>>,
    /// Goal position for the rollout, X,Y,Z (demo units).
    #[arg(long, value_delimiter = ',', num_args = 1)]
    goal: Option<Vec<f64>>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

fn integrator(name: &str) -> Result<Integrator> {
    Ok(match name {
        "euler" => Integrator::Euler,
        "rk4" => Integrator::Rk4,
        other => bail!("--integrator must be euler or rk4, got `{other}`"),
    })
}

/// Runs a DMP subcommand.
pub fn run(cmd: DmpCommand) -> Result<()> {
    match cmd {
        DmpCommand::Imitate(a) => imitate(a),
    }
}

fn imitate(a: ImitateArgs) -> Result<()> {
    let source: DerivativeSource = a.derivatives.parse().context("--derivatives")?;
    let demo = read_demo_csv(&a.demo)?.with_derivatives(source);
    let settings = DmpSettings {
        n_weights: a.weights,
        overlap: a.overlap,
        final_phase: a.final_phase,
        dt_s: a.dt,
        substeps: a.substeps,
        integrator: integrator(&a.integrator)?,
        ridge: a.ridge,
        ..DmpSettings::default()
    };
    let dmp = Dmp::imitate(&demo, &settings)
        .with_context(|| format!("imitating {}", a.demo.display()))?;
    let mut exec = dmp.start();
    if let Some(g) = &a.goal {
        exec.set_goal(g).context("--goal")?;
    }
    if let Some(gd) = &a.goal_velocity {
        exec.set_goal_velocity(gd).context("--goal-velocity")?;
    }
    // sample at the demo's times: integrate cycle by cycle, then interpolate linearly
    let t0 = demo.t[0];
    let end = demo.t[demo.t.len() - 1] - t0;
    let samples = dmp.rollout(&mut exec, end + a.dt);
    let mut csv = String::from("t,x,y,z,vx,vy,vz\n");
    for &t in &demo.t {
        let rel = t - t0;
        let i = ((rel / a.dt).floor() as usize).min(samples.len() - 2);
        let (ta, ya, va) = &samples[i];
        let (tb, yb, vb) = &samples[i + 1];
        let w = ((rel - ta) / (tb - ta)).clamp(0.0, 1.0);
        let lerp = |p: &[f64], q: &[f64], k: usize| p[k] + w * (q[k] - p[k]);
        let _ = writeln!(
            csv,
            "{t},{},{},{},{},{},{}",
            lerp(ya, yb, 0),
            lerp(ya, yb, 1),
            lerp(ya, yb, 2),
            lerp(va, vb, 0),
            lerp(va, vb, 1),
            lerp(va, vb, 2)
        );
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    write_atomic(&a.out.join("rollout.csv"), csv.as_bytes())?;
    let weights = json!({
        "settings": dmp.settings,
        "alpha_s": dmp.settings.alpha_s(),
        "beta_z": dmp.settings.beta(),
        "tau_s": dmp.tau,
        "centres": dmp.basis.centres,
        "widths": dmp.basis.widths,
        "weights": dmp.weights,
        "start": {"y": dmp.y0, "yd": dmp.yd0, "ydd": dmp.ydd0},
        "goal": {"y": dmp.goal, "yd": dmp.goal_velocity},
        "demo": a.demo.display().to_string(),
    });
    write_atomic(
        &a.out.join("weights.json"),
        (serde_json::to_string_pretty(&weights)? + "\n").as_bytes(),
    )?;
    println!(
        "{} weights per dimension, τ = {:.3} s -> {}",
        dmp.settings.n_weights,
        dmp.tau,
        a.out.display()
    );
    Ok(())
}

type Series = Vec<(String, Vec<(f64, f64)>)>;

fn line_chart(path: &Path, title: &str, xlabel: &str, ylabel: &str, series: &Series) -> Result<()> {
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (_, pts) in series {
        for (x, y) in pts {
            xmin = xmin.min(*x);
            xmax = xmax.max(*x);
            ymin = ymin.min(*y);
            ymax = ymax.max(*y);
        }
    }
    let pad = 0.05 * (ymax - ymin).max(1e-9);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 480)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(xmin..xmax, (ymin - pad)..(ymax + pad))?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .draw()?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}

/// Writes the paper's Fig. 4 (goal moved; temporal scaling) and Fig. 5 (new goal velocity without
/// and with A) for the 2015 demonstration, x over time.
pub fn plot_dmp(demo_path: &Path, out: &Path) -> Result<()> {
    let demo = read_demo_csv(demo_path)?;
    let dmp = Dmp::imitate(
        &demo,
        &DmpSettings {
            final_phase: 0.1,
            ..DmpSettings::default()
        },
    )?;
    std::fs::create_dir_all(out)?;
    let x_of = |r: &[(f64, Vec<f64>, Vec<f64>)]| -> Vec<(f64, f64)> {
        r.iter().map(|s| (s.0, s.1[0])).collect()
    };
    let demo_x: Vec<(f64, f64)> = demo
        .t
        .iter()
        .zip(&demo.y)
        .map(|(t, y)| (*t, y[0]))
        .collect();
    // Fig. 4a: goal position moved, before the start and during execution
    let mut series: Series = vec![("demonstration".into(), demo_x.clone())];
    let mut e = dmp.start();
    series.push((
        "DMP, demonstrated goal".into(),
        x_of(&dmp.rollout(&mut e, dmp.tau)),
    ));
    let mut e = dmp.start();
    e.set_goal(&[dmp.goal[0] + 60.0, dmp.goal[1], dmp.goal[2]])?;
    series.push((
        "goal +60 mm from the start".into(),
        x_of(&dmp.rollout(&mut e, dmp.tau)),
    ));
    let mut e = dmp.start();
    let mut r = vec![(0.0, e.y.clone(), e.velocity())];
    for i in 0..96 {
        if i == 48 {
            e.set_goal(&[dmp.goal[0] + 60.0, dmp.goal[1], dmp.goal[2]])?;
        }
        e.step();
        r.push((e.time(), e.y.clone(), e.velocity()));
    }
    series.push(("goal +60 mm at t = 0.48 s".into(), x_of(&r)));
    line_chart(
        &out.join("fig4a_goal_change.svg"),
        "Fig. 4a: changing the goal position",
        "t [s]",
        "x [mm]",
        &series,
    )?;
    // Fig. 4b: temporal scaling
    let mut series: Series = Vec::new();
    for k in [0.5, 1.0, 2.0] {
        let mut e = dmp.scaled_start(k)?;
        series.push((format!("τ × {k}"), x_of(&dmp.rollout(&mut e, k * dmp.tau))));
    }
    line_chart(
        &out.join("fig4b_temporal_scaling.svg"),
        "Fig. 4b: temporal scaling",
        "t [s]",
        "x [mm]",
        &series,
    )?;
    // Fig. 5: new goal velocity without and with A
    for (name, use_a) in [
        ("fig5a_goal_velocity_without_A.svg", false),
        ("fig5b_goal_velocity_with_A.svg", true),
    ] {
        let mut series: Series = Vec::new();
        for f in [0.0, 0.5, 1.0, 1.5] {
            let gx = f * dmp.goal_velocity[0];
            let mut e = dmp.start();
            e.set_goal_velocity(&[gx, dmp.goal_velocity[1], dmp.goal_velocity[2]])?;
            if !use_a {
                e.set_a_scale(&[1.0; 3])?;
            }
            series.push((
                format!("ġx = {gx:.0} mm/s"),
                x_of(&dmp.rollout(&mut e, dmp.tau)),
            ));
        }
        let title = if use_a {
            "Fig. 5b: new goal velocity, forcing term scaled by A"
        } else {
            "Fig. 5a: new goal velocity, no scaling"
        };
        line_chart(&out.join(name), title, "t [s]", "x [mm]", &series)?;
    }
    println!("wrote Fig. 4a/4b and 5a/5b SVGs -> {}", out.display());
    Ok(())
}
