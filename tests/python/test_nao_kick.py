"""The Python package nao_kick: Gymnasium env, vector env, evaluate_batch, optimisers, pickling."""

import copy
import os
import pickle
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
nao_kick = pytest.importorskip("nao_kick")

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def env():
    e = gym.make("nao_kick/Kick-v0")
    yield e
    e.close()


def test_spaces_are_float32_boxes_and_the_gymnasium_checker_passes_without_warnings(env):
    from gymnasium.utils.env_checker import check_env

    assert env.action_space.dtype == np.float32 and env.observation_space.dtype == np.float32
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_stable_baselines3_checker_passes_where_installed(env):
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(env.unwrapped, warn=True)


def test_reset_and_step_return_the_gymnasium_types_and_fresh_objects(env):
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape and isinstance(info, dict)
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    o1, r, terminated, truncated, i1 = env.step(a)
    assert type(r) is float and terminated is True and truncated is False
    assert i1["fell"] is False and i1["hit"] is True and r > 0.3
    env.reset(seed=3)
    o2, _, _, _, i2 = env.step(a)
    assert o1 is not o2 and i1 is not i2 and i1["ball_rest"] is not i2["ball_rest"]
    # per-cycle PI² costs come as arrays over the 10 ms cycles
    assert i1["step_activations"].shape == (i1["step_effort"].shape[0], 30)


def test_the_same_seed_and_action_give_the_same_reward_and_other_seeds_move_the_ball():
    env = nao_kick.KickEnv(ball_noise_m=0.01)
    a = np.full(env.action_space.shape, 0.2)
    rewards, observations = [], []
    for seed in (11, 11, 12):
        obs, _ = env.reset(seed=seed)
        observations.append(obs)
        rewards.append(env.step(a)[1])
    assert rewards[0] == rewards[1] and np.array_equal(observations[0], observations[1])
    assert not np.array_equal(observations[0], observations[2])


def test_an_env_pickles_and_deep_copies_to_an_equal_env():
    env = nao_kick.KickEnv(ball_noise_m=0.01, leg="left")
    env.reset(seed=4)
    a = np.full(env.action_space.shape, -0.1)
    twin = pickle.loads(pickle.dumps(env))
    deep = copy.deepcopy(env)
    expected = env.step(a)[1]
    for e in (twin, deep):
        assert e.rust.options() == {"ball_noise_m": 0.01, "leg": "left"}
        e.reset(seed=4)
        assert e.step(a)[1] == expected
    env.close()
    env.close()  # twice is fine


def test_bad_actions_raise_value_errors_and_the_env_keeps_working(env):
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"shape \(90,\)"):
        env.step(np.zeros(89))
    bad = np.zeros(90)
    bad[5] = np.nan
    with pytest.raises(ValueError, match=r"action\[5\]"):
        env.step(bad)
    bad[5] = np.inf
    with pytest.raises(ValueError):
        env.step(bad)
    _, r, *_ = env.step(np.zeros(90))
    assert np.isfinite(r)


def test_bad_options_are_value_errors_naming_the_option():
    with pytest.raises(ValueError, match="unknown option `bal_noise`"):
        nao_kick.KickEnv(bal_noise=0.1)
    with pytest.raises(ValueError, match="leg"):
        nao_kick.KickEnv(leg="middle")
    with pytest.raises(ValueError, match="world"):
        nao_kick.KickEnv(world="/nonexistent/world.toml")
    with pytest.raises(ValueError, match="reset option"):
        nao_kick.KickEnv().reset(seed=1, options={"ball": 1})


def test_the_command_lines_config_and_kick_files_load():
    env = nao_kick.KickEnv(world=str(ROOT / "configs/world.toml"), kick=str(ROOT / "configs/kicks/sim_forward.toml"))
    env.reset(seed=0)
    assert env.step(np.zeros(env.action_space.shape))[1] > 0.3
    a = np.full(env.action_space.shape, 0.3)
    text = env.kick_file(a)
    assert "[dmp" in text and "weights" in text
    # the kick file (as a run folder's best_kick.toml) centres a new env: its zero action is `a`
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "best_kick.toml"
        path.write_text(text)
        env2 = nao_kick.KickEnv(kick=str(path))
        assert np.allclose(env2.rust.base_weights(), env.rust.weights_for(a))
        env.reset(seed=0)
        env2.reset(seed=0)
        assert env2.step(np.zeros(90))[1] == pytest.approx(env.step(a)[1], abs=1e-9)


def test_a_reset_context_moves_the_ball_and_a_slower_kick_goes_less_far():
    env = nao_kick.KickEnv()
    nominal, _ = env.reset(seed=2)
    far = env.step(np.zeros(90))[1]
    moved, _ = env.reset(seed=2, options={"ball_offset_m": (0.08, 0.0)})
    assert moved[0] == pytest.approx(nominal[0] + 0.08, abs=1e-5)
    env.reset(seed=2, options={"speed": 0.5})
    obs_speed = env.step(np.zeros(90))
    assert obs_speed[0][2] == pytest.approx(0.5) and obs_speed[1] < far


def test_evaluate_batch_matches_single_steps_and_does_not_depend_on_threads():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, size=(4, 90))
    r2, infos = nao_kick.evaluate_batch(actions, seed=5, threads=2, ball_noise_m=0.01)
    r1, _ = nao_kick.evaluate_batch(actions, seed=5, threads=1, ball_noise_m=0.01)
    assert np.array_equal(r1, r2) and len(infos) == 4
    env = nao_kick.RustKickEnv(ball_noise_m=0.01)
    for i, a in enumerate(actions):
        env.reset(nao_kick.evaluation_seed(5, 0, i))
        assert env.step(a)[0] == r2[i]
    with pytest.raises(ValueError, match="columns"):
        nao_kick.evaluate_batch(actions[:, :10], seed=5)
    bad = actions.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"row 1"):
        nao_kick.evaluate_batch(bad, seed=5, ball_noise_m=0.01)


def test_the_vector_env_runs_the_batch_in_rust_and_matches_the_single_env():
    venv = gym.make_vec("nao_kick/Kick-v0", num_envs=3, vectorization_mode="vector_entry_point", ball_noise_m=0.01)
    obs, info = venv.reset(seed=8)
    assert obs.shape == (3, 28) and obs.dtype == np.float32
    actions = np.zeros((3, 90), dtype=np.float32)
    batch_seed = int(info["batch_seed"][0])
    nxt, rewards, term, trunc, vinfo = venv.step(actions)
    assert term.all() and not trunc.any() and rewards.shape == (3,)
    assert np.array_equal(vinfo["final_obs"], obs) and not np.array_equal(nxt, obs)
    single = nao_kick.RustKickEnv(ball_noise_m=0.01)
    for i in range(3):
        single.reset(nao_kick.evaluation_seed(batch_seed, 0, i))
        assert single.step(np.zeros(90))[0] == rewards[i]
    with pytest.raises(ValueError):
        venv.step(np.zeros((2, 90)))
    venv.close()


def test_the_rust_cmaes_minimises_a_sphere_through_ask_and_tell():
    es = nao_kick.CMAES(np.full(8, 3.0), 1.0, seed=2)
    with pytest.raises(ValueError, match="ask"):
        es.tell(np.zeros(10))
    while es.stop() is None and es.evaluations < 20000:
        x = es.ask()
        es.tell(np.sum(x * x, axis=1))
    x, f = es.best()
    assert f < 1e-8 and es.stop() is not None
    # state round-trip: a restored optimiser asks the same next generation
    es2 = nao_kick.CMAES(np.full(5, 1.0), 0.5, seed=3)
    for _ in range(5):
        x = es2.ask()
        es2.tell(np.sum(x * x, axis=1))
    twin = nao_kick.CMAES.from_json(es2.to_json())
    assert np.array_equal(twin.ask(), es2.ask())


def test_the_rust_pibb_reduces_a_sphere():
    # learning rate 0.5: with the full covariance update (1.0) and 10 samples the exploration
    # collapses early in 4-D (measured: best 4.9 after 100 generations vs 1e-15 at 0.5)
    opt = nao_kick.PIBB(np.full(4, 2.0), 0.5, seed=1, population=10, learning_rate=0.5)
    for _ in range(60):
        x = opt.ask()
        opt.tell(np.sum(x * x, axis=1))
    assert opt.best()[1] < 1e-6


def test_the_ray_example_matches_the_in_process_evaluator_and_survives_a_dying_worker(monkeypatch):
    ray = pytest.importorskip("ray")
    import tempfile

    # a short temp dir: Ray's socket paths must stay under 108 bytes
    tmp = tempfile.mkdtemp(prefix="nkray")
    monkeypatch.setenv("HOME", tmp)
    ray.init(num_cpus=2, include_dashboard=False, _temp_dir=tmp, log_to_driver=False)
    try:
        from nao_kick.distributed import RayEvaluator

        import importlib.util

        spec = importlib.util.spec_from_file_location("ray_cmaes", ROOT / "env/examples/ray_cmaes.py")
        example = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(example)
        ev = RayEvaluator(num_workers=2, ball_noise_m=0.01)
        best_ray = example.optimise(ev.evaluate, generations=3, seed=1)
        local = lambda a, s: nao_kick.evaluate_batch(a, s, threads=2, ball_noise_m=0.01)
        best_local = example.optimise(local, generations=3, seed=1)
        assert best_ray == best_local
        # a worker dies mid-generation: it is replaced and the generation completes identically
        actions = np.zeros((4, 90))
        expected, _ = local(actions, 7)
        ev.inject_crash_at(2)
        got, _ = ev.evaluate(actions, 7)
        assert ev.replaced == 1 and np.array_equal(got, expected)
        ev.shutdown()
    finally:
        ray.shutdown()
