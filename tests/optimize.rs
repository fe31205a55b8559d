//! `nao-kick optimize`: run folder, determinism across thread counts, resume.

use std::path::Path;
use std::process::Command;

fn job(dir: &Path, name: &str, threads: usize, generations: usize) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!("optimizer = \"cmaes\"\nseed = 3\nthreads = {threads}\ngenerations = {generations}\nsigma0 = 0.3\nball_noise_m = 0.0\ncheck_trials = 2\ncheck_ball_noise_m = 0.01\n"),
    )
    .unwrap();
    p
}

fn optimize(args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_nao-kick"))
        .arg("optimize")
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(
        o.stdout
            .split(|b| *b == b'\n')
            .find(|l| l.starts_with(b"{"))
            .unwrap(),
    )
    .unwrap()
}

fn weights(dir: &Path) -> serde_json::Value {
    serde_json::from_str::<serde_json::Value>(
        &std::fs::read_to_string(dir.join("best_weights.json")).unwrap(),
    )
    .unwrap()["weights"]
        .clone()
}

#[test]
fn a_job_writes_its_run_folder_and_is_the_same_on_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    optimize(&[
        "--config".as_ref(),
        job(dir.path(), "j1.toml", 1, 2).as_os_str(),
        "--out".as_ref(),
        a.as_os_str(),
    ]);
    let s = optimize(&[
        "--config".as_ref(),
        job(dir.path(), "j2.toml", 2, 2).as_os_str(),
        "--out".as_ref(),
        b.as_os_str(),
    ]);
    for k in [
        "optimizer",
        "evaluations",
        "wall_seconds",
        "best_distance_m",
        "imitated_distance_m",
        "best_kick",
        "check_trials",
        "check_falls",
        "check_mean_distance_m",
    ] {
        assert!(!s[k].is_null(), "{k} missing: {s}");
    }
    for f in [
        "job.toml",
        "generations.csv",
        "best_weights.json",
        "best_kick.toml",
        "checkpoint.json",
        "convergence.svg",
        "summary.json",
    ] {
        assert!(b.join(f).exists(), "{f}");
    }
    assert_eq!(weights(&a), weights(&b));
}

#[test]
fn a_resumed_job_ends_where_the_uninterrupted_one_does() {
    let dir = tempfile::tempdir().unwrap();
    let (full, part) = (dir.path().join("full"), dir.path().join("part"));
    optimize(&[
        "--config".as_ref(),
        job(dir.path(), "f.toml", 2, 3).as_os_str(),
        "--out".as_ref(),
        full.as_os_str(),
    ]);
    optimize(&[
        "--config".as_ref(),
        job(dir.path(), "p.toml", 2, 2).as_os_str(),
        "--out".as_ref(),
        part.as_os_str(),
    ]);
    // extend the stopped job to 3 generations and go on from its checkpoint
    let jt = part.join("job.toml");
    let text = std::fs::read_to_string(&jt)
        .unwrap()
        .replace("generations = 2", "generations = 3");
    std::fs::write(&jt, text).unwrap();
    optimize(&["--resume".as_ref(), part.as_os_str()]);
    assert_eq!(weights(&full), weights(&part));
}

#[test]
fn a_bad_job_file_is_named_with_its_field() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, "optimizer = \"sgd\"\nseed = 1\nthreads = 2\ngenerations = 2\nsigma0 = 0.3\ncheck_trials = 2\ncheck_ball_noise_m = 0.01\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_nao-kick"))
        .args(["optimize", "--config"])
        .arg(&p)
        .arg("--out")
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("bad.toml") && e.contains("optimizer"), "{e}");
}
