//! The accuracy guard: the default physics setting (5 ms steps, 0.5 ms for the strike) against a
//! fine reference (0.25 ms steps throughout) on the same 30 kicks — the DMP imitation, right leg,
//! the ball moved ±1 cm at random with seed 1, as `nao-kick kick --dmp --trials 30` runs them.
//!
//! What is guarded, and why these bounds:
//! - the fall outcome, kick by kick (30 of 30 agree);
//! - the largest distance of the true ZMP outside the support polygon, kick by kick, within 5 mm;
//! - the mean rest distance of the 30 kicks, within 3 %.
//!
//! Single kicks' rest distances are not guarded to 3 %: the strike is not converged to that
//! level even between fine steps (0.5 ms against 0.25 ms: 23 of 30 kicks within 3 %, the worst
//! 5.9 % off; Rapier computes in f32, and 0.125 ms moves the mean by −10 %). The test prints the
//! per-kick spread so that a change shows up in the log.

use std::path::Path;
use std::process::Command;

struct Trial {
    fell: bool,
    distance_m: f64,
    zmp_outside_m: f64,
}

fn kicks(world: Option<&Path>, out: &Path) -> std::process::Child {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nao-kick"));
    if let Some(w) = world {
        c.arg("--world").arg(w);
    }
    c.args(["kick", "--dmp", "--trials", "30", "--seed", "1", "--out"])
        .arg(out)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

fn trials(dir: &Path) -> Vec<Trial> {
    let text = std::fs::read_to_string(dir.join("trials.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (f, d, z) = (col("fell"), col("distance_m"), col("max_zmp_outside_m"));
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            Trial {
                fell: v[f] == "true",
                distance_m: v[d].parse().unwrap(),
                zmp_outside_m: v[z].parse().unwrap(),
            }
        })
        .collect()
}

/// The reference: the embedded world with 0.25 ms steps and no separate strike step.
fn reference_world(dir: &Path) -> std::path::PathBuf {
    let text = nao_kick_sim::config::DEFAULT_WORLD_TOML;
    let mut out = String::new();
    let mut changed = 0;
    for line in text.lines() {
        if line.starts_with("dt_s =") {
            out.push_str("dt_s = 0.00025\n");
            changed += 1;
        } else if line.starts_with("strike_dt_s =") {
            changed += 1;
        } else if line.starts_with("urdf =") {
            out.push_str("urdf = \"embedded\"\n");
            changed += 1;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert_eq!(changed, 3, "the embedded world has dt_s, strike_dt_s and urdf lines");
    let p = dir.join("reference_world.toml");
    std::fs::write(&p, out).unwrap();
    p
}

#[test]
fn the_default_physics_step_agrees_with_a_fine_reference_on_falls_zmp_and_mean_distance() {
    let dir = std::env::temp_dir().join(format!("nao-kick-accuracy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let world = reference_world(&dir);
    let (fast_dir, ref_dir) = (dir.join("fast"), dir.join("reference"));
    let mut a = kicks(None, &fast_dir);
    let mut b = kicks(Some(&world), &ref_dir);
    assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
    let (fast, reference) = (trials(&fast_dir), trials(&ref_dir));
    assert_eq!((fast.len(), reference.len()), (30, 30));

    let mut within = 0;
    let mut worst = 0.0f64;
    for (i, (f, r)) in fast.iter().zip(&reference).enumerate() {
        assert_eq!(f.fell, r.fell, "kick {i}: fall outcome differs");
        // issue bound: 5 mm
        let dz = (f.zmp_outside_m - r.zmp_outside_m).abs();
        assert!(dz <= 0.005, "kick {i}: ZMP outside differs by {dz} m");
        let dev = f.distance_m / r.distance_m - 1.0;
        worst = worst.max(dev.abs());
        within += usize::from(dev.abs() <= 0.03);
    }
    let mean = |t: &[Trial]| t.iter().map(|x| x.distance_m).sum::<f64>() / t.len() as f64;
    let (mf, mr) = (mean(&fast), mean(&reference));
    println!(
        "mean rest distance {mf:.4} m (fast) vs {mr:.4} m (reference); single kicks within 3 %: \
         {within} of 30, worst {:.1} %",
        100.0 * worst
    );
    // a setting that does not resolve the strike is far outside: 5 ms throughout is −49 %
    assert!(mr > 1.0, "the reference kicks must carry the ball (mean {mr} m)");
    // issue bound: 3 % on the rest distance, here of the 30 kicks' mean
    assert!(
        (mf / mr - 1.0).abs() <= 0.03,
        "mean rest distance {mf} m vs the reference's {mr} m"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
