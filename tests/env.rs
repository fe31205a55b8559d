//! The kick environment: determinism, the action mapping, bad actions, contexts, domain
//! randomisation, per-step costs and the batch evaluator.

use nao_kick_env::{ActionMode, BatchEvaluator, EnvError, KickContext, KickEnv, KickEnvConfig};

#[test]
fn the_zero_offset_action_is_the_imitated_kick_and_episodes_are_deterministic() {
    let mut env = KickEnv::new(KickEnvConfig::default()).unwrap();
    let zero = vec![0.0; env.action_dim()];
    assert_eq!(env.weights_for(&zero).unwrap(), env.base_weights());
    let obs = env.reset(3);
    assert_eq!(obs.len(), env.observation_dim());
    assert_eq!(obs[2], 1.0, "nominal speed in the observation");
    let a = env.step(&zero).unwrap();
    env.reset(3);
    let b = env.step(&zero).unwrap();
    assert!(a.terminated && !a.truncated);
    assert!(a.reward.is_finite());
    assert_eq!(a.reward.to_bits(), b.reward.to_bits());
    assert!(
        a.info.outcome.as_ref().unwrap().fell.is_none(),
        "{:?}",
        a.info
    );
}

#[test]
fn bad_actions_are_errors_and_leave_the_env_usable() {
    let mut env = KickEnv::new(KickEnvConfig::default()).unwrap();
    let d = env.action_dim();
    env.reset(1);
    assert!(matches!(
        env.step(&vec![0.0; d - 1]),
        Err(EnvError::BadAction(_))
    ));
    let mut nan = vec![0.0; d];
    nan[7] = f64::NAN;
    let e = env.step(&nan).unwrap_err().to_string();
    assert!(e.contains("action[7]"), "{e}");
    nan[7] = f64::INFINITY;
    assert!(env.step(&nan).is_err());
    env.reset(1);
    assert!(env.step(&vec![0.0; d]).unwrap().reward.is_finite());
}

#[test]
fn absurd_finite_weights_end_in_a_finite_penalised_reward() {
    let cfg = KickEnvConfig {
        action: ActionMode::Raw,
        ..Default::default()
    };
    let mut env = KickEnv::new(cfg).unwrap();
    let d = env.action_dim();
    env.reset(2);
    let r = env.step(&vec![1e6; d]).unwrap();
    assert!(r.reward.is_finite());
    assert!(r.reward <= 0.0, "{:?}", r.info);
}

#[test]
fn a_context_moves_the_ball_and_the_kick_follows_it() {
    let mut env = KickEnv::new(KickEnvConfig::default()).unwrap();
    let zero = vec![0.0; env.action_dim()];
    let nominal = env.reset(1);
    let c = KickContext {
        ball_offset_m: [0.08, 0.0],
        speed: 1.0,
    };
    let moved = env.reset_with(1, c).unwrap();
    // the observation's ball position moves by the offset (to float precision of the world)
    assert!((moved[0] - nominal[0] - 0.08).abs() < 1e-6 && (moved[1] - nominal[1]).abs() < 1e-6);
    let r = env.step(&zero).unwrap();
    let o = r.info.outcome.as_ref().unwrap();
    assert!(o.hit && o.fell.is_none(), "{o:?}");
    // the foot meets the ball at strike speed (the DMP's goal velocity is ≈ 2.3 m/s; the
    // lagging servos reach less): above 1 m/s, below 3
    assert!(
        o.foot_contact_speed_m_s > 1.0 && o.foot_contact_speed_m_s < 3.0,
        "{o:?}"
    );
    assert_eq!(r.info.context, c);
    // a slower kick goes less far
    env.reset_with(
        1,
        KickContext {
            speed: 0.5,
            ..Default::default()
        },
    )
    .unwrap();
    let slow = env.step(&zero).unwrap();
    env.reset(1);
    let full = env.step(&zero).unwrap();
    assert!(
        slow.info.distance_term < full.info.distance_term,
        "{} vs {}",
        slow.info.distance_term,
        full.info.distance_term
    );
    assert!(env
        .reset_with(
            1,
            KickContext {
                speed: f64::NAN,
                ..Default::default()
            }
        )
        .is_err());
}

#[test]
fn domain_randomisation_is_seeded_and_changes_the_episode() {
    let cfg = KickEnvConfig {
        ball_noise_m: 0.01,
        motor_spread: 0.2,
        turf_spread: 0.3,
        ..Default::default()
    };
    let mut env = KickEnv::new(cfg).unwrap();
    let zero = vec![0.0; env.action_dim()];
    let mut rewards = Vec::new();
    for seed in [5, 5, 6] {
        env.reset(seed);
        rewards.push(env.step(&zero).unwrap().reward);
    }
    assert_eq!(rewards[0].to_bits(), rewards[1].to_bits());
    assert_ne!(rewards[0].to_bits(), rewards[2].to_bits());
    let bad = KickEnvConfig {
        motor_spread: 1.5,
        ..Default::default()
    };
    let e = KickEnv::new(bad)
        .err()
        .expect("a spread ≥ 1 is refused")
        .to_string();
    assert!(e.contains("motor_spread"), "{e}");
}

#[test]
fn each_step_reports_per_cycle_costs_with_the_dmp_activations() {
    let mut env = KickEnv::new(KickEnvConfig::default()).unwrap();
    env.reset(2);
    let r = env.step(&vec![0.0; env.action_dim()]).unwrap();
    let c = &r.info.step_costs;
    let o = r.info.outcome.as_ref().unwrap();
    // one entry per 10 ms cycle of the motion
    assert!(c.len() > 300, "{} cycles", c.len());
    assert!(c
        .iter()
        .all(|s| s.effort.is_finite() && s.effort >= 0.0 && s.zmp_outside_m >= 0.0));
    let max_out = c.iter().map(|s| s.zmp_outside_m).fold(0.0, f64::max);
    assert!((max_out - o.max_zmp_outside_m).abs() < 1e-12);
    // normalised activations sum to 1 while the DMP runs, and are 0 before it starts
    let during: Vec<_> = c
        .iter()
        .filter(|s| s.activations.iter().sum::<f64>() > 0.0)
        .collect();
    assert!(!during.is_empty());
    assert!(during
        .iter()
        .all(|s| (s.activations.iter().sum::<f64>() - 1.0).abs() < 1e-9));
    assert!(c[0].activations.iter().all(|a| *a == 0.0));
}

#[test]
fn the_batch_evaluator_matches_single_steps_on_one_and_two_threads() {
    let cfg = KickEnvConfig {
        ball_noise_m: 0.01,
        ..Default::default()
    };
    let b1 = BatchEvaluator::new(cfg.clone(), 1).unwrap();
    let b2 = BatchEvaluator::new(cfg.clone(), 2).unwrap();
    let d = b1.action_dim();
    let actions: Vec<Vec<f64>> = (0..4).map(|i| vec![0.1 * i as f64; d]).collect();
    let r1 = b1.evaluate(&actions, 9).unwrap();
    let r2 = b2.evaluate(&actions, 9).unwrap();
    let mut env = KickEnv::new(cfg).unwrap();
    for (i, a) in actions.iter().enumerate() {
        env.reset(nao_kick_optim::seed::evaluation_seed(9, 0, i as u64));
        let single = env.step(a).unwrap().reward;
        assert_eq!(r1[i].reward.to_bits(), single.to_bits(), "row {i}");
        assert_eq!(r2[i].reward.to_bits(), single.to_bits(), "row {i}");
    }
    let mut bad = actions.clone();
    bad[2][3] = f64::NAN;
    let e = b2.evaluate(&bad, 9).unwrap_err().to_string();
    assert!(e.contains("row 2") && e.contains("action[3]"), "{e}");
    assert!(
        b2.evaluate(&actions[..1], 9).is_ok(),
        "usable after the error"
    );
}
