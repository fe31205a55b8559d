//! The command line: machine-readable outputs and clear errors that write nothing.

use std::path::Path;
use std::process::Command;

fn nao_kick() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nao-kick"))
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn stand_writes_trace_and_summary_with_the_documented_fields() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let st = nao_kick().args(["stand", "--seconds", "1", "--out"]).arg(&out).status().unwrap();
    assert!(st.success());
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["fell"], false);
    for k in ["max_torso_tilt_deg", "sim_seconds", "wall_seconds"] {
        assert!(s[k].is_number(), "{k} missing: {s}");
    }
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let header = trace.lines().next().unwrap();
    for col in ["time_s", "LKneePitch_cmd", "LKneePitch_meas", "LKneePitch_true", "com_z", "torso_pitch", "ball_x"] {
        assert!(header.split(',').any(|c| c == col), "{col} not in header");
    }
    assert_eq!(trace.lines().count(), 102); // header + t = 0 + 100 cycles
}

#[test]
fn stand_without_servos_reports_the_fall() {
    let dir = tempfile::tempdir().unwrap();
    let st = nao_kick().args(["stand", "--seconds", "2", "--no-servos", "--out"]).arg(dir.path()).status().unwrap();
    assert!(st.success());
    assert_eq!(read_json(&dir.path().join("summary.json"))["fell"], true);
}

#[test]
fn ball_reports_rest_distance_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let st = nao_kick().args(["ball", "--speed", "3", "--out"]).arg(dir.path()).status().unwrap();
    assert!(st.success());
    let s = read_json(&dir.path().join("summary.json"));
    assert!(s["rest_distance_m"].as_f64().unwrap() > 4.0);
    assert!(s["rest_time_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_bad_world_config_fails_clearly_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, nao_kick_sim::config::DEFAULT_WORLD_TOML.replace("[turf]", "[turf]\ngrass_height = 3")).unwrap();
    let out = dir.path().join("run");
    let o = nao_kick().arg("--world").arg(&cfg).args(["stand", "--out"]).arg(&out).output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.toml") && err.contains("grass_height"), "{err}");
    assert!(!out.exists(), "nothing may be written on a config error");
}

#[test]
fn bench_json_reports_the_stand_real_time_factor() {
    let o = nao_kick().args(["bench", "--json", "--repeats", "1"]).output().unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["stand_rtf"].as_f64().unwrap() > 1.0, "{v}");
}
