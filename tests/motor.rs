//! Motor model and identification on the simulated robot and on synthetic data.

use nao_kick_sim::config::{ConfigSource, DEFAULT_WORLD_TOML};
use nao_kick_sim::motor::data::{Recording, Series, Trial};
use nao_kick_sim::motor::identify::{
    fit_joint, fit_joint_and_delay, leg_motors, measure_delays, prediction_errors,
    simulate_delay_experiment, simulate_step_responses, simulate_walking,
};
use nao_kick_sim::motor::model::{simulate, Discretisation, MotorParams};
use nao_kick_sim::{Joint, WorldConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

#[test]
fn the_delay_histogram_mode_is_30_ms_for_every_leg_motor() {
    let rec = simulate_delay_experiment(&WorldConfig::embedded(), &leg_motors(), 100, 7).unwrap();
    let d = measure_delays(&rec);
    assert_eq!(d.len(), 11);
    for (j, s) in d {
        assert_eq!(s.samples_s.len() + s.not_seen, 100, "{}", j.name());
        assert!(
            (s.mode_s - 0.03).abs() < 1e-9,
            "{}: mode {}",
            j.name(),
            s.mode_s
        );
    }
}

#[test]
fn a_joint_configured_at_40_ms_shows_a_40_ms_mode() {
    let text = DEFAULT_WORLD_TOML.replacen(
        "\n[actuator.joints.RKneePitch]\n",
        "\n[actuator.joints.RKneePitch]\ndelay = { delay_s = 0.04 }\n",
        1,
    );
    let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
    let d = measure_delays(
        &simulate_delay_experiment(&cfg, &[Joint::RKneePitch, Joint::LKneePitch], 30, 3).unwrap(),
    );
    assert!((d[&Joint::RKneePitch].mode_s - 0.04).abs() < 1e-9);
    assert!((d[&Joint::LKneePitch].mode_s - 0.03).abs() < 1e-9);
}

/// Step responses of a known model, with 0.05° Gaussian noise and 0.1° quantisation; the fit
/// is told only the data (and the dead time, which the delay experiment measures).
#[test]
fn the_fit_recovers_a_known_second_order_model_from_noisy_quantised_steps() {
    let truth = MotorParams {
        t_s: 0.025,
        d: 0.8,
        k: 1.0,
        v_max_rad_s: 3.0,
        delay_s: 0.03,
        compliance_rad_per_nm: 0.0,
    };
    let disc = Discretisation::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let q = 0.1f64.to_radians();
    let mut rec = Recording::default();
    for (id, h) in [0.05, -0.1, 0.2, -0.3, 0.5, -0.5].iter().enumerate() {
        let mut u = vec![0.2; 10];
        u.extend(vec![0.2 + h; 60]);
        let m = simulate(&truth, &disc, &u, 0.2);
        let measured: Vec<f64> = m
            .iter()
            .map(|v| {
                let noise: f64 = rng.sample(rand_distr::StandardNormal);
                ((v + noise * 0.05f64.to_radians()) / q).round() * q
            })
            .collect();
        let mut joints = BTreeMap::new();
        joints.insert(
            Joint::LKneePitch,
            Series {
                command: u.clone(),
                measured,
            },
        );
        rec.trials.push(Trial {
            id: id as u64,
            time: (0..u.len()).map(|k| k as f64 * 0.01).collect(),
            joints,
            ..Default::default()
        });
    }
    // the dead time is found with the other parameters (0–60 ms in 10 ms steps)
    let candidates: Vec<f64> = (0..=6).map(|k| k as f64 * 0.01).collect();
    let fit = fit_joint_and_delay(&rec, Joint::LKneePitch, &candidates, 1)
        .unwrap()
        .params;
    assert!((fit.delay_s - 0.03).abs() < 1e-9, "delay {}", fit.delay_s);
    println!("fitted {fit:?} against {truth:?}");
    // issue bound: 10 % on T, D and V_max
    assert!(
        (fit.t_s - truth.t_s).abs() < 0.1 * truth.t_s,
        "T {}",
        fit.t_s
    );
    assert!((fit.d - truth.d).abs() < 0.1 * truth.d, "D {}", fit.d);
    assert!(
        (fit.v_max_rad_s - truth.v_max_rad_s).abs() < 0.1 * truth.v_max_rad_s,
        "V {}",
        fit.v_max_rad_s
    );
}

fn fitted_sim_params(cfg: &WorldConfig) -> BTreeMap<Joint, MotorParams> {
    let steps = simulate_step_responses(cfg, &leg_motors(), &[0.05, 0.1, 0.2, 0.4]).unwrap();
    leg_motors()
        .into_iter()
        .map(|j| (j, fit_joint(&steps, j, 0.03, 1).unwrap().params))
        .collect()
}

#[test]
fn on_the_simulated_robot_the_model_predicts_30_ms_ahead_at_the_papers_accuracy_and_beats_both_baselines(
) {
    let cfg = WorldConfig::embedded();
    let params = fitted_sim_params(&cfg);
    let walk = simulate_walking(&cfg, 5.0, 1).unwrap();
    let e = prediction_errors(&walk, &params, 3);
    assert_eq!(e.len(), 11);
    for (j, x) in &e {
        // the paper's Table 1 spans 0.048°–0.363°: "same order" = within 0.02°–0.5°
        assert!(
            (0.02..0.5).contains(&x.model_mean_deg),
            "{}: {}°",
            j.name(),
            x.model_mean_deg
        );
        assert!(
            x.model_mean_deg < x.last_measured_mean_deg,
            "{} loses to last measured",
            j.name()
        );
        assert!(
            x.model_mean_deg < x.command_reached_mean_deg,
            "{} loses to command reached",
            j.name()
        );
    }
}

/// The effect chain (motor model + the simulator's effect configs) reproduces what the simulator
/// does with the same effect: step responses of LKneePitch on the hung-up robot, recorded with
/// one effect switched on in the world config, against the chain's prediction with the plain
/// fit (from effect-free data) plus that effect. Each effect must cut the prediction error at
/// least 3× against the plain fit (it is what the gap workflow relies on).
#[test]
fn the_effect_chain_reproduces_the_simulators_effects_on_step_responses() {
    use nao_kick_sim::effects::EffectSet;
    use nao_kick_sim::motor::chain::JointModel;
    let j = Joint::LKneePitch;
    let heights = [0.05, 0.15, 0.3];
    let clean = simulate_step_responses(&WorldConfig::embedded(), &[j], &heights).unwrap();
    let plain = fit_joint(&clean, j, 0.03, 1).unwrap().params;
    let disc = Discretisation::default();
    let effects = [
        "delay = { delay_s = 0.05 }",
        "backlash = { width_rad = 0.03 }",
        "sensor_offset = { offset_rad = 0.02 }",
        "gain = { k = 0.9 }",
        "velocity_limit = { v_pos_rad_s = 38.82, v_neg_rad_s = 1.5 }",
    ];
    for e in effects {
        let text = DEFAULT_WORLD_TOML.replacen(
            "\n[actuator.joints.LKneePitch]\n",
            &format!("\n[actuator.joints.LKneePitch]\n{e}\n"),
            1,
        );
        // the shipped LKneePitch entry already names a velocity limit; a second one replaces it
        let text = if e.starts_with("velocity_limit") {
            text.replacen(
                "velocity_limit = { v_pos_rad_s = 38.82, v_neg_rad_s = 38.82 }\n",
                "",
                1,
            )
        } else {
            text
        };
        let cfg = WorldConfig::from_toml_str(&text, ConfigSource::default()).unwrap();
        let data = simulate_step_responses(&cfg, &[j], &heights).unwrap();
        let set: EffectSet = toml::from_str(e).unwrap();
        let with = JointModel {
            effects: set,
            ..JointModel::plain(plain)
        };
        let without = JointModel::plain(plain);
        let (mut e_with, mut e_without, mut n) = (0.0, 0.0, 0usize);
        for tr in &data.trials {
            let s = &tr.joints[&j];
            let a = with.predict(&disc, &s.command, s.measured[0]);
            let b = without.predict(&disc, &s.command, s.measured[0]);
            for i in 0..s.measured.len() {
                e_with += (a[i] - s.measured[i]).powi(2);
                e_without += (b[i] - s.measured[i]).powi(2);
                n += 1;
            }
        }
        let (rw, ro) = (
            (e_with / n as f64).sqrt().to_degrees(),
            (e_without / n as f64).sqrt().to_degrees(),
        );
        println!("{e}: RMS with the effect {rw:.3}°, without {ro:.3}°");
        assert!(
            rw * 3.0 < ro,
            "{e}: RMS with the effect {rw:.3}°, without {ro:.3}°"
        );
    }
}
