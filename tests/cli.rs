//! The command line: machine-readable outputs and clear errors that write nothing.

use std::path::Path;
use std::process::Command;

fn nao_kick() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nao-kick"))
}

/// Runs a command that must fail; what it wrote to stderr.
fn failure_stderr(c: &mut Command) -> String {
    let o = c.output().unwrap();
    assert!(!o.status.success(), "the command should have failed");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `nao-kick gap --measured CSV --out OUT`, which must fail: its stderr.
fn gap_measured_failure(csv: &Path, out: &Path) -> String {
    failure_stderr(
        nao_kick()
            .env("RUST_BACKTRACE", "0")
            .args(["gap", "--measured"])
            .arg(csv)
            .arg("--out")
            .arg(out),
    )
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn stand_writes_trace_and_summary_with_the_documented_fields() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let st = nao_kick()
        .args(["stand", "--seconds", "1", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["fell"], false);
    for k in ["max_torso_tilt_deg", "sim_seconds", "wall_seconds"] {
        assert!(s[k].is_number(), "{k} missing: {s}");
    }
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let header = trace.lines().next().unwrap();
    for col in [
        "time_s",
        "LKneePitch_cmd",
        "LKneePitch_meas",
        "LKneePitch_true",
        "com_z",
        "torso_pitch",
        "ball_x",
    ] {
        assert!(header.split(',').any(|c| c == col), "{col} not in header");
    }
    assert_eq!(trace.lines().count(), 102); // header + t = 0 + 100 cycles
}

#[test]
fn stand_without_servos_reports_the_fall() {
    let dir = tempfile::tempdir().unwrap();
    let st = nao_kick()
        .args(["stand", "--seconds", "2", "--no-servos", "--out"])
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(read_json(&dir.path().join("summary.json"))["fell"], true);
}

#[test]
fn ball_reports_rest_distance_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let st = nao_kick()
        .args(["ball", "--speed", "3", "--out"])
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(st.success());
    let s = read_json(&dir.path().join("summary.json"));
    assert!(s["rest_distance_m"].as_f64().unwrap() > 4.0);
    assert!(s["rest_time_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_bad_world_config_fails_clearly_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(
        &cfg,
        nao_kick_sim::config::DEFAULT_WORLD_TOML.replace("[turf]", "[turf]\ngrass_height = 3"),
    )
    .unwrap();
    let out = dir.path().join("run");
    let err = failure_stderr(
        nao_kick()
            .arg("--world")
            .arg(&cfg)
            .args(["stand", "--out"])
            .arg(&out),
    );
    assert!(
        err.contains("bad.toml") && err.contains("grass_height"),
        "{err}"
    );
    assert!(!out.exists(), "nothing may be written on a config error");
}

#[test]
fn bench_json_reports_the_stand_real_time_factor() {
    let o = nao_kick()
        .args(["bench", "--json", "--repeats", "1"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["stand_rtf"].as_f64().unwrap() > 1.0, "{v}");
}

#[test]
fn dmp_imitate_writes_the_rollout_at_the_demo_times_and_the_weights() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/reference/kicks/judy_kick_demo_2015.csv");
    let st = nao_kick()
        .args(["dmp", "imitate", "--demo"])
        .arg(&demo)
        .args(["--goal-velocity", "1500,0,-297", "--out"])
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(st.success());
    let rollout = std::fs::read_to_string(dir.path().join("rollout.csv")).unwrap();
    let mut lines = rollout.lines();
    assert_eq!(lines.next().unwrap(), "t,x,y,z,vx,vy,vz");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 97);
    // the generalised rollout ends near the requested goal velocity (data in mm/s)
    assert!(
        (rows[96][4] - 1500.0).abs() < 0.05 * 1500.0,
        "{:?}",
        rows[96]
    );
    let w = read_json(&dir.path().join("weights.json"));
    assert_eq!(w["weights"].as_array().unwrap().len(), 3);
    assert_eq!(w["weights"][0].as_array().unwrap().len(), 35);
}

#[test]
fn dmp_imitate_rejects_a_broken_demo_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let demo = dir.path().join("d.csv");
    std::fs::write(
        &demo,
        "t,x,y,z\n0,0,0,0\n0.01,1,0,0\n0.02,nan,0,0\n0.03,1,0,0\n0.04,1,0,0\n",
    )
    .unwrap();
    let err = failure_stderr(
        nao_kick()
            .args(["dmp", "imitate", "--demo"])
            .arg(&demo)
            .arg("--out")
            .arg(dir.path().join("o")),
    );
    assert!(err.contains("d.csv") && err.contains("line 4"), "{err}");
    assert!(!dir.path().join("o").exists());
}

#[test]
fn plot_dmp_writes_the_four_figures() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/reference/kicks/judy_kick_demo_2015.csv");
    let st = nao_kick()
        .arg("plot-dmp")
        .arg("--demo")
        .arg(&demo)
        .arg("--out")
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(st.success());
    for f in [
        "fig4a_goal_change.svg",
        "fig4b_temporal_scaling.svg",
        "fig5a_goal_velocity_without_A.svg",
        "fig5b_goal_velocity_with_A.svg",
    ] {
        let svg = std::fs::read_to_string(dir.path().join(f)).unwrap();
        assert!(svg.contains("<svg") && svg.contains("polyline"), "{f}");
    }
}

#[test]
fn motor_delay_and_fit_write_the_documented_json() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("delay");
    let st = nao_kick()
        .args(["motor", "delay", "--simulate", "--trials", "5", "--out"])
        .arg(&d)
        .status()
        .unwrap();
    assert!(st.success());
    let delays = read_json(&d.join("delays.json"));
    assert_eq!(delays["LKneePitch"]["mode_s"].as_f64().unwrap(), 0.03);
    assert!(d.join("delay_histograms.svg").exists());
    // the simulated recording feeds the fit, through the recorded-data format
    let f = dir.path().join("fit");
    let st = nao_kick()
        .args(["motor", "fit", "--data"])
        .arg(d.join("data.csv"))
        .arg("--out")
        .arg(&f)
        .status()
        .unwrap();
    assert!(st.success());
    let p = read_json(&f.join("params.json"));
    for k in ["T_s", "D", "v_max_rad_s", "delay_s"] {
        assert!(p["RAnkleRoll"][k].as_f64().unwrap() > 0.0, "{k}: {p}");
    }
    // the written motors.toml loads back
    let text = std::fs::read_to_string(f.join("motors.toml")).unwrap();
    assert_eq!(
        nao_kick_sim::motor::model::MotorFile::parse(&text, "m")
            .unwrap()
            .len(),
        11
    );
}

#[test]
fn motor_tools_reject_a_bad_recording_with_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("bad.csv");
    std::fs::write(&data, "trial,time_s,joint,command_rad,measured_rad\n0,0.00,LKneePitch,0.1,0.1\n0,0.01,LElbow,0.1,0.1\n").unwrap();
    let err = failure_stderr(
        nao_kick()
            .args(["motor", "fit", "--data"])
            .arg(&data)
            .arg("--out")
            .arg(dir.path().join("o")),
    );
    assert!(
        err.contains("bad.csv") && err.contains("line 3") && err.contains("joint"),
        "{err}"
    );
}

#[test]
fn stats_royston_prints_h_e_p_and_normal_for_a_csv_and_names_a_bad_cell() {
    let iris =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/stats/iris_setosa.csv");
    let out = nao_kick()
        .args(["stats", "royston", "--csv"])
        .arg(&iris)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // values.md: H 31.518027, e 3.923160, p 2.187653e-6 (5 digits)
    assert!(
        (v["H"].as_f64().unwrap() - 31.518027).abs() < 31.518027 * 5e-6,
        "{v}"
    );
    assert!(
        (v["e"].as_f64().unwrap() - 3.923160).abs() < 3.92316 * 5e-6,
        "{v}"
    );
    assert!(
        (v["p"].as_f64().unwrap() - 2.187653e-6).abs() < 2.187653e-6 * 5e-6,
        "{v}"
    );
    assert_eq!(v["normal"], false);
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "a,b\n1,2\n3,x\n").unwrap();
    let out = nao_kick()
        .args(["stats", "royston", "--csv"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 3") && err.contains("column `b`"),
        "{err}"
    );
}

#[test]
fn gap_demo_writes_report_json_a_loadable_model_and_every_candidates_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gap");
    let o = nao_kick()
        .args(["gap", "--demo", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = read_json(&out.join("report.json"));
    let keys: Vec<&str> = r.as_object().unwrap().keys().map(String::as_str).collect();
    let mut want = vec![
        "baseline",
        "calibration",
        "channel",
        "final",
        "findings",
        "model_out",
        "unexplained",
    ];
    want.sort();
    let mut got = keys.clone();
    got.sort();
    assert_eq!(got, want);
    assert_eq!(r["channel"], "joints");
    assert!(r["baseline"]["rmse"].is_number() && r["baseline"]["heldout_rmse"].is_number());
    assert!(
        r["calibration"]["delay_s"].is_null(),
        "the demo model has no dead time to calibrate"
    );
    let cal = &r["calibration"]["joints"]["LKneePitch"];
    for k in ["T_s", "D", "v_max_rad_s"] {
        assert!(cal[k].is_number(), "{k}: {cal}");
    }
    let f = &r["findings"][0];
    let fk: Vec<&str> = f.as_object().unwrap().keys().map(String::as_str).collect();
    for k in [
        "effect",
        "joints",
        "params",
        "heldout_rmse_before",
        "heldout_rmse_after",
        "evidence",
    ] {
        assert!(fk.contains(&k), "{k} missing in {f}");
    }
    assert_eq!(f["effect"], "delay");
    assert_eq!(r["model_out"], "model.toml");
    for file in [
        "model.toml",
        "report.md",
        "measured.csv",
        "joint_LKneePitch.svg",
    ] {
        assert!(out.join(file).exists(), "{file}");
    }
    // report.md tables every candidate with a verdict: added, passed, or the tests it failed
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let table = md
        .split("## Candidates tried")
        .nth(1)
        .and_then(|t| t.split("\n## ").next())
        .expect("a candidates section");
    let rows: Vec<Vec<&str>> = table
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| joint"))
        .map(|l| l.trim_matches('|').split(" | ").map(str::trim).collect())
        .collect();
    assert!(rows.len() >= 6, "{table}");
    let tests = [
        "ΔBIC not below",
        "held-out ratio above",
        "gain below",
        "parameter too small",
        "the same both ways",
        "within 4 ms of",
        "shorter than the robot's dead time",
        "given up:",
        "no better in training",
        "at the noise floor",
    ];
    for r in &rows {
        assert_eq!(r.len(), 8, "{r:?}");
        let verdict = r[7];
        assert!(
            verdict.starts_with('✓')
                || verdict
                    .split("; ")
                    .all(|v| tests.iter().any(|t| v.starts_with(t))),
            "{r:?}"
        );
    }
    // the robot-wide dead time is the one added on each of the demo's six joints
    let added: Vec<&Vec<&str>> = rows.iter().filter(|r| r[7] == "✓ added").collect();
    assert_eq!(added.len(), 6, "{table}");
    assert!(
        added
            .iter()
            .all(|r| r[1] == "robot-wide" && r[2] == "delay"),
        "{added:?}"
    );
    // the written model runs in the simulator unchanged, and the gap workflow reads its own data
    let st = nao_kick()
        .arg("--model")
        .arg(out.join("model.toml"))
        .args(["stand", "--seconds", "0.5", "--out"])
        .arg(dir.path().join("stand"))
        .status()
        .unwrap();
    assert!(st.success());
    let again = dir.path().join("again");
    let o = nao_kick()
        .arg("--model")
        .arg(out.join("model.toml"))
        .args(["gap", "--measured"])
        .arg(out.join("measured.csv"))
        .arg("--out")
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r2 = read_json(&again.join("report.json"));
    // the second report and the model written from it say which file was tested
    let model_path = out.join("model.toml").display().to_string();
    let md2 = std::fs::read_to_string(again.join("report.md")).unwrap();
    assert!(
        md2.contains(&format!("Model under test: {model_path} (")),
        "{}",
        md2.lines().nth(2).unwrap_or("")
    );
    let first_model = std::fs::read_to_string(out.join("model.toml")).unwrap();
    assert!(
        first_model.contains("[servo.LKneePitch]"),
        "the calibrated servos are written"
    );
    let written = std::fs::read_to_string(again.join("model.toml")).unwrap();
    assert!(
        written.contains(&model_path),
        "{}",
        written.lines().next().unwrap_or("")
    );
    assert!(
        r2["calibration"]["delay_s"].as_f64().unwrap() > 0.02,
        "the extended model has a dead time now: {}",
        r2["calibration"]
    );
}

/// One benchmark data set can be looked into: its CSV, its hidden truth (kept out of the
/// workflow), the full report and the score — and the report is exactly what the workflow gives
/// on the written CSV alone.
#[test]
fn gap_benchmark_case_writes_its_data_and_truth_and_the_csv_alone_gives_the_same_report() {
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("case");
    let o = nao_kick()
        .args(["gap", "--benchmark-case", "4", "--out"])
        .arg(&case)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let hidden = read_json(&case.join("hidden.json"));
    assert_eq!(hidden[0]["effect"], "SensorOffset", "{hidden}");
    let score = read_json(&case.join("score.json"));
    let report = read_json(&case.join("report.json"));
    // the score's findings are the report's
    let named: Vec<(String, String)> = report["findings"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|f| {
            f["joints"]
                .as_array()
                .unwrap()
                .iter()
                .map(|j| {
                    (
                        f["effect"].as_str().unwrap().to_string(),
                        j.as_str().unwrap().to_string(),
                    )
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let found: Vec<(String, String)> = score["found"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|f| {
            f[1].as_array()
                .unwrap()
                .iter()
                .map(|j| {
                    (
                        f[0].as_str().unwrap().to_string(),
                        j.as_str().unwrap().to_string(),
                    )
                })
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(named, found);
    // the workflow on the CSV alone answers the same, to the last digit
    let again = dir.path().join("again");
    let o = nao_kick()
        .args(["gap", "--measured"])
        .arg(case.join("measured.csv"))
        .arg("--out")
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(read_json(&again.join("report.json")), report);
}

#[test]
fn gap_bad_measured_files_get_errors_that_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("trial,time_s,joint,command_rad\n0,0,LKneePitch,0.1\n", "command_rad".to_string(), "line 1"),
        (
            "trial,time_s,joint,command_rad,measured_rad\n0,0,LKnee,0.1,0.1\n",
            "LKnee".to_string(),
            "line 2",
        ),
        (
            "trial,time_s,joint,command_rad,measured_rad\n0,0,LKneePitch,0.1,0.1\n0,0.01,LKneePitch,0.1,0.1\n0,0.005,LKneePitch,0.1,0.1\n",
            "time_s".to_string(),
            "line 4",
        ),
        (
            "trial,time_s,joint,command_rad,measured_rad\n0,0,LKneePitch,0.1,NaN\n",
            "measured_rad".to_string(),
            "line 2",
        ),
    ];
    for (i, (text, what, line)) in cases.iter().enumerate() {
        let p = dir.path().join(format!("bad{i}.csv"));
        std::fs::write(&p, text).unwrap();
        let out = dir.path().join(format!("out{i}"));
        let err = gap_measured_failure(&p, &out);
        assert!(
            err.contains(&format!("bad{i}.csv"))
                && err.contains(line)
                && err.contains(what.as_str()),
            "case {i}: {err}"
        );
        assert!(!out.join("report.json").exists());
    }
}

/// Data in which no joint can be analysed (one joint's readings stay put, the other's command
/// never moves) get an error naming each joint and why, and no report.
#[test]
fn gap_data_in_which_no_joint_follows_its_commands_get_an_error_naming_each_joint() {
    let dir = tempfile::tempdir().unwrap();
    let mut csv = String::from("trial,time_s,joint,command_rad,measured_rad\n");
    for trial in 0..3 {
        for k in 0..100 {
            let step = if (k / 25) % 2 == 0 { 0.6 } else { 0.9 };
            let t = k as f64 * 0.01;
            csv += &format!("{trial},{t:.2},LKneePitch,{step},0.75\n");
            csv += &format!("{trial},{t:.2},RKneePitch,0.8,0.8\n");
        }
    }
    let p = dir.path().join("stuck.csv");
    std::fs::write(&p, csv).unwrap();
    let out = dir.path().join("out");
    let err = gap_measured_failure(&p, &out);
    assert!(
        err.contains("no joint of the data can be analysed"),
        "{err}"
    );
    assert!(
        err.contains("LKneePitch — its readings do not follow its commands"),
        "{err}"
    );
    assert!(
        err.contains("RKneePitch — its command never moves"),
        "{err}"
    );
    assert!(!out.join("report.json").exists());
}

/// A whole robot's log holds joints the model has no motor for (here an arm): it is left out,
/// named with the reason in report.json, and the legs are analysed; an arm the workflow cannot
/// simulate is no unexplained residual.
#[test]
fn gap_leaves_out_a_joint_the_model_has_no_motor_for_and_analyses_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let mut csv = String::from("trial,time_s,joint,command_rad,measured_rad\n");
    for trial in 0..6 {
        // steps through a 30 ms dead time and a first-order lag of 20 ms
        let (mut x, mut u) = (0.7f64, vec![]);
        for k in 0..150 {
            u.push(if (k / 30 + trial) % 2 == 0 { 0.7 } else { 0.95 });
            let target = u[k.max(3) - 3];
            x += (target - x) * (1.0 - (-0.01f64 / 0.02).exp());
            let t = k as f64 * 0.01;
            csv += &format!("{trial},{t:.2},LKneePitch,{},{x:.6}\n", u[k]);
            csv += &format!("{trial},{t:.2},LShoulderPitch,{},{x:.6}\n", u[k]);
        }
    }
    let p = dir.path().join("log.csv");
    std::fs::write(&p, csv).unwrap();
    let out = dir.path().join("out");
    let o = nao_kick()
        .args(["gap", "--measured"])
        .arg(&p)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("left out: LShoulderPitch"), "{stdout}");
    let r = read_json(&out.join("report.json"));
    let reason = r["calibration"]["left_out"]["LShoulderPitch"]
        .as_str()
        .unwrap();
    assert!(reason.contains("no motor parameters"), "{reason}");
    let analysed: Vec<&String> = r["calibration"]["joints"]
        .as_object()
        .unwrap()
        .keys()
        .collect();
    assert_eq!(analysed, ["LKneePitch"]);
    assert_eq!(r["unexplained"], false, "{r}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Joints left out") && md.contains("(1 more left out)"));
}

/// A benchmark run keeps each data set's score as it goes, so that `--resume` after a stop runs
/// only the data sets not yet scored, and ends with the table the whole run gives.
#[test]
fn gap_benchmark_resume_runs_only_the_data_sets_not_yet_scored_and_gives_the_same_table() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let run = |resume: bool| {
        let mut c = nao_kick();
        c.args(["gap", "--benchmark", "1", "--out"]).arg(&out);
        if resume {
            c.arg("--resume");
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (
            String::from_utf8_lossy(&o.stdout).to_string(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let (table, _) = run(false);
    let whole = read_json(&out.join("benchmark.json"));
    let cases = out.join("cases");
    assert!(cases.join("00.json").is_file() && cases.join("effect-free-00.json").is_file());
    // each data set's whole report lies beside its score, in report.json's shape, and names
    // what the score says was found
    for name in ["00", "effect-free-00"] {
        let r = read_json(&cases.join(format!("{name}.report.json")));
        assert_eq!(r["channel"], "joints", "{name}");
        assert!(r["final"]["heldout_rmse"].is_number(), "{name}");
        let named: Vec<serde_json::Value> = r["findings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| serde_json::json!([f["effect"], f["joints"]]))
            .collect();
        let score = read_json(&cases.join(format!("{name}.json")));
        assert_eq!(serde_json::Value::Array(named), score["found"], "{name}");
    }
    // nothing left to run: the same table, times included
    let (again, err) = run(true);
    assert!(err.contains("2 of 2 data sets kept"), "{err}");
    assert_eq!(again, table);
    assert_eq!(read_json(&out.join("benchmark.json")), whole);
    // as after a stop during the effect-free data set: it alone is run again, to the same score
    std::fs::remove_file(cases.join("effect-free-00.json")).unwrap();
    let (_, err) = run(true);
    assert!(err.contains("1 of 2 data sets kept"), "{err}");
    let mut resumed = read_json(&out.join("benchmark.json"));
    let mut whole = whole;
    for v in [&mut resumed, &mut whole] {
        v["cases"][1]["score"]["analyse_s"] = serde_json::Value::Null;
    }
    assert_eq!(resumed, whole);
    // another seed's run does not take these scores
    let err = failure_stderr(
        nao_kick()
            .args([
                "gap",
                "--benchmark",
                "1",
                "--resume",
                "--seed",
                "2",
                "--out",
            ])
            .arg(&out),
    );
    assert!(
        err.contains("00.json") && err.contains("`seed` is 1"),
        "{err}"
    );
}
