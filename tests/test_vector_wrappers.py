"""The training wrappers' vector forms (``coopmcl_env.vector_wrappers``) and the native training
path (``coopmcl train --vec native``): env ``i`` of the wrapped native vector env gets exactly
what the single env gets through the ``gym.Wrapper`` chain, resets included, and an action held
over several steps stops early for an env whose episode ends while the others go on.

Small configs keep it fast: the likelihood-field laser model, 100 particles, short episodes.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import coopmcl_env  # noqa: F401  (registers the ids)
from coopmcl_env.vector_wrappers import VectorHoldAction, VectorShapedReward, vector_form, wrap_vector
from coopmcl_env.wrappers import HoldAction, MapCurriculum, ShapedReward
from train.ppo_config import load_hyperparams

#: Episodes of 10 steps: with actions held for 3, the fourth decision ends after one step.
TEN_STEPS = {"filter": {"laser_model": "likelihood_field"}, "particles": 100, "time_limit": 1.0}
RECIPE = [
    (ShapedReward, {"step_cost": 0.02, "success_bonus": 5.0, "sample_error": 1.0}),
    (HoldAction, {"steps": 3}),
]


def assert_same(got, want, where: str) -> None:
    """``got`` is ``want`` exactly: dicts key by key, floats and arrays bit for bit."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), f"{where}: keys {sorted(got)} != {sorted(want)}"
        for key in want:
            assert_same(got[key], want[key], f"{where}[{key}]")
    elif isinstance(want, np.ndarray):
        got = np.asarray(got)
        assert got.dtype == want.dtype and got.shape == want.shape, where
        assert got.tobytes() == want.tobytes(), where
    elif isinstance(want, (bool, np.bool_)):
        assert isinstance(got, (bool, np.bool_)) and bool(got) == bool(want), where
    elif isinstance(want, (float, np.floating)):
        assert isinstance(got, (float, np.floating)), f"{where}: {got!r}"
        assert np.float64(got).tobytes() == np.float64(want).tobytes(), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, (int, np.integer)):
        assert isinstance(got, (int, np.integer)) and int(got) == int(want), where
    else:
        assert got == want, where


def env_info(vector_info: dict, i: int) -> dict:
    """Env ``i``'s own info dict out of a vector info dict (the keys its masks mark)."""
    out = {}
    for key, value in vector_info.items():
        if key.startswith("_") or not vector_info[f"_{key}"][i]:
            continue
        out[key] = env_info(value, i) if isinstance(value, dict) else value[i]
    return out


def row(batch: dict, i: int) -> dict:
    return {key: value[i] for key, value in batch.items()}


def make_pair(env_id: str, n: int, wrappers: list, config: dict):
    native = gym.make_vec(f"coopmcl_env:{env_id}", num_envs=n, vectorization_mode="vector_entry_point",
                          config=config, autoreset_mode=AutoresetMode.DISABLED)
    singles = []
    for _ in range(n):
        env = gym.make(f"coopmcl_env:{env_id}", config=config)
        for cls, kwargs in wrappers:
            env = cls(env, **kwargs)
        singles.append(env)
    return wrap_vector(native.unwrapped, wrappers), singles


@pytest.mark.parametrize(
    ("env_id", "wrappers"),
    [
        ("CoopMCL-Localize-v0", RECIPE),
        ("CoopMCL-Localize-v0", RECIPE[1:] + RECIPE[:1]),  # shaping per decision, outside the hold
        ("CoopMCL-Calibrate-v0",
         [(ShapedReward, {"step_cost": 0.002, "success_bonus": 2.0}), (HoldAction, {"steps": 4})]),
    ],
)
def test_env_i_of_the_wrapped_vector_env_is_the_wrapped_single_env(env_id, wrappers):
    n = 3
    vec, singles = make_pair(env_id, n, wrappers, TEN_STEPS)
    obs, info = vec.reset(seed=7)
    for i, env in enumerate(singles):
        want_obs, want_info = env.reset(seed=7 + i)
        assert_same(row(obs, i), want_obs, f"reset, env {i}: obs")
        assert_same(env_info(info, i), want_info, f"reset, env {i}: info")
    rng = np.random.default_rng(1)
    ends, early = 0, 0
    for t in range(14):
        if t == 1:  # env 1 starts again: its episodes end apart from the others'
            obs, info = vec.reset(options={"reset_mask": np.array([False, True, False])})
            want_obs, want_info = singles[1].reset()
            assert_same(row(obs, 1), want_obs, "masked reset: obs")
            assert_same(env_info(info, 1), want_info, "masked reset: info")
        actions = rng.integers(0, vec.single_action_space.n, size=n)
        obs, rewards, terminations, truncations, info = vec.step(actions)
        ended = terminations | truncations
        for i, env in enumerate(singles):
            where = f"decision {t}, env {i}"
            want_obs, reward, terminated, truncated, want_info = env.step(actions[i])
            assert_same(rewards[i], float(reward), f"{where}: reward")
            assert (bool(terminations[i]), bool(truncations[i])) == (terminated, truncated), where
            assert_same(row(obs, i), want_obs, f"{where}: obs")
            assert_same(env_info(info, i), want_info, f"{where}: info")
        if ended.any():
            ends += int(ended.sum())
            early += int(not ended.all())  # some envs' held steps stopped, the others went on
            obs, info = vec.reset(options={"reset_mask": ended})
            for i in np.flatnonzero(ended):
                want_obs, want_info = singles[i].reset()
                assert_same(row(obs, i), want_obs, f"decision {t}, env {i}: reset obs")
                assert_same(env_info(info, i), want_info, f"decision {t}, env {i}: reset info")
    assert ends >= n and early >= 1


def test_vector_forms_and_their_refusals():
    assert vector_form(ShapedReward) is VectorShapedReward and vector_form(HoldAction) is VectorHoldAction
    assert vector_form(MapCurriculum) is None
    native = gym.make_vec("coopmcl_env:CoopMCL-Localize-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          config=TEN_STEPS, autoreset_mode=AutoresetMode.DISABLED).unwrapped
    with pytest.raises(ValueError, match="MapCurriculum has no vector form"):
        wrap_vector(native, [(MapCurriculum, {})])
    with pytest.raises(ValueError, match="steps must be an integer >= 1"):
        VectorHoldAction(native, steps=0)
    with pytest.raises(ValueError, match="step_cost must be a finite number >= 0"):
        VectorShapedReward(native, step_cost=-1.0)
    same_step = gym.make_vec("coopmcl_env:CoopMCL-Localize-v0", num_envs=2, vectorization_mode="vector_entry_point",
                             config=TEN_STEPS, autoreset_mode=AutoresetMode.SAME_STEP).unwrapped
    with pytest.raises(ValueError, match=r"AutoresetMode\.DISABLED"):
        VectorHoldAction(same_step, steps=3)
    with pytest.raises(ValueError, match=r"step_masked needs AutoresetMode\.DISABLED"):
        same_step.step_masked(np.zeros(2, dtype=np.int64), np.ones(2, dtype=bool))
    native.reset(seed=0)
    native.step_masked(np.zeros(2, dtype=np.int64), np.array([True, False]))
    assert native.envs[0].time == pytest.approx(0.1) and native.envs[1].time == 0.0


# ---------------------------------------------------------------------- the SB3 training path
def _sb3_info(info: dict) -> dict:
    """An SB3 info without what legitimately differs between the paths: the episode's wall
    clock, and its return (``Monitor`` sums float64 rewards, ``VecMonitor`` float32 ones)."""
    out = dict(info)
    if "episode" in out:
        out["episode"] = {k: v for k, v in out["episode"].items() if k not in ("t", "r")}
    return out


@pytest.mark.parametrize(
    ("env_id", "config", "workers"),
    [
        ("CoopMCL-Localize-v0", TEN_STEPS, 0),
        # the robots split over two worker processes (of two robots and one)
        ("CoopMCL-Localize-v0", TEN_STEPS, 2),
        # goal actions last unequally long: the envs' episodes end at different decisions
        ("CoopMCL-Localize-Goal-v0", {**TEN_STEPS, "time_limit": 6.0}, 0),
        ("CoopMCL-Localize-Goal-v0", {**TEN_STEPS, "time_limit": 6.0}, 2),
    ],
)
def test_native_training_envs_are_the_subproc_ones(env_id, config, workers):
    """``make_vec_env(..., "native")`` against the single envs of ``"dummy"`` (what ``"subproc"``
    runs in its workers), with the recipe of ``ppo.yml`` in its interface: observations, rewards,
    dones, infos, terminal observations, reset infos and episode statistics."""
    from stable_baselines3.common.vec_env import VecMonitor

    from train.sb3_vec import SB3VecEnv, ShardedVecEnv
    from train.train_ppo import make_vec_env, resolve_vec

    spec = load_hyperparams(env_id)
    config = spec.config(config)
    assert resolve_vec(spec, "auto", 2) == "native"
    n, seed_base = 3, 1000
    native = make_vec_env(spec, config, n, seed_base, "native", workers)
    dummy = make_vec_env(spec, config, n, seed_base, "dummy")
    assert isinstance(native, VecMonitor) and isinstance(native.venv, ShardedVecEnv if workers else SB3VecEnv)
    for venv in (native, dummy):  # what PPO does: seed, then reset
        venv.seed(seed_base)
    assert_same(native.reset(), dummy.reset(), "reset")
    assert_same(native.venv.reset_infos, dummy.reset_infos, "reset infos")
    rng = np.random.default_rng(2)
    dones_seen = []
    for t in range(12):
        actions = rng.integers(0, native.action_space.n, size=n)
        got, want = native.step(actions), dummy.step(actions)
        assert_same(got[0], want[0], f"step {t}: obs")
        assert_same(got[1], want[1], f"step {t}: rewards")
        assert_same(got[2], want[2], f"step {t}: dones")
        for i in range(n):
            assert_same(_sb3_info(got[3][i]), _sb3_info(want[3][i]), f"step {t}, env {i}: info")
            if want[2][i]:
                assert got[3][i]["episode"]["r"] == pytest.approx(want[3][i]["episode"]["r"], abs=1e-4)
                assert_same(native.venv.reset_infos[i], dummy.reset_infos[i], f"step {t}, env {i}: reset info")
        dones_seen.append(want[2].copy())
    assert np.any(dones_seen)
    if env_id == "CoopMCL-Localize-Goal-v0":  # some envs reset while the others go on
        assert any(d.any() and not d.all() for d in dones_seen)
    native.close()
    dummy.close()


def test_auto_keeps_subproc_for_a_wrapper_without_vector_form(tmp_path):
    from train.train_ppo import TrainingError, resolve_vec

    spec = load_hyperparams("CoopMCL-Localize-v0", "train/hyperparams/ppo_curriculum.yml")
    assert resolve_vec(spec, "auto", 2) in ("subproc", "dummy")
    with pytest.raises(TrainingError, match="MapCurriculum have no vector form"):
        resolve_vec(spec, "native", 2)


def test_a_bad_action_among_the_shards_moves_no_robot_and_names_its_env():
    """One out-of-space action in the second worker's share: refused in PPO's process, naming
    its index among all the robots, before any worker steps; the robots go on as a twin's that
    never got the bad batch."""
    from train.sb3_vec import ShardedVecEnv

    config = {**TEN_STEPS, "observation": {"type": "hypotheses"}}
    envs = [ShardedVecEnv("coopmcl_env:CoopMCL-Localize-v0", 4, 2, config=config) for _ in range(2)]
    for venv in envs:
        venv.seed(5)
        venv.reset()
    bad, twin = envs
    with pytest.raises(ValueError, match=r"actions\[3\] \(env 3\): action 9 is outside the action space Discrete\(5\)"):
        bad.step(np.array([0, 1, 2, 9]))
    with pytest.raises(ValueError, match="one action for each of the 4 envs"):
        bad.step(np.array([0, 1]))
    good = np.array([0, 3, 1, 4])
    got, want = bad.step(good), twin.step(good)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert bad.env_method("robot_state", indices=[3])[0].time == pytest.approx(0.1)
    assert bad.get_attr("np_random_seed", [3, 0]) == [8, 5]
    for venv in envs:
        venv.close()
    assert all(p.exitcode == 0 for p in bad.processes)


def test_a_worker_that_cannot_build_its_envs_is_an_error_here():
    from train.sb3_vec import ShardedVecEnv

    with pytest.raises(ValueError, match="partciles"):
        ShardedVecEnv("coopmcl_env:CoopMCL-Localize-v0", 2, 2, config={"partciles": 10})
    with pytest.raises(ValueError, match=r"workers must be an integer in \[1, num_envs = 2\]"):
        ShardedVecEnv("coopmcl_env:CoopMCL-Localize-v0", 2, 3)


def test_steps_without_observations_are_encoded_when_the_batch_is_read():
    """``step_masked(observe=False)`` builds no observation; the rows it leaves are encoded from
    the envs' states when the batch is next read, as a step that observed would have written them."""
    config = {**TEN_STEPS, "observation": {"type": "hypotheses"}}

    def native():
        env = gym.make_vec("coopmcl_env:CoopMCL-Localize-v0", num_envs=3, vectorization_mode="vector_entry_point",
                           config=config, autoreset_mode=AutoresetMode.DISABLED).unwrapped
        env.reset(seed=4)
        return env

    lazy, eager = native(), native()
    actions = np.array([0, 3, 1])
    for mask in (np.array([True, True, False]), np.array([True, False, True])):
        observation, *_ = lazy.step_masked(actions, mask, observe=False)
        assert observation is None
        eager.step_masked(actions, mask)
    assert np.array_equal(lazy.observations(), eager.observations())
