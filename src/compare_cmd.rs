//! `nao-kick compare`: the paper's evaluation (Section 5, Tables 3–4, Figs. 6–7) on the simulated
//! robot — the hand-crafted Bézier kick, its DMP imitation and the kicks learned by CMA-ES and
//! PI^BB, 30 kicks each under seeded variation (ball ±1 cm, servo spread, sensor noise), with
//! Royston's H test on the ball rest positions.

use crate::kick_cmd::{kick_dmp_settings, DEFAULT_SIM_KICK};
use crate::stats;
use anyhow::{bail, Context, Result};
use nao_kick_optim::seed::evaluation_seed;
use nao_kick_sim::io::write_atomic;
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::bezier::BezierKick;
use nao_kick_sim::motion::dmp_kick::{DmpKick, DmpKickFile, KickContext};
use nao_kick_sim::motion::kick_engine::{KickSettings, KickTrajectory};
use nao_kick_sim::motion::kick_run::run_kick;
use nao_kick_sim::{World, WorldConfig};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The shipped experiment.
pub const DEFAULT_EXPERIMENT: &str = include_str!("../configs/experiments/paper.toml");
/// The job files the embedded experiment names (`../jobs/<file>` from its folder), embedded too,
/// so that `compare` without `--config` runs from a binary moved away from the source tree.
const DEFAULT_JOBS: [(&str, &str); 2] = [
    ("cmaes_kick.toml", crate::optimize_cmd::DEFAULT_JOB),
    (
        "pibb_kick.toml",
        include_str!("../configs/jobs/pibb_kick.toml"),
    ),
];

/// Writes the embedded job files into `out/configs/jobs/` and returns the folder the embedded
/// experiment's relative job paths start from (`out/configs/experiments`).
fn embedded_base(out: &Path) -> Result<PathBuf> {
    let configs = out.join("configs");
    let base = configs.join("experiments");
    let jobs = configs.join("jobs");
    for d in [&base, &jobs] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    for (file, text) in DEFAULT_JOBS {
        write_atomic(&jobs.join(file), text.as_bytes())?;
    }
    Ok(base)
}

/// One kick of the comparison.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KickEntry {
    /// Name in the tables.
    pub name: String,
    /// `bezier` (a Bézier kick file), `imitation` (the DMP imitation of a Bézier kick file),
    /// `dmp` (a DMP kick file) or `learned` (the best kick of an optimisation job).
    pub kind: String,
    /// The kick file (`bezier`, `imitation`, `dmp`); the shipped kick when absent.
    #[serde(default)]
    pub file: Option<PathBuf>,
    /// The job file (`learned`); run unless `DIR/jobs/<name>/best_kick.toml` exists.
    #[serde(default)]
    pub job: Option<PathBuf>,
}

/// One generalisation setting of Table 4.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setting {
    /// Name in the table.
    pub name: String,
    /// Kicking leg.
    pub leg: String,
    /// The context (ball offset for a right-foot kick, mirrored for the left; speed).
    pub ball_offset_m: [f64; 2],
    /// Kick speed factor.
    pub speed: f64,
}

/// An experiment file (`configs/experiments/*.toml`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Seed of all variation.
    pub seed: u64,
    /// Kicks per kick and leg / setting.
    pub trials: usize,
    /// Threads.
    pub threads: usize,
    /// Ball placement noise, m (uniform ±).
    pub ball_noise_m: f64,
    /// Servo kp/kd spread (uniform 1 ± spread, per leg joint and trial).
    pub motor_spread: f64,
    /// Joint-angle sensor noise, rad (standard deviation).
    pub joint_noise_rad: f64,
    /// IMU angle noise, rad, and gyro noise, rad/s (standard deviations).
    pub imu_noise: f64,
    /// Significance level of Royston's test.
    pub alpha: f64,
    /// Table 3's kicks.
    #[serde(rename = "kick")]
    pub kicks: Vec<KickEntry>,
    /// Table 4's DMP kicks (names from `kick`).
    pub generalise: Vec<String>,
    /// Table 4's settings.
    #[serde(rename = "setting")]
    pub settings: Vec<Setting>,
}

impl Experiment {
    /// Reads and checks an experiment; relative paths are taken from the file's folder.
    pub fn parse(text: &str, name: &str, base: &Path) -> Result<Experiment> {
        let mut e: Experiment =
            toml::from_str(text).map_err(|err| anyhow::anyhow!("{name}: {err}"))?;
        let bad = |field: &str, why: String| anyhow::anyhow!("{name}: field `{field}`: {why}");
        if e.trials == 0 {
            return Err(bad("trials", "must be ≥ 1".into()));
        }
        if e.trials < 4 {
            return Err(bad(
                "trials",
                format!("Royston's test needs ≥ 4 kicks, got {}", e.trials),
            ));
        }
        if e.threads == 0 {
            return Err(bad("threads", "must be ≥ 1".into()));
        }
        for (f, v) in [
            ("ball_noise_m", e.ball_noise_m),
            ("joint_noise_rad", e.joint_noise_rad),
            ("imu_noise", e.imu_noise),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(f, format!("must be ≥ 0, got {v}")));
            }
        }
        if !(e.motor_spread.is_finite() && (0.0..1.0).contains(&e.motor_spread)) {
            return Err(bad(
                "motor_spread",
                format!("must be in [0, 1), got {}", e.motor_spread),
            ));
        }
        if !(e.alpha > 0.0 && e.alpha < 1.0) {
            return Err(bad("alpha", format!("must be in (0, 1), got {}", e.alpha)));
        }
        if e.kicks.is_empty() {
            return Err(bad("kick", "name at least one kick".into()));
        }
        for (i, k) in e.kicks.iter_mut().enumerate() {
            let field = format!("kick[{i}] ({})", k.name);
            match k.kind.as_str() {
                "bezier" | "imitation" | "dmp" => {
                    if let Some(f) = &k.file {
                        k.file = Some(existing(base, f, "kick").map_err(|why| bad(&field, why))?);
                    } else if k.kind == "dmp" {
                        return Err(bad(&field, "a `dmp` kick needs `file`".into()));
                    }
                }
                "learned" => {
                    let Some(j) = &k.job else {
                        return Err(bad(&field, "a `learned` kick needs `job`".into()));
                    };
                    k.job = Some(existing(base, j, "job").map_err(|why| bad(&field, why))?);
                }
                other => {
                    return Err(bad(
                        &field,
                        format!("kind must be bezier, imitation, dmp or learned, got `{other}`"),
                    ))
                }
            }
        }
        for g in &e.generalise {
            match e.kicks.iter().find(|k| &k.name == g) {
                None => return Err(bad("generalise", format!("`{g}` is not one of the kicks"))),
                Some(k) if k.kind == "bezier" => {
                    return Err(bad(
                        "generalise",
                        format!("`{g}` is a Bézier kick; contexts adapt DMP kicks"),
                    ))
                }
                _ => {}
            }
        }
        for (i, s) in e.settings.iter().enumerate() {
            parse_leg(&s.leg).map_err(|err| bad(&format!("setting[{i}].leg"), err.to_string()))?;
            KickContext {
                ball_offset_m: s.ball_offset_m,
                speed: s.speed,
            }
            .validate()
            .map_err(|err| bad(&format!("setting[{i}] ({})", s.name), err.to_string()))?;
        }
        Ok(e)
    }
}

/// `base/path`, made absolute, when that file exists; else why not.
fn existing(base: &Path, path: &Path, what: &str) -> std::result::Result<PathBuf, String> {
    let p = base.join(path);
    if p.is_file() {
        // absolute (and without `..`), so that the experiment.toml written beside the report
        // runs from anywhere
        Ok(std::fs::canonicalize(&p).unwrap_or(p))
    } else {
        Err(format!("{what} file {} does not exist", p.display()))
    }
}

fn parse_leg(s: &str) -> Result<Side> {
    match s {
        "left" => Ok(Side::Left),
        "right" => Ok(Side::Right),
        other => bail!("leg must be left or right, got `{other}`"),
    }
}

/// The Bézier kick in `file`, or the shipped one.
fn bezier_of(file: Option<&Path>) -> Result<BezierKick> {
    Ok(match file {
        Some(f) => BezierKick::from_file(f)?,
        None => BezierKick::from_toml_str(
            DEFAULT_SIM_KICK,
            "<embedded configs/kicks/sim_forward.toml>",
        )?,
    })
}

/// A kick ready to run: how to build its trajectory for a context.
#[derive(Clone)]
enum Prepared {
    Bezier(BezierKick),
    Dmp(DmpKickFile),
}

impl Prepared {
    fn trajectory(&self, context: KickContext) -> Result<Box<dyn KickTrajectory>> {
        Ok(match self {
            Prepared::Bezier(b) => Box::new(b.clone()),
            Prepared::Dmp(f) => Box::new(DmpKick::with_context(f.clone(), context)?),
        })
    }
}

/// One kick's outcome in a trial.
#[derive(Clone, Debug, Serialize)]
struct Trial {
    kick: String,
    group: String,
    trial: usize,
    fell: bool,
    hit: bool,
    distance_m: f64,
    deviation_deg: f64,
    x_m: f64,
    y_m: f64,
    min_zmp_margin_m: f64,
    max_zmp_outside_m: f64,
}

/// A table row.
#[derive(Clone, Debug, Serialize)]
struct Row {
    kick: String,
    group: String,
    avg_distance_m: f64,
    sd_distance_m: f64,
    avg_deviation_deg: f64,
    avg_x_cm: f64,
    avg_y_cm: f64,
    royston_h: f64,
    royston_p: f64,
    normal: bool,
    falls: usize,
    hits: usize,
    worst_zmp_margin_m: f64,
    max_zmp_outside_m: f64,
    points: Vec<(f64, f64)>,
}

fn world_config(e: &Experiment) -> WorldConfig {
    let mut cfg = WorldConfig::embedded();
    cfg.actuator.default.noise = Some(nao_kick_sim::effects::Noise {
        enabled: true,
        std_rad: e.joint_noise_rad,
    });
    cfg.imu.angle_noise_rad = e.imu_noise;
    cfg.imu.gyro_noise_rad_s = e.imu_noise;
    cfg
}

/// Runs the trials of one group (kick × leg × context) on the pool; trial t is seeded from
/// (seed, group, t).
#[allow(clippy::too_many_arguments)]
fn run_group(
    e: &Experiment,
    cfg: &WorldConfig,
    kick: &Prepared,
    name: &str,
    group: &str,
    group_index: u64,
    side: Side,
    context: KickContext,
) -> Result<Vec<Trial>> {
    let results: Vec<Result<Trial>> = (0..e.trials)
        .into_par_iter()
        .map_init(
            || -> Result<(World, Kinematics)> {
                let w = World::new(cfg)?;
                let k = Kinematics::new(w.description())?;
                Ok((w, k))
            },
            |state, t| {
                let (world, kin) = state
                    .as_mut()
                    .map_err(|err| anyhow::anyhow!("building the world: {err}"))?;
                let seed = evaluation_seed(e.seed, group_index, t as u64);
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let n = e.ball_noise_m;
                let (dx, dy) = if n > 0.0 {
                    (rng.random_range(-n..n), rng.random_range(-n..n))
                } else {
                    (0.0, 0.0)
                };
                let mut scale = [1.0; nao_kick_sim::joints::NUM_JOINTS];
                if e.motor_spread > 0.0 {
                    for j in nao_kick_sim::joints::Joint::LEGS {
                        scale[j.index()] = 1.0 + rng.random_range(-e.motor_spread..e.motor_spread);
                    }
                }
                world.set_servo_scale(&scale)?;
                world.reset(seed);
                let mut p = world.ball_start()
                    + nalgebra::Vector3::new(
                        dx + context.ball_offset_m[0],
                        dy + context.ball_offset_m[1],
                        0.0,
                    );
                if side == Side::Left {
                    p.y = -p.y;
                }
                world.set_ball(p, nalgebra::Vector3::zeros(), false)?;
                let traj = kick.trajectory(context)?;
                let o = run_kick(
                    world,
                    kin,
                    traj.as_ref(),
                    side,
                    KickSettings::for_world(world.config()),
                    10.0,
                    None,
                )?;
                let (x, y) = (
                    o.ball_rest[0] - o.ball_start[0],
                    o.ball_rest[1] - o.ball_start[1],
                );
                Ok(Trial {
                    kick: name.into(),
                    group: group.into(),
                    trial: t,
                    fell: o.fell.is_some(),
                    hit: o.hit,
                    distance_m: x.hypot(y),
                    deviation_deg: if x.hypot(y) > 1e-6 {
                        y.atan2(x).to_degrees().abs()
                    } else {
                        f64::NAN
                    },
                    x_m: x,
                    y_m: y,
                    min_zmp_margin_m: o.min_zmp_margin_m,
                    max_zmp_outside_m: o.max_zmp_outside_m,
                })
            },
        )
        .collect();
    results.into_iter().collect()
}

fn summarise(trials: &[Trial], alpha: f64) -> Row {
    let n = trials.len() as f64;
    let mean = |f: &dyn Fn(&Trial) -> f64| {
        let v: Vec<f64> = trials.iter().map(f).filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let avg_d = mean(&|t| t.distance_m);
    let sd = (trials
        .iter()
        .map(|t| (t.distance_m - avg_d).powi(2))
        .sum::<f64>()
        / (n - 1.0).max(1.0))
    .sqrt();
    let pts: Vec<Vec<f64>> = trials
        .iter()
        .map(|t| vec![t.x_m * 100.0, t.y_m * 100.0])
        .collect();
    let (h, p, normal) = match stats::royston(&pts, alpha, true) {
        Ok(r) => (r.h, r.p, r.normal),
        Err(_) => (f64::NAN, f64::NAN, false),
    };
    Row {
        kick: trials[0].kick.clone(),
        group: trials[0].group.clone(),
        avg_distance_m: avg_d,
        sd_distance_m: sd,
        avg_deviation_deg: mean(&|t| t.deviation_deg),
        avg_x_cm: mean(&|t| t.x_m * 100.0),
        avg_y_cm: mean(&|t| t.y_m * 100.0),
        royston_h: h,
        royston_p: p,
        normal,
        falls: trials.iter().filter(|t| t.fell).count(),
        hits: trials.iter().filter(|t| t.hit).count(),
        worst_zmp_margin_m: trials
            .iter()
            .map(|t| t.min_zmp_margin_m)
            .filter(|m| m.is_finite())
            .fold(f64::INFINITY, f64::min),
        max_zmp_outside_m: trials
            .iter()
            .map(|t| t.max_zmp_outside_m)
            .fold(0.0, f64::max),
        points: trials.iter().map(|t| (t.x_m, t.y_m)).collect(),
    }
}

fn table_csv(rows: &[Row], group_col: &str) -> String {
    let mut s = format!("kick,{group_col},avg_distance_m,avg_angular_deviation_deg,avg_x_cm,avg_y_cm,royston_h,royston_p,normal,falls\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{}",
            r.kick,
            r.group,
            r.avg_distance_m,
            r.avg_deviation_deg,
            r.avg_x_cm,
            r.avg_y_cm,
            r.royston_h,
            r.royston_p,
            r.normal,
            r.falls
        );
    }
    s
}

fn table_md(rows: &[Row], group_col: &str) -> String {
    let mut s = format!(
        "| kick | {group_col} | distance (m, mean ± sd) | angular deviation (°) | mean rest (x, y) cm | Royston H | p | normal | falls | hits | worst ZMP margin (mm) |\n|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} ± {:.3} | {:.2} | ({:.1}, {:.1}) | {:.3} | {:.4} | {} | {} | {} | {:.1} |",
            r.kick,
            r.group,
            r.avg_distance_m,
            r.sd_distance_m,
            r.avg_deviation_deg,
            r.avg_x_cm,
            r.avg_y_cm,
            r.royston_h,
            r.royston_p,
            if r.normal { "yes" } else { "no" },
            r.falls,
            r.hits,
            r.worst_zmp_margin_m * 1e3
        );
    }
    s
}

fn scatter(rows: &[Row], title: &str, path: &Path) -> Result<()> {
    use plotters::prelude::*;
    let mut svg = String::new();
    {
        let all: Vec<(f64, f64)> = rows
            .iter()
            .flat_map(|r| r.points.iter().copied())
            .chain(std::iter::once((0.0, 0.0)))
            .collect();
        let xmax = all.iter().map(|p| p.0).fold(0.1, f64::max) * 1.1;
        let xmin = all.iter().map(|p| p.0).fold(0.0, f64::min) - 0.05;
        let ymax = all.iter().map(|p| p.1.abs()).fold(0.05, f64::max) * 1.2;
        let root = SVGBackend::with_string(&mut svg, (760, 520)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(xmin..xmax, -ymax..ymax)?;
        c.configure_mesh()
            .x_desc("x: along the kick direction (m)")
            .y_desc("y: left (m)")
            .draw()?;
        for (i, r) in rows.iter().enumerate() {
            let col = Palette99::pick(i).to_rgba();
            c.draw_series(r.points.iter().map(|p| Circle::new(*p, 3, col.filled())))?
                .label(format!("{} ({})", r.kick, r.group))
                .legend(move |(x, y)| Circle::new((x, y), 4, col.filled()));
        }
        c.draw_series(std::iter::once(Cross::new(
            (0.0, 0.0),
            7,
            BLACK.stroke_width(2),
        )))?
        .label("kick origin (ball start)")
        .legend(|(x, y)| Cross::new((x, y), 5, BLACK));
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()?;
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}

fn bars(rows: &[Row], title: &str, path: &Path) -> Result<()> {
    use plotters::prelude::*;
    let mut svg = String::new();
    {
        // horizontal bars: the long kick/setting names read along the y axis
        let n = rows.len();
        let xmax = rows
            .iter()
            .map(|r| r.avg_distance_m + r.sd_distance_m)
            .fold(0.1, f64::max)
            * 1.1;
        let root = SVGBackend::with_string(&mut svg, (820, 80 + 34 * n as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut c = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(230)
            .build_cartesian_2d(0.0..xmax, (0..n).into_segmented())?;
        let labels: Vec<String> = rows
            .iter()
            .map(|r| format!("{} · {}", r.kick, r.group))
            .collect();
        c.configure_mesh()
            .disable_y_mesh()
            .y_labels(n.max(1))
            .y_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .x_desc("distance (m): mean, bar = ± sd over the trials")
            .draw()?;
        for (i, r) in rows.iter().enumerate() {
            let col = Palette99::pick(i).mix(0.75);
            c.draw_series(std::iter::once(Rectangle::new(
                [
                    (0.0, SegmentValue::Exact(i)),
                    (r.avg_distance_m, SegmentValue::Exact(i + 1)),
                ],
                col.filled(),
            )))?;
            c.draw_series(std::iter::once(PathElement::new(
                vec![
                    (
                        (r.avg_distance_m - r.sd_distance_m).max(0.0),
                        SegmentValue::CenterOf(i),
                    ),
                    (
                        r.avg_distance_m + r.sd_distance_m,
                        SegmentValue::CenterOf(i),
                    ),
                ],
                BLACK.stroke_width(2),
            )))?;
        }
        root.present()?;
    }
    write_atomic(path, svg.as_bytes())?;
    Ok(())
}

/// Runs the experiment and writes the report.
pub fn run(config: Option<&Path>, out: &Path) -> Result<()> {
    let t0 = Instant::now();
    let (text, name, base) = match config {
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.display().to_string(),
            p.parent().map(Path::to_path_buf).unwrap_or_default(),
        ),
        None => (
            DEFAULT_EXPERIMENT.to_string(),
            "<embedded configs/experiments/paper.toml>".to_string(),
            embedded_base(out)?,
        ),
    };
    let e = Experiment::parse(&text, &name, &base)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(e.threads)
        .build()?;
    // the kicks: learned ones are optimised first (or read from a previous run's folder)
    let mut prepared: Vec<(String, Prepared, String)> = Vec::new();
    let mut job_seconds = 0.0;
    for k in &e.kicks {
        let (p, source) = match k.kind.as_str() {
            "bezier" => {
                let b = bezier_of(k.file.as_deref())?;
                (
                    Prepared::Bezier(b),
                    k.file
                        .as_ref()
                        .map_or("configs/kicks/sim_forward.toml (embedded)".into(), |f| {
                            f.display().to_string()
                        }),
                )
            }
            "imitation" => {
                let b = bezier_of(k.file.as_deref())?;
                let d = DmpKick::imitate(&b, &kick_dmp_settings())?;
                (
                    Prepared::Dmp(d.file),
                    "DMP imitation (30 weights) of the Bézier kick".to_string(),
                )
            }
            "dmp" => {
                let f = k.file.as_ref().expect("checked");
                (
                    Prepared::Dmp(DmpKick::from_file(f)?.file),
                    f.display().to_string(),
                )
            }
            _ => {
                let dir = out.join("jobs").join(&k.name);
                let kick_path = dir.join("best_kick.toml");
                let job = k.job.as_ref().expect("checked");
                if kick_path.is_file() {
                    eprintln!("{}: using the cached {}", k.name, kick_path.display());
                } else {
                    eprintln!("{}: optimising ({})", k.name, job.display());
                    let tj = Instant::now();
                    crate::optimize_cmd::run_job(Some(job), &dir, false)?;
                    job_seconds += tj.elapsed().as_secs_f64();
                }
                (
                    Prepared::Dmp(DmpKick::from_file(&kick_path)?.file),
                    format!("{} (job {})", kick_path.display(), job.display()),
                )
            }
        };
        prepared.push((k.name.clone(), p, source));
    }
    let cfg = world_config(&e);
    let mut all_trials: Vec<Trial> = Vec::new();
    let mut group_index = 0u64;
    let mut table3 = Vec::new();
    let t_sim = Instant::now();
    for (name, kick, _) in &prepared {
        for (leg, side) in [("left", Side::Left), ("right", Side::Right)] {
            eprintln!("Table 3: {name}, {leg} leg, {} kicks", e.trials);
            let t = pool.install(|| {
                run_group(
                    &e,
                    &cfg,
                    kick,
                    name,
                    leg,
                    group_index,
                    side,
                    KickContext::default(),
                )
            })?;
            group_index += 1;
            table3.push(summarise(&t, e.alpha));
            all_trials.extend(t);
        }
    }
    let mut table4 = Vec::new();
    for g in &e.generalise {
        let (_, kick, _) = prepared.iter().find(|p| &p.0 == g).expect("checked");
        for s in &e.settings {
            eprintln!("Table 4: {g}, {}, {} kicks", s.name, e.trials);
            let side = parse_leg(&s.leg)?;
            let c = KickContext {
                ball_offset_m: s.ball_offset_m,
                speed: s.speed,
            };
            let t = pool.install(|| run_group(&e, &cfg, kick, g, &s.name, group_index, side, c))?;
            group_index += 1;
            table4.push(summarise(&t, e.alpha));
            all_trials.extend(t);
        }
    }
    let sim_seconds = t_sim.elapsed().as_secs_f64();
    write_atomic(
        &out.join("table3.csv"),
        table_csv(&table3, "leg").as_bytes(),
    )?;
    write_atomic(
        &out.join("table4.csv"),
        table_csv(&table4, "setting").as_bytes(),
    )?;
    let mut trials_csv = String::from("kick,group,trial,fell,hit,distance_m,angular_deviation_deg,x_m,y_m,min_zmp_margin_m,max_zmp_outside_m\n");
    for t in &all_trials {
        let _ = writeln!(
            trials_csv,
            "{},{},{},{},{},{},{},{},{},{},{}",
            t.kick,
            t.group,
            t.trial,
            t.fell,
            t.hit,
            t.distance_m,
            t.deviation_deg,
            t.x_m,
            t.y_m,
            t.min_zmp_margin_m,
            t.max_zmp_outside_m
        );
    }
    write_atomic(&out.join("trials.csv"), trials_csv.as_bytes())?;
    scatter(
        &table3,
        "Fig. 6: ball rest positions relative to the kick origin, per kick and leg",
        &out.join("fig6_rest_positions.svg"),
    )?;
    let placement: Vec<Row> = table4
        .iter()
        .filter(|r| {
            e.settings
                .iter()
                .any(|s| s.name == r.group && s.ball_offset_m != [0.0, 0.0])
        })
        .cloned()
        .collect();
    scatter(
        &placement,
        "Fig. 7: ball rest positions with the ball moved (no retraining)",
        &out.join("fig7_ball_placement.svg"),
    )?;
    bars(
        &table3,
        "kick distance per kick and leg (Table 3)",
        &out.join("distance_table3.svg"),
    )?;
    bars(
        &table4,
        "kick distance per generalisation setting (Table 4)",
        &out.join("distance_table4.svg"),
    )?;
    let report = report_md(
        &e,
        &name,
        &prepared,
        &table3,
        &table4,
        job_seconds,
        sim_seconds,
        t0.elapsed().as_secs_f64(),
    );
    write_atomic(&out.join("report.md"), report.as_bytes())?;
    write_atomic(
        &out.join("experiment.toml"),
        toml::to_string_pretty(&e)?.as_bytes(),
    )?;
    println!(
        "{}",
        serde_json::json!({"report": out.join("report.md"), "wall_seconds": t0.elapsed().as_secs_f64(), "optimisation_seconds": job_seconds, "simulation_seconds": sim_seconds, "kicks": all_trials.len()})
    );
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn report_md(
    e: &Experiment,
    name: &str,
    prepared: &[(String, Prepared, String)],
    t3: &[Row],
    t4: &[Row],
    job_s: f64,
    sim_s: f64,
    total_s: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Kick comparison (nao-kick compare)\n");
    let _ = writeln!(
        s,
        "Experiment `{name}`: seed {}, {} kicks per kick and leg / setting on {} threads; variation per kick: ball ±{} cm (uniform), leg servo kp/kd × U(1 ± {}), joint-angle noise σ = {} rad, IMU noise σ = {}. Royston's H on the ball rest positions (x, y), α = {}. As in the paper the robot stands at the side line and kicks into the field: x points into the field along the kick direction, y to the left, both measured from where the ball lay (no field lines are simulated).\n",
        e.seed, e.trials, e.threads, e.ball_noise_m * 100.0, e.motor_spread, e.joint_noise_rad, e.imu_noise, e.alpha
    );
    let _ = writeln!(s, "Kicks:\n");
    for (n, _, src) in prepared {
        let _ = writeln!(s, "- **{n}**: {src}");
    }
    let _ = writeln!(s, "\nThe resolved experiment (every setting, the seed) is in `experiment.toml` beside this report; every kick of it is in `trials.csv`.\n\nRun time: {total_s:.0} s in all ({job_s:.0} s of optimisation, {sim_s:.0} s of comparison kicks).\n");
    let _ = writeln!(
        s,
        "## Table 3: the kicks on both legs\n\n{}",
        table_md(t3, "leg")
    );
    let _ = writeln!(
        s,
        "![Fig. 6](fig6_rest_positions.svg)\n\n![distances](distance_table3.svg)\n"
    );
    let _ = writeln!(s, "## Table 4: generalisation of the DMP kicks (goal and goal velocity changed, no retraining)\n\n{}", table_md(t4, "setting"));
    let _ = writeln!(
        s,
        "![Fig. 7](fig7_ball_placement.svg)\n\n![distances](distance_table4.svg)\n"
    );
    // side-by-side with the paper
    let find = |kick: &str, leg: &str| {
        t3.iter()
            .find(|r| r.kick == kick && r.group == leg)
            .map(|r| r.avg_distance_m)
    };
    let _ = writeln!(s, "## Side by side with the paper\n");
    let _ = writeln!(
        s,
        "The simulated robot is not the real one: its servos, turf and ball are models, so absolute distances are not comparable. The comparison is qualitative — the ratio of the imitated to the hand-crafted kick's distance, and whether the generalisation keeps hitting the ball and scales with speed.\n"
    );
    let _ = writeln!(
        s,
        "| quantity | paper (real NAO) | here (simulation) |\n|---|---|---|"
    );
    let names: Vec<&str> = e.kicks.iter().map(|k| k.name.as_str()).collect();
    let (bez, imi) = (
        e.kicks
            .iter()
            .find(|k| k.kind == "bezier")
            .map(|k| k.name.as_str()),
        e.kicks
            .iter()
            .find(|k| k.kind == "imitation")
            .map(|k| k.name.as_str()),
    );
    if let (Some(b), Some(i)) = (bez, imi) {
        for (leg, paper) in [("left", 0.81), ("right", 0.78)] {
            let here = match (find(i, leg), find(b, leg)) {
                (Some(a), Some(c)) if c > 0.0 => format!("{:.2}", a / c),
                _ => "–".into(),
            };
            let _ = writeln!(
                s,
                "| imitated / hand-crafted distance, {leg} leg | {paper:.2} | {here} |"
            );
        }
    }
    let _ = writeln!(
        s,
        "| learned kick | not in the paper | see Table 3 ({}) |",
        names.join(", ")
    );
    let _ = writeln!(s, "| ball rest positions normally distributed (Royston) | mostly yes | see the `normal` column |");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_written_experiment_names_its_job_files_so_that_it_parses_from_another_folder() {
        // a relative base, as `--config configs/experiments/paper.toml` gives (tests run in the
        // package's folder)
        let e = Experiment::parse(
            DEFAULT_EXPERIMENT,
            "paper.toml",
            Path::new("configs/experiments"),
        )
        .unwrap();
        let jobs: Vec<PathBuf> = e.kicks.iter().filter_map(|k| k.job.clone()).collect();
        assert!(
            !jobs.is_empty() && jobs.iter().all(|j| j.is_absolute()),
            "{jobs:?}"
        );
        // what `compare` writes as DIR/experiment.toml, read back with DIR as the base
        let dir = tempfile::tempdir().unwrap();
        let written = toml::to_string_pretty(&e).unwrap();
        let back = Experiment::parse(&written, "experiment.toml", dir.path()).unwrap();
        let back_jobs: Vec<PathBuf> = back.kicks.iter().filter_map(|k| k.job.clone()).collect();
        assert_eq!(back_jobs, jobs);
    }

    #[test]
    fn the_embedded_experiment_finds_its_job_files_without_the_source_tree() {
        // the embedded experiment's jobs come from the binary, written into the run folder,
        // and match the shipped files byte for byte
        let dir = tempfile::tempdir().unwrap();
        let base = embedded_base(dir.path()).unwrap();
        let e = Experiment::parse(DEFAULT_EXPERIMENT, "<embedded>", &base).unwrap();
        let jobs: Vec<PathBuf> = e.kicks.iter().filter_map(|k| k.job.clone()).collect();
        assert_eq!(jobs.len(), 2, "{jobs:?}");
        let root = std::fs::canonicalize(dir.path()).unwrap();
        for j in &jobs {
            assert!(
                j.starts_with(&root),
                "{} is outside the run folder",
                j.display()
            );
            let shipped = Path::new("configs/jobs").join(j.file_name().unwrap());
            assert_eq!(
                std::fs::read(j).unwrap(),
                std::fs::read(&shipped).unwrap(),
                "{}",
                j.display()
            );
        }
    }
}
