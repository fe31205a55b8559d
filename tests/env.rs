//! The kick environment (work in progress): determinism, the action mapping, bad actions.

use nao_kick_env::{ActionMode, EnvError, KickEnv, KickEnvConfig};

#[test]
fn the_zero_offset_action_is_the_imitated_kick_and_episodes_are_deterministic() {
    let mut env = KickEnv::new(KickEnvConfig::default()).unwrap();
    let zero = vec![0.0; env.action_dim()];
    assert_eq!(env.weights_for(&zero).unwrap(), env.base_weights());
    let obs = env.reset(3);
    assert_eq!(obs.len(), 2 + 24);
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
