//! `nao-kick kick`: run a kick on the simulated robot.

use anyhow::{bail, Context, Result};
use nao_kick_sim::io::write_atomic;
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::bezier::BezierKick;
use nao_kick_sim::motion::dmp_kick::{DmpKick, KickContext};
use nao_kick_sim::motion::kick_engine::{KickSettings, KickTrajectory};
use nao_kick_sim::motion::kick_run::{run_kick, KickOutcome};
use nao_kick_sim::motion::DmpSettings;
use nao_kick_sim::{World, WorldConfig};
use rand::{Rng, SeedableRng};
use serde_json::json;
use std::fmt::Write as _;
use std::path::PathBuf;

/// The shipped kick of the simulated robot.
pub const DEFAULT_SIM_KICK: &str = include_str!("../configs/kicks/sim_forward.toml");

/// Options of `kick`.
pub struct KickArgs {
    pub kick: Option<PathBuf>,
    pub leg: String,
    pub trials: usize,
    pub seed: u64,
    pub no_balance: bool,
    pub dmp: bool,
    pub context: KickContext,
    pub out: PathBuf,
    /// The motor model the shadow estimator compares (the global `--model` file's motors).
    pub motors: Option<
        std::collections::BTreeMap<nao_kick_sim::Joint, nao_kick_sim::motor::model::MotorParams>,
    >,
}

/// Parses `--ball-offset-mm X,Y` and `--speed` into a kick context (checked).
pub fn parse_context(ball_offset_mm: Option<&str>, speed: f64) -> Result<KickContext> {
    let mut c = KickContext {
        speed,
        ..KickContext::default()
    };
    if let Some(text) = ball_offset_mm {
        let v: Vec<f64> = text
            .split(',')
            .map(|x| {
                x.trim()
                    .parse::<f64>()
                    .with_context(|| format!("--ball-offset-mm: `{x}` is not a number"))
            })
            .collect::<Result<_>>()?;
        if v.len() != 2 {
            bail!(
                "--ball-offset-mm takes X,Y (two numbers, mm), got {} values",
                v.len()
            );
        }
        c.ball_offset_m = [v[0] * 1e-3, v[1] * 1e-3];
    }
    c.validate().context("--ball-offset-mm / --speed")?;
    Ok(c)
}

/// The DMP settings used to imitate a hand-crafted kick (30 weights from the start to the end of
/// the strike, as the kick environment uses).
pub fn kick_dmp_settings() -> DmpSettings {
    DmpSettings {
        n_weights: 30,
        final_phase: 0.1,
        ..DmpSettings::default()
    }
}

/// Loads a kick file: a Bézier kick (`[[phase]]` tables) or a DMP kick (`[dmp]`).
pub fn load_kick(
    path: Option<&std::path::Path>,
    as_dmp: bool,
    context: KickContext,
) -> Result<Box<dyn KickTrajectory>> {
    let text = match path {
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
        None => DEFAULT_SIM_KICK.to_string(),
    };
    let name = path.map_or(
        "<embedded configs/kicks/sim_forward.toml>".to_string(),
        |p| p.display().to_string(),
    );
    if text.contains("[dmp") {
        let p = path.expect("the embedded kick is a Bézier kick");
        return Ok(Box::new(DmpKick::from_file_with_context(p, context)?));
    }
    let bez = BezierKick::from_toml_str(&text, &name)?;
    if as_dmp {
        let k = DmpKick::imitate(&bez, &kick_dmp_settings())?;
        Ok(Box::new(DmpKick::with_context(k.file, context)?))
    } else if context != KickContext::default() {
        bail!("{name} is a Bézier kick: contexts (--ball-offset-mm, --speed) adapt DMP kicks; add --dmp or pass a DMP kick file")
    } else {
        Ok(Box::new(bez))
    }
}

/// Trial `t` of a kick series: resets the world (seed `t`) and places the ball ±1 cm at random
/// (uniform, from `rng`) around its nominal place plus the context's offset, mirrored for a left
/// kick. Returns the random offset (dx, dy), m.
pub fn place_trial(
    world: &mut World,
    t: usize,
    rng: &mut rand_chacha::ChaCha8Rng,
    side: Side,
    context: &KickContext,
) -> Result<(f64, f64)> {
    world.reset(t as u64);
    let (dx, dy): (f64, f64) = (rng.random_range(-0.01..0.01), rng.random_range(-0.01..0.01));
    let (ox, oy) = (context.ball_offset_m[0], context.ball_offset_m[1]);
    let mut p = world.ball_start() + nalgebra::Vector3::new(dx + ox, dy + oy, 0.0);
    if side == Side::Left {
        p.y = -p.y;
    }
    world.set_ball(p, nalgebra::Vector3::zeros(), false)?;
    Ok((dx, dy))
}

/// RMS over the trials of the shadow motor model's angle error per leg joint, degrees (the
/// joints where the model departs from the simulated motors; empty without shadow estimators).
fn model_angle_rms_deg(outcomes: &[KickOutcome]) -> serde_json::Map<String, serde_json::Value> {
    let mut sum: std::collections::BTreeMap<&str, (f64, usize)> = Default::default();
    for o in outcomes {
        for (j, v) in &o.model_angle_rms_rad {
            if v.is_finite() {
                let e = sum.entry(j.as_str()).or_default();
                e.0 += v * v;
                e.1 += 1;
            }
        }
    }
    sum.into_iter()
        .map(|(j, (s, n))| (j.to_string(), json!((s / n as f64).sqrt().to_degrees())))
        .collect()
}

/// Parses `--leg`.
pub fn parse_leg(leg: &str) -> Result<Side> {
    match leg {
        "right" => Ok(Side::Right),
        "left" => Ok(Side::Left),
        other => bail!("--leg must be left or right, got `{other}`"),
    }
}

/// Runs `trials` kicks with the ball placed ±1 cm at random (seeded) and writes the results.
pub fn run(a: KickArgs, cfg: &WorldConfig) -> Result<()> {
    let side = parse_leg(&a.leg)?;
    if a.trials == 0 {
        bail!("--trials must be ≥ 1");
    }
    let kick = load_kick(a.kick.as_deref(), a.dmp, a.context)?;
    let mut world = World::new(cfg)?;
    let kin = Kinematics::new(world.description())?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut rows = String::from("trial,ball_dx_m,ball_dy_m,fell,hit,distance_m,direction_deg,max_zmp_outside_m,max_torso_tilt_deg,ball_speed_m_s,min_zmp_margin_m,zmp_est_rms_model_m,zmp_est_rms_measured_m,com_est_rms_model_m,com_est_rms_measured_m\n");
    let mut outcomes: Vec<KickOutcome> = Vec::new();
    let mut base = KickSettings::for_world(cfg);
    if cfg.estimator.balance_with_motor_model {
        if let Some(m) = &a.motors {
            // a model file's motors drive the balancing estimate too
            base.motors = m.clone();
        }
    }
    for t in 0..a.trials {
        let (dx, dy) = place_trial(&mut world, t, &mut rng, side, &a.context)?;
        let settings = KickSettings {
            balance: !a.no_balance,
            compare_estimators: true,
            compare_motors: a.motors.clone().unwrap_or_default(),
            ..base.clone()
        };
        let mut trace = String::new();
        let o = run_kick(
            &mut world,
            &kin,
            kick.as_ref(),
            side,
            settings,
            10.0,
            if t == 0 { Some(&mut trace) } else { None },
        )?;
        if t == 0 {
            write_atomic(&a.out.join("trace.csv"), trace.as_bytes())?;
            plot_trace(&trace, side, &a.out.join("kick.svg"))?;
        }
        let _ = writeln!(
            rows,
            "{t},{dx},{dy},{},{},{},{},{},{},{},{},{},{},{},{}",
            o.fell.is_some(),
            o.hit,
            o.distance_m,
            o.direction_deg,
            o.max_zmp_outside_m,
            o.max_torso_tilt_deg,
            o.ball_speed_m_s,
            o.min_zmp_margin_m,
            o.zmp_estimate_rms_model_m,
            o.zmp_estimate_rms_measured_m,
            o.com_estimate_rms_m[0],
            o.com_estimate_rms_m[1]
        );
        eprintln!(
            "trial {t}: fell {:?}, hit {}, {:.2} m at {:.1}°, ZMP outside {:.1} mm, tilt {:.1}°",
            o.fell,
            o.hit,
            o.distance_m,
            o.direction_deg,
            o.max_zmp_outside_m * 1e3,
            o.max_torso_tilt_deg
        );
        outcomes.push(o);
    }
    let n = outcomes.len() as f64;
    let falls = outcomes.iter().filter(|o| o.fell.is_some()).count();
    // means over the trials that have single-support samples (a fall can leave none)
    let mean = |f: &dyn Fn(&KickOutcome) -> f64| {
        let v: Vec<f64> = outcomes.iter().map(f).filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            serde_json::Value::Null
        } else {
            json!(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    let summary = json!({
        "trials": a.trials,
        "falls": falls,
        "hits": outcomes.iter().filter(|o| o.hit).count(),
        "mean_distance_m": outcomes.iter().map(|o| o.distance_m).sum::<f64>() / n,
        "max_zmp_outside_m": outcomes.iter().map(|o| o.max_zmp_outside_m).fold(0.0, f64::max),
        "min_zmp_margin_m": outcomes.iter().map(|o| o.min_zmp_margin_m).filter(|m| m.is_finite()).fold(f64::INFINITY, f64::min),
        "max_torso_tilt_deg": outcomes.iter().map(|o| o.max_torso_tilt_deg).fold(0.0, f64::max),
        "zmp_estimate_rms_model_m": mean(&|o: &KickOutcome| o.zmp_estimate_rms_model_m),
        "zmp_estimate_rms_measured_m": mean(&|o: &KickOutcome| o.zmp_estimate_rms_measured_m),
        "com_estimate_rms_model_m": mean(&|o: &KickOutcome| o.com_estimate_rms_m[0]),
        "com_estimate_rms_measured_m": mean(&|o: &KickOutcome| o.com_estimate_rms_m[1]),
        "zmp_estimate_rms_whole_body_model_m": mean(&|o: &KickOutcome| o.zmp_estimate_rms_whole_body_m[0]),
        "zmp_estimate_rms_whole_body_measured_m": mean(&|o: &KickOutcome| o.zmp_estimate_rms_whole_body_m[1]),
        "model_angle_rms_deg": model_angle_rms_deg(&outcomes),
        "balance": !a.no_balance,
        "dmp": a.dmp,
        "leg": a.leg,
        "context": a.context,
        "seed": a.seed,
    });
    write_atomic(&a.out.join("trials.csv"), rows.as_bytes())?;
    write_atomic(
        &a.out.join("summary.json"),
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// The first kick's ZMP path over the support sole (left) and the kick foot's path (right).
fn plot_trace(trace: &str, side: Side, path: &std::path::Path) -> Result<()> {
    use plotters::prelude::*;
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let get = |r: &Vec<f64>, name: &str| {
        col(name)
            .and_then(|i| r.get(i).copied())
            .unwrap_or(f64::NAN)
    };
    // reference and estimate are in the support ankle frame; the sole box centre is 25 mm ahead and
    // 5.6 mm outward of it
    let out_y = if side == Side::Right { 0.0056 } else { -0.0056 };
    let mm = |x: f64| x * 1e3;
    let reference: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| {
            (
                mm(get(r, "zmp_ref_y") - out_y),
                mm(get(r, "zmp_ref_x") - 0.025),
            )
        })
        .collect();
    let truth: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| get(r, "zmp_true_x").is_finite())
        .map(|r| (mm(get(r, "zmp_true_y")), mm(get(r, "zmp_true_x"))))
        .collect();
    let foot: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (mm(get(r, "kick_foot_x")), mm(get(r, "kick_foot_z"))))
        .collect();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1100, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(550);
        let mut c = ChartBuilder::on(&left)
            .caption("ZMP over the support sole (sole frame)", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(-120.0..120.0, -100.0..120.0)?;
        c.configure_mesh()
            .x_desc("y [mm]")
            .y_desc("x [mm]")
            .draw()?;
        c.draw_series(std::iter::once(Rectangle::new(
            [(-44.4, -75.0), (44.4, 75.0)],
            BLACK.stroke_width(2),
        )))?
        .label("support sole")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(2)));
        c.draw_series(
            truth
                .iter()
                .map(|p| Circle::new(*p, 1, RED.mix(0.5).filled())),
        )?
        .label("true ZMP (contact forces)")
        .legend(|(x, y)| Circle::new((x + 9, y), 3, RED.filled()));
        c.draw_series(LineSeries::new(
            reference.iter().copied(),
            BLUE.stroke_width(2),
        ))?
        .label("reference ZMP")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
        c.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        let mut f = ChartBuilder::on(&right)
            .caption("kick foot path (support-foot frame)", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(-100.0..150.0, -5.0..60.0)?;
        f.configure_mesh()
            .x_desc("x [mm]")
            .y_desc("z of the ankle above its start [mm]")
            .draw()?;
        f.draw_series(LineSeries::new(
            foot.iter().map(|(x, z)| (*x - foot[0].0, *z - foot[0].1)),
            GREEN.stroke_width(2),
        ))?;
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}
