//! The accuracy guard: the default physics setting (5 ms steps, 0.5 ms for the strike) against a
//! fine reference (0.25 ms steps throughout) on the same 30 kicks — the DMP imitation, right leg,
//! the ball moved ±1 cm at random with seed 1 — through `nao-kick accuracy`.
//!
//! What is guarded, and why these bounds:
//! - the fall outcome, kick by kick (30 of 30 agree);
//! - the largest distance of the true ZMP outside the support polygon, kick by kick, within 5 mm;
//! - the mean rest distance of the 30 kicks, within 3 %.
//!
//! Single kicks' rest distances are not guarded to 3 %: the strike is not converged to that
//! level even between fine steps (0.5 ms against 0.25 ms: 23 of 30 kicks within 3 %, the worst
//! 5.9 % off; Rapier computes in f32, and 0.125 ms moves the mean by −10 %). The command reports
//! the per-kick spread (`kicks_within_3_percent`, `worst_kick_deviation`).

use std::path::Path;
use std::process::Command;

fn accuracy(world: Option<&Path>, out: &Path, trials: usize) -> serde_json::Value {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nao-kick"));
    if let Some(w) = world {
        c.arg("--world").arg(w);
    }
    let o = c
        .args(["accuracy", "--trials", &trials.to_string(), "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    serde_json::from_str(&std::fs::read_to_string(out.join("accuracy.json")).unwrap()).unwrap()
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("nao-kick-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_default_physics_step_agrees_with_a_fine_reference_on_falls_zmp_and_mean_distance() {
    let dir = temp_dir("accuracy");
    let r = accuracy(None, &dir, 30);
    assert_eq!(r["trials"], 30);
    assert_eq!(r["reference"]["dt_s"], 0.00025);
    // issue bounds: falls 30 of 30, ZMP outside within 5 mm per kick
    assert_eq!(r["falls_agree"], 30, "{r}");
    let dz = r["max_zmp_outside_difference_m"].as_f64().unwrap();
    assert!(dz <= 0.005, "ZMP outside differs by {dz} m");
    // the reference kicks must carry the ball, or the comparison says nothing
    let mr = r["reference_mean_distance_m"].as_f64().unwrap();
    assert!(mr > 1.0, "reference mean {mr} m");
    // issue bound: 3 % on the rest distance, here of the 30 kicks' mean
    let dev = r["mean_distance_deviation"].as_f64().unwrap();
    assert!(
        dev.abs() <= 0.03,
        "mean rest distance off by {:.1} %",
        100.0 * dev
    );
    assert_eq!(r["passes"], true);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The guard can fail: 5 ms steps throughout (the strike step removed) leave the ball about half
/// as far as the reference. Four kicks suffice to see it.
#[test]
fn without_the_strike_step_the_guard_fails_on_the_mean_distance() {
    let dir = temp_dir("accuracy-coarse");
    let world: String = nao_kick_sim::config::DEFAULT_WORLD_TOML
        .lines()
        .filter(|l| !l.starts_with("strike_dt_s ="))
        .map(|l| {
            if l.starts_with("urdf =") {
                "urdf = \"embedded\"\n".to_string()
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    let path = dir.join("coarse.toml");
    std::fs::write(&path, world).unwrap();
    let r = accuracy(Some(&path), &dir.join("out"), 4);
    assert_eq!(r["world"]["strike_dt_s"], serde_json::Value::Null);
    let dev = r["mean_distance_deviation"].as_f64().unwrap();
    assert!(
        dev < -0.2,
        "5 ms throughout is only {:.1} % off",
        100.0 * dev
    );
    assert_eq!(r["passes"], false);
    let _ = std::fs::remove_dir_all(&dir);
}
