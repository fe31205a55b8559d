//! `nao-kick compare`: bad experiments fail before any kick; a small experiment writes the
//! documented tables.

use std::path::Path;
use std::process::Command;

fn nao_kick() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nao-kick"))
}

fn kick_file() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/kicks/sim_forward.toml")
        .display()
        .to_string()
}

fn experiment(trials: usize, kick_path: &str) -> String {
    format!(
        r#"seed = 3
trials = {trials}
threads = 2
ball_noise_m = 0.01
motor_spread = 0.05
joint_noise_rad = 0.001
imu_noise = 0.002
alpha = 0.05
generalise = ["imitated"]

[[kick]]
name = "hand-crafted"
kind = "bezier"
file = "{kick_path}"

[[kick]]
name = "imitated"
kind = "imitation"

[[setting]]
name = "1/2 speed"
leg = "right"
ball_offset_m = [0.0, 0.0]
speed = 0.5
"#
    )
}

#[test]
fn a_bad_experiment_fails_before_any_kick_and_names_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (experiment(30, "/nonexistent/kick.toml"), "does not exist"),
        (experiment(0, &kick_file()), "trials"),
        (
            experiment(30, &kick_file()).replace(
                "generalise = [\"imitated\"]",
                "generalise = [\"hand-crafted\"]",
            ),
            "Bézier",
        ),
        (
            experiment(30, &kick_file()).replace("speed = 0.5", "speed = -1.0"),
            "setting[0]",
        ),
        (
            experiment(30, &kick_file()).replace("alpha = 0.05", "alpha = 0.05\nbogus = 1"),
            "bogus",
        ),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let cfg = dir.path().join(format!("bad{i}.toml"));
        std::fs::write(&cfg, text).unwrap();
        let out_dir = dir.path().join(format!("out{i}"));
        let out = nao_kick()
            .args(["compare", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        assert!(!out.status.success(), "case {i} passed");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "case {i}: {err}");
        assert!(!out_dir.exists(), "case {i}: wrote {}", out_dir.display());
    }
}

#[test]
fn a_small_experiment_writes_both_tables_with_the_documented_columns_and_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("small.toml");
    std::fs::write(&cfg, experiment(6, &kick_file())).unwrap();
    let out_dir = dir.path().join("out");
    let out = nao_kick()
        .args(["compare", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let t3 = std::fs::read_to_string(out_dir.join("table3.csv")).unwrap();
    let t4 = std::fs::read_to_string(out_dir.join("table4.csv")).unwrap();
    assert_eq!(t3.lines().next().unwrap(), "kick,leg,avg_distance_m,avg_angular_deviation_deg,avg_x_cm,avg_y_cm,royston_h,royston_p,normal,falls");
    assert_eq!(t4.lines().next().unwrap(), "kick,setting,avg_distance_m,avg_angular_deviation_deg,avg_x_cm,avg_y_cm,royston_h,royston_p,normal,falls");
    // 2 kicks × 2 legs; 1 DMP kick × 1 setting
    assert_eq!(t3.lines().count(), 1 + 4);
    assert_eq!(t4.lines().count(), 1 + 1);
    for line in t3.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let d: f64 = f[2].parse().unwrap();
        assert!(d > 0.3, "{line}");
        assert_eq!(f[9], "0", "no falls expected: {line}");
    }
    // half speed goes less far than the full-speed imitation on the same leg
    let full: f64 = t3
        .lines()
        .find(|l| l.starts_with("imitated,right"))
        .unwrap()
        .split(',')
        .nth(2)
        .unwrap()
        .parse()
        .unwrap();
    let half: f64 = t4
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(2)
        .unwrap()
        .parse()
        .unwrap();
    assert!(half < full, "{half} vs {full}");
    let report = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    assert!(
        report.contains("Table 3")
            && report.contains("Table 4")
            && report.contains("0.81")
            && report.contains("experiment.toml")
    );
    for f in [
        "fig6_rest_positions.svg",
        "fig7_ball_placement.svg",
        "distance_table3.svg",
        "distance_table4.svg",
        "trials.csv",
    ] {
        assert!(out_dir.join(f).is_file(), "{f}");
    }
}
