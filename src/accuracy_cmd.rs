//! `nao-kick accuracy`: the same kicks on a world and on a fine reference of it (small steps
//! throughout), kick by kick — the check behind `tests/accuracy.rs`, for any world file.

use crate::kick_cmd::{load_kick, parse_leg, place_trial};
use anyhow::{bail, Context, Result};
use nao_kick_sim::io::write_atomic;
use nao_kick_sim::kinematics::{Kinematics, Side};
use nao_kick_sim::motion::dmp_kick::KickContext;
use nao_kick_sim::motion::kick_engine::KickSettings;
use nao_kick_sim::motion::kick_run::{run_kick, KickOutcome};
use nao_kick_sim::{World, WorldConfig};
use rand::SeedableRng;
use serde_json::json;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Options of `accuracy`.
#[derive(clap::Args)]
pub struct AccuracyArgs {
    /// Kick file; the shipped Bézier kick when absent (run as its DMP imitation unless --bezier).
    #[arg(long)]
    pub kick: Option<PathBuf>,
    /// Run the Bézier kick itself rather than its DMP imitation.
    #[arg(long)]
    pub bezier: bool,
    /// Kicking leg.
    #[arg(long, default_value = "right")]
    pub leg: String,
    /// Kicks, each with the ball moved ±1 cm at random.
    #[arg(long, default_value_t = 30)]
    pub trials: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The reference's physics step, s (no separate strike step).
    #[arg(long, default_value_t = 0.00025)]
    pub reference_dt_s: f64,
    /// Output folder.
    #[arg(long, default_value = "runs/accuracy")]
    pub out: PathBuf,
}

/// The guard's bounds (issue 11): falls kick by kick, the ZMP outside the polygon within 5 mm kick
/// by kick, the mean rest distance within 3 %.
const ZMP_BOUND_M: f64 = 0.005;
const DISTANCE_BOUND: f64 = 0.03;

fn series(
    cfg: &WorldConfig,
    a: &AccuracyArgs,
    side: Side,
    label: &str,
) -> Result<Vec<KickOutcome>> {
    let kick = load_kick(a.kick.as_deref(), !a.bezier, KickContext::default())?;
    let mut world = World::new(cfg)?;
    let kin = Kinematics::new(world.description())?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let mut out = Vec::with_capacity(a.trials);
    for t in 0..a.trials {
        place_trial(&mut world, t, &mut rng, side, &KickContext::default())?;
        let o = run_kick(
            &mut world,
            &kin,
            kick.as_ref(),
            side,
            KickSettings::for_world(cfg),
            10.0,
            None,
        )
        .with_context(|| format!("{label} kick {t}"))?;
        eprintln!("{label} kick {}/{}: {:.3} m", t + 1, a.trials, o.distance_m);
        out.push(o);
    }
    Ok(out)
}

/// Runs the comparison and writes `accuracy.csv` and `accuracy.json`.
pub fn run(a: AccuracyArgs, cfg: &WorldConfig) -> Result<()> {
    let side = parse_leg(&a.leg)?;
    if a.trials == 0 {
        bail!("--trials must be ≥ 1");
    }
    let mut reference = cfg.clone();
    reference.physics.dt_s = a.reference_dt_s;
    reference.physics.strike_dt_s = None;
    reference
        .validate()
        .context("--reference-dt-s: the reference world")?;
    if a.reference_dt_s > cfg.physics.strike_dt_s.unwrap_or(cfg.physics.dt_s) {
        bail!(
            "--reference-dt-s {} is not finer than the world's own steps",
            a.reference_dt_s
        );
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // the two series in parallel, one world each
    let (fast, fine) = std::thread::scope(|s| {
        let f = s.spawn(|| series(cfg, &a, side, "world"));
        let r = series(&reference, &a, side, "reference");
        (f.join().expect("world series thread"), r)
    });
    let (fast, fine) = (fast?, fine?);
    let mut csv = String::from(
        "trial,distance_m,reference_distance_m,deviation,fell,reference_fell,max_zmp_outside_m,reference_max_zmp_outside_m\n",
    );
    let (mut falls_agree, mut within, mut worst, mut zmp_diff) = (0, 0, 0.0f64, 0.0f64);
    for (t, (f, r)) in fast.iter().zip(&fine).enumerate() {
        let dev = if r.distance_m > 0.0 {
            f.distance_m / r.distance_m - 1.0
        } else {
            f64::NAN
        };
        falls_agree += usize::from(f.fell.is_some() == r.fell.is_some());
        within += usize::from(dev.abs() <= DISTANCE_BOUND);
        if dev.is_finite() {
            worst = worst.max(dev.abs());
        }
        zmp_diff = zmp_diff.max((f.max_zmp_outside_m - r.max_zmp_outside_m).abs());
        let _ = writeln!(
            csv,
            "{t},{},{},{dev},{},{},{},{}",
            f.distance_m,
            r.distance_m,
            f.fell.is_some(),
            r.fell.is_some(),
            f.max_zmp_outside_m,
            r.max_zmp_outside_m
        );
    }
    let mean = |v: &[KickOutcome]| v.iter().map(|o| o.distance_m).sum::<f64>() / v.len() as f64;
    let (mf, mr) = (mean(&fast), mean(&fine));
    let mean_dev = mf / mr - 1.0;
    let passes =
        falls_agree == a.trials && zmp_diff <= ZMP_BOUND_M && mean_dev.abs() <= DISTANCE_BOUND;
    let summary = json!({
        "trials": a.trials,
        "seed": a.seed,
        "leg": a.leg,
        "kick": if a.bezier { "bezier" } else { "dmp" },
        "world": {"dt_s": cfg.physics.dt_s, "strike_dt_s": cfg.physics.strike_dt_s,
                  "substeps": cfg.physics.substeps, "robot_friction": cfg.ball.robot_friction},
        "reference": {"dt_s": a.reference_dt_s, "strike_dt_s": null, "substeps": cfg.physics.substeps},
        "falls_agree": falls_agree,
        "max_zmp_outside_difference_m": zmp_diff,
        "mean_distance_m": mf,
        "reference_mean_distance_m": mr,
        "mean_distance_deviation": mean_dev,
        "kicks_within_3_percent": within,
        "worst_kick_deviation": worst,
        "passes": passes,
    });
    write_atomic(&a.out.join("accuracy.csv"), csv.as_bytes())?;
    write_atomic(
        &a.out.join("accuracy.json"),
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
    println!(
        "falls agree {falls_agree}/{n}; max ZMP-outside difference {:.2} mm (bound 5); mean rest \
         distance {mf:.3} m vs reference {mr:.3} m: {:+.1} % (bound 3 %); single kicks within 3 %: \
         {within}/{n}, worst {:.1} % — {}",
        zmp_diff * 1e3,
        mean_dev * 100.0,
        worst * 100.0,
        if passes { "passes" } else { "does not pass" },
        n = a.trials
    );
    Ok(())
}
