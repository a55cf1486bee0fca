"""The native vector env (``coopmcl_env.envs.vector``) and its SB3 adapter (``train.sb3_vec``).

Gymnasium has no checker for vector envs, so the API checks are written here for every
registered id: batched spaces, reset and step within them, the vector info dicts, autoreset in
each mode, seeding, close. Then the equivalence with the single env bit for bit (env ``i`` of a
vector env seeded ``s`` is ``gym.make(id)`` seeded ``s + i``, resets included), the refused
inputs (refused before any robot moves), and SB3's conventions and a short PPO run.

Small configs keep it fast: the likelihood-field laser model (the beam model builds a range
table once per process), 100 particles, episodes of a few steps.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

import coopmcl_env  # noqa: F401  (registers the ids)
from coopmcl_env.envs.localize import LocalizeEnv
from coopmcl_env.envs.vector import CoopMCLVectorEnv

ENV_IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("CoopMCL-"))
#: Episodes of 5 steps (0.5 s at dt = 0.1 s).
SHORT = {"filter": {"laser_model": "likelihood_field"}, "particles": 100, "time_limit": 0.5}
#: Episodes of 10 steps, for the equivalence runs.
TEN_STEPS = {**SHORT, "time_limit": 1.0}


def make_vec(env_id: str, num_envs: int, config: dict | None = None, **kwargs) -> CoopMCLVectorEnv:
    envs = gym.make_vec(
        f"coopmcl_env:{env_id}",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        config=SHORT if config is None else config,
        **kwargs,
    )
    assert isinstance(envs, CoopMCLVectorEnv)
    return envs


# ---------------------------------------------------------------------- exact comparisons
def assert_same_value(got, want, where: str) -> None:
    """``got`` (from a vector info array) is ``want`` (a single env's info value) exactly."""
    if want is None or isinstance(want, str):
        assert got == want, where
    elif isinstance(want, (bool, np.bool_)):
        assert isinstance(got, (bool, np.bool_)) and bool(got) == bool(want), where
    elif isinstance(want, (int, np.integer)):
        assert isinstance(got, (int, np.integer)) and int(got) == int(want), where
    elif isinstance(want, (float, np.floating)):
        assert isinstance(got, (float, np.floating)), where
        assert np.float64(got).tobytes() == np.float64(want).tobytes(), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, np.ndarray):
        assert got.dtype == want.dtype and got.shape == want.shape and got.tobytes() == want.tobytes(), where
    else:
        assert got == want, where


def assert_env_info(vector_info: dict, i: int, want: dict, where: str = "info") -> None:
    """Env ``i``'s entries of a vector info dict are exactly the single env's ``want``."""
    have = {k for k in vector_info if not k.startswith("_") and vector_info[f"_{k}"][i]}
    assert have - {"final_obs", "final_info"} == set(want), where
    for key, value in want.items():
        if isinstance(value, dict):
            assert_env_info(vector_info[key], i, value, f"{where}[{key!r}]")
        else:
            assert_same_value(vector_info[key][i], value, f"{where}[{key!r}] of env {i}")


def row(batch, i: int):
    return {k: v[i] for k, v in batch.items()} if isinstance(batch, dict) else batch[i]


def assert_same_obs(got, want, where: str = "obs") -> None:
    if isinstance(want, dict):
        assert set(got) == set(want), where
        for key in want:
            assert_same_obs(got[key], want[key], f"{where}[{key!r}]")
    else:
        got = np.asarray(got)
        assert got.dtype == want.dtype and got.shape == want.shape, where
        assert got.tobytes() == want.tobytes(), where


def assert_same_step(a: tuple, b: tuple) -> None:
    """Two vector step (or reset) results are identical."""
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, dict) and not isinstance(y, dict):
            raise AssertionError("different structure")
        _assert_same_tree(x, y)


def _assert_same_tree(x, y) -> None:
    if isinstance(x, dict):
        assert set(x) == set(y)
        for key in x:
            _assert_same_tree(x[key], y[key])
    elif isinstance(x, np.ndarray) and x.dtype == object:
        assert x.shape == y.shape
        for u, v in zip(x, y, strict=True):
            _assert_same_tree(u, v)
    elif isinstance(x, np.ndarray):
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    else:
        assert x == y or (x != x and y != y)


# ---------------------------------------------------------------------- the API, every id
def _clock_reads_zero(obs, rows) -> bool:
    """The belief observation's clock (summary field 10) at 0 in ``rows``; the hypotheses vector
    carries it among its frame-free fields, checked through ``info["time_s"]`` instead."""
    return not isinstance(obs, dict) or bool(np.all(obs["summary"][rows, 10] == 0.0))


def _check_vector_info(info: dict, n: int, top: bool = True) -> None:
    """Gymnasium's vector info layout: arrays over the envs, each with its ``_key`` mask."""
    if top:
        assert info["is_success"].dtype == np.bool_ and info["_is_success"].all()
    for key, value in info.items():
        if key.startswith("_"):
            assert value.dtype == np.bool_ and value.shape == (n,) and key[1:] in info, key
        else:
            assert f"_{key}" in info, key
            if isinstance(value, dict):
                _check_vector_info(value, n, top=False)
            else:
                assert value.shape == (n,) or key == "final_obs" or value.shape[0] == n, key


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_env_api(env_id):
    """Spaces, reset and step, both autoreset modes and seeding, for every registered id."""
    n = 2
    nxt = make_vec(env_id, n)
    same = make_vec(env_id, n, autoreset_mode="SameStep")
    single = gym.make(f"coopmcl_env:{env_id}", config=SHORT)
    assert nxt.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert same.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert nxt.spec.id == env_id and nxt.num_envs == n
    # spaces: the single env's, batched
    assert nxt.single_observation_space == single.observation_space
    assert nxt.single_action_space == single.action_space
    assert nxt.observation_space == gym.vector.utils.batch_space(single.observation_space, n)
    assert nxt.action_space == gym.vector.utils.batch_space(single.action_space, n)
    assert isinstance(nxt.action_space, spaces.MultiDiscrete) and nxt.action_space.shape == (n,)

    obs, info = nxt.reset(seed=5)
    obs_same, info_same = same.reset(seed=5)
    assert nxt.observation_space.contains(obs)
    assert_same_step((obs, info), (obs_same, info_same))  # same seed, same start (seeding)
    assert nxt.np_random_seed == (5, 6)
    _check_vector_info(info, n)
    rows = obs["summary"] if isinstance(obs, dict) else obs
    assert not np.array_equal(rows[0], rows[1])  # seeds 5 and 6 differ

    nxt.action_space.seed(0)
    ended = np.zeros(n, dtype=bool)  # NEXT_STEP: ended at the last step, reset at this one
    reset_seen = np.zeros(n, dtype=bool)
    apart = False  # the two modes part at the first end: SAME_STEP resets one step earlier
    for _ in range(7):  # the 5-step episodes end at step 4 (0-based) unless localized earlier
        actions = nxt.action_space.sample()
        obs, rewards, terminations, truncations, info = nxt.step(actions)
        same_obs, same_rewards, same_terminations, same_truncations, same_info = same.step(actions)
        for out in ((obs, rewards, terminations, truncations, info), (same_obs, same_rewards, same_terminations,
                                                                        same_truncations, same_info)):
            assert nxt.observation_space.contains(out[0])
            assert out[1].dtype == np.float64 and out[1].shape == (n,)
            assert out[2].dtype == out[3].dtype == np.bool_ and out[2].shape == out[3].shape == (n,)
            assert not np.any(out[2] & out[3])
            _check_vector_info(out[4], n)
        done = terminations | truncations
        if ended.any():  # NEXT_STEP: the step after the end is the reset, with reward 0
            assert np.all(rewards[ended] == 0.0) and not done[ended].any()
            assert np.all(info["time_s"][ended] == 0.0) and _clock_reads_zero(obs, ended)
            reset_seen |= ended
        same_done = same_terminations | same_truncations
        if same_done.any():  # SAME_STEP: the last observation and info in final_*, the new episode's in obs
            assert np.array_equal(same_info["_final_obs"], same_done)
            assert np.array_equal(same_info["_final_info"], same_done)
            for i in np.flatnonzero(same_done):
                assert same.single_observation_space.contains(same_info["final_obs"][i])
                assert same_info["time_s"][i] == 0.0 and _clock_reads_zero(same_obs, [i])
                assert same_info["final_info"]["time_s"][i] > 0.0
        else:
            assert "final_obs" not in same_info and "final_info" not in same_info
        if not apart:  # until then both modes step the same envs alike
            assert np.array_equal(same_done, done)
            if done.any():
                for i in np.flatnonzero(done):
                    assert_same_obs(same_info["final_obs"][i], row(obs, i))
                    assert_same_value(same_info["final_info"]["time_s"][i], float(info["time_s"][i]), "time")
                apart = True
            else:
                assert_same_step((obs, rewards, info), (same_obs, same_rewards, same_info))
        ended = done
    assert reset_seen.all()
    nxt.close()
    same.close()
    assert nxt.closed
    with pytest.raises(RuntimeError, match="closed"):
        nxt.step(np.zeros(n, dtype=np.int64))
    nxt.close()  # twice is harmless


def test_seeds_as_a_list_and_none():
    envs = make_vec("CoopMCL-Localize-v0", 3)
    a, _ = envs.reset(seed=[10, None, 12])
    assert envs.np_random_seed[0] == 10 and envs.np_random_seed[2] == 12
    b, _ = envs.reset(seed=10)
    for key in a:
        assert np.array_equal(a[key][0], b[key][0]) and np.array_equal(a[key][2], b[key][2])
    with pytest.raises(ValueError, match="one per env"):
        envs.reset(seed=[1, 2])
    with pytest.raises(ValueError, match=r"seed\[1\] \(env 1\)"):
        envs.reset(seed=[1, 2.5, 3])


def test_reset_options_and_reset_mask():
    envs = make_vec("CoopMCL-Localize-v0", 3)
    _, info = envs.reset(seed=0)
    pose = envs.envs[1].world.true_pose.copy()  # a free pose
    envs.reset(seed=1, options={"pose": pose.tolist()})
    for env in envs.envs:
        assert np.array_equal(env.world.true_pose, pose)
    for _ in range(2):
        envs.step(np.zeros(3, dtype=np.int64))
    options = {"reset_mask": np.array([False, True, False])}
    _, info = envs.reset(options=options)
    assert "reset_mask" in options  # the caller's dict is left alone
    assert np.array_equal(info["_time_s"], [False, True, False]) and info["time_s"][1] == 0.0
    times = [env.time for env in envs.envs]
    assert times[1] == 0.0 and times[0] == times[2] > 0
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": np.array([1, 0, 1])})
    with pytest.raises(ValueError, match="at least one"):
        envs.reset(options={"reset_mask": np.zeros(3, dtype=bool)})


def test_disabled_autoreset_needs_a_masked_reset():
    envs = make_vec("CoopMCL-Localize-v0", 2, autoreset_mode=AutoresetMode.DISABLED)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.DISABLED
    envs.reset(seed=0)
    envs.reset(seed=[None, 1], options={"reset_mask": np.array([False, True])})  # env 1 one step behind
    envs.step(np.zeros(2, dtype=np.int64))
    envs.reset(options={"reset_mask": np.array([False, True])})
    for _ in range(4):
        *_, truncations, _ = envs.step(np.zeros(2, dtype=np.int64))
    assert truncations.tolist() == [True, False]
    with pytest.raises(ValueError, match=r"envs \[0\] have ended"):
        envs.step(np.zeros(2, dtype=np.int64))
    _, info = envs.reset(options={"reset_mask": np.array([True, False])})
    assert info["_time_s"].tolist() == [True, False]
    envs.step(np.zeros(2, dtype=np.int64))


def test_step_before_reset_and_render():
    envs = CoopMCLVectorEnv(LocalizeEnv, 2, config=SHORT, render_mode="rgb_array")
    assert repr(envs) == "CoopMCLVectorEnv(LocalizeEnv, num_envs=2)"
    with pytest.raises(gym.error.ResetNeeded):
        envs.step(np.zeros(2, dtype=np.int64))
    envs.reset(seed=0)
    frames = envs.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert all(f.dtype == np.uint8 and f.ndim == 3 for f in frames)
    assert envs.get_attr("time") == (0.0, 0.0)
    envs.set_attr("marker", [1, 2])
    assert envs.get_attr("marker", indices=[1]) == (2,)
    assert envs.call("is_localized") == (False, False)
    envs.close()


def test_construction_by_id_class_and_variant():
    by_id = CoopMCLVectorEnv("CoopMCL-Localize-LaserOnly-v0", 1, config={"cameras": {"negative": False}, **SHORT})
    assert by_id.config["cameras"]["enabled"] is False and by_id.config["cameras"]["negative"] is False
    by_make_vec = make_vec("CoopMCL-Localize-LaserOnly-v0", 1, config={"cameras": {"negative": False}, **SHORT})
    assert by_make_vec.config == by_id.config == gym.make(
        "coopmcl_env:CoopMCL-Localize-LaserOnly-v0", config={"cameras": {"negative": False}, **SHORT}
    ).unwrapped.config
    by_class = CoopMCLVectorEnv(LocalizeEnv, 1, config=SHORT)
    assert by_class.config["cameras"]["enabled"] is True
    with pytest.raises(ValueError, match="unknown env id"):
        CoopMCLVectorEnv("CoopMCL-Nope-v0", 1)
    with pytest.raises(ValueError, match="autoreset_mode"):
        CoopMCLVectorEnv(LocalizeEnv, 1, config=SHORT, autoreset_mode="sometimes")


def test_vector_info_arrays_are_typed_by_all_the_envs_values():
    """One type over the envs: a typed array (as Gymnasium's ``_add_info``); mixed types (a
    calibration's ``floor_rms_m``: None, then a float) an object array, so nothing is cast."""
    from coopmcl_env.envs.vector import _batch_infos

    info = _batch_infos(
        3,
        [
            (0, {"rms": None, "n": 1, "ok": True, "terms": {"a": 0.5}, "cam": "cam1"}),
            (2, {"rms": 0.25, "n": 2, "ok": False, "terms": {"a": 1.5}, "cam": "cam2"}),
        ],
    )
    assert info["rms"].dtype == object and info["rms"][0] is None and info["rms"][2] == 0.25
    assert info["n"].dtype == np.int64 and info["n"].tolist() == [1, 0, 2]
    assert info["ok"].dtype == np.bool_ and info["_ok"].tolist() == [True, False, True]
    assert info["terms"]["a"].dtype == np.float64 and info["_terms"].tolist() == [True, False, True]
    assert info["terms"]["_a"].tolist() == [True, False, True]
    assert info["cam"].tolist() == ["cam1", None, "cam2"]
    mixed = _batch_infos(2, [(0, {"x": 1}), (1, {"x": 2.5})])
    assert mixed["x"].dtype == object and mixed["x"][1] == 2.5


# ---------------------------------------------------------------------- equivalence with the single env
def replay_side_by_side(
    env_id: str, n: int, config: dict, seed: int, steps: int, mask_at: int, masked: np.ndarray
) -> int:
    """Step a vector env and ``n`` single envs side by side with random actions, a masked reset
    of the envs in ``masked`` at step ``mask_at`` and the next-step autoresets, comparing every
    observation, reward, flag and info bit for bit. Returns how many episodes ended."""
    vec = make_vec(env_id, n, config=config)
    singles = [gym.make(f"coopmcl_env:{env_id}", config=config) for _ in range(n)]
    obs, info = vec.reset(seed=seed)
    for i, env in enumerate(singles):
        want_obs, want_info = env.reset(seed=seed + i)
        assert_same_obs(row(obs, i), want_obs)
        assert_env_info(info, i, want_info)
    rng = np.random.default_rng(seed)
    pending = np.zeros(n, dtype=bool)  # ended: the vector env resets it at its next step
    ends = 0
    for t in range(steps):
        if t == mask_at:
            obs, info = vec.reset(options={"reset_mask": masked})
            for i in np.flatnonzero(masked):
                want_obs, want_info = singles[i].reset()
                assert_same_obs(row(obs, i), want_obs)
                assert_env_info(info, i, want_info)
                pending[i] = False
        actions = rng.integers(0, vec.single_action_space.n, size=n)
        obs, rewards, terminations, truncations, info = vec.step(actions)
        for i, env in enumerate(singles):
            where = f"{env_id}, step {t}, env {i}"
            if pending[i]:
                want_obs, want_info = env.reset()
                want = (0.0, False, False)
            else:
                want_obs, reward, terminated, truncated, want_info = env.step(actions[i])
                want = (reward, terminated, truncated)
            assert_same_obs(row(obs, i), want_obs, where)
            assert_same_value(rewards[i], float(want[0]), f"{where}: reward")
            assert (bool(terminations[i]), bool(truncations[i])) == want[1:], where
            assert_env_info(info, i, want_info, where)
            pending[i] = want[1] or want[2]
            ends += int(pending[i])
    vec.close()
    return ends


@pytest.mark.parametrize(("env_id", "n"), [("CoopMCL-Localize-v0", 1), ("CoopMCL-Localize-v0", 3)])
def test_env_i_is_the_single_env_seeded_s_plus_i(env_id, n):
    # the odd envs reset at step 4, so that their episodes end apart from the even ones'
    odd = np.arange(n) % 2 == 1 if n > 1 else np.ones(1, dtype=bool)
    ends = replay_side_by_side(env_id, n, TEN_STEPS, seed=3, steps=24, mask_at=4, masked=odd)
    assert ends >= n  # every env went through an autoreset


def test_shielded_commands_are_the_single_envs_bit_for_bit():
    config = {**TEN_STEPS, "action": {"shield": True}}
    ends = replay_side_by_side("CoopMCL-Localize-v0", 3, config, seed=5, steps=24, mask_at=4,
                               masked=np.array([False, True, False]))
    assert ends >= 3


@pytest.mark.parametrize("env_id", ["CoopMCL-Localize-Occluded-v0", "CoopMCL-Calibrate-v0"])
def test_same_step_autoreset_is_the_single_env_reset_at_once(env_id):
    n = 3
    vec = make_vec(env_id, n, config=TEN_STEPS, autoreset_mode=AutoresetMode.SAME_STEP)
    singles = [gym.make(f"coopmcl_env:{env_id}", config=TEN_STEPS) for _ in range(n)]
    obs, info = vec.reset(seed=11)
    for i, env in enumerate(singles):
        want_obs, want_info = env.reset(seed=11 + i)
        assert_same_obs(row(obs, i), want_obs)
        assert_env_info(info, i, want_info)
    obs, info = vec.reset(options={"reset_mask": np.array([False, True, False])})
    singles[1].reset()
    rng = np.random.default_rng(0)
    ends = 0
    for t in range(22):
        actions = rng.integers(0, vec.single_action_space.n, size=n)
        obs, rewards, terminations, truncations, info = vec.step(actions)
        for i, env in enumerate(singles):
            where = f"step {t}, env {i}"
            want_obs, reward, terminated, truncated, want_info = env.step(actions[i])
            assert_same_value(rewards[i], float(reward), f"{where}: reward")
            assert (bool(terminations[i]), bool(truncations[i])) == (terminated, truncated), where
            if terminated or truncated:
                ends += 1
                assert info["_final_obs"][i] and info["_final_info"][i]
                assert_same_obs(info["final_obs"][i], want_obs, where)
                assert_env_info(info["final_info"], i, want_info, where)
                want_obs, want_info = env.reset()
            else:
                assert "_final_obs" not in info or not info["_final_obs"][i]
            assert_same_obs(row(obs, i), want_obs, where)
            assert_env_info(info, i, want_info, where)
    assert ends >= n


# ---------------------------------------------------------------------- refused inputs
@pytest.mark.parametrize("num_envs", [0, -1, 2.0, True, "3", None])
def test_num_envs_must_be_a_positive_int(num_envs):
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        CoopMCLVectorEnv(LocalizeEnv, num_envs, config=SHORT)


@pytest.fixture(scope="module")
def twin_envs():
    """Two identical vector envs of 3 per action type: one gets the bad call, the other not."""
    continuous = {**SHORT, "action": {"type": "continuous"}}
    return {
        "discrete": (make_vec("CoopMCL-Localize-v0", 3), make_vec("CoopMCL-Localize-v0", 3)),
        "continuous": (make_vec("CoopMCL-Localize-v0", 3, continuous), make_vec("CoopMCL-Localize-v0", 3, continuous)),
    }


BAD_ACTIONS = [
    ("discrete", np.array([0, 7, 1]), r"actions\[1\] \(env 1\).*outside the action space Discrete\(5\)"),
    ("discrete", np.array([0, 1, -1]), r"actions\[2\] \(env 2\).*outside"),
    ("discrete", np.array([0.5, 1, 2]), r"actions\[0\] \(env 0\).*integer"),
    ("discrete", np.array([0, 1]), r"shape \(3,\).*3 envs.*got shape \(2,\)"),
    ("discrete", np.array([[0], [1], [2]]), r"shape \(3,\).*got shape \(3, 1\)"),
    ("discrete", 1, r"shape \(3,\).*got shape \(\)"),
    ("continuous", np.array([[0.0, 0.0], [np.nan, 0.1], [0.2, 0.0]], dtype=np.float32), r"\(env 1\).*NaN"),
    ("continuous", np.array([[0.0, 0.0], [0.0, 0.1], [1.5, 0.0]], dtype=np.float32), r"\(env 2\).*outside"),
    ("continuous", np.zeros((3, 3), dtype=np.float32), r"shape \(3, 2\).*got shape \(3, 3\)"),
    ("continuous", [[0.0, 0.0], [0.0], [0.0, 0.0]], r"shape \(3, 2\)"),
]


@pytest.mark.parametrize(("kind", "actions", "message"), BAD_ACTIONS)
def test_a_bad_batch_is_refused_before_any_env_moves(twin_envs, kind, actions, message):
    tried, untouched = twin_envs[kind]
    good = np.array([1, 3, 2]) if kind == "discrete" else np.array([[0.5, 0.2], [1.0, -1.0], [0.0, 0.4]], np.float32)
    assert_same_step(tried.reset(seed=21), untouched.reset(seed=21))
    tried.step(good)
    untouched.step(good)
    with pytest.raises(ValueError, match=message):
        tried.step(actions)
    assert_same_step(tried.step(good), untouched.step(good))


# ---------------------------------------------------------------------- stable-baselines3
def test_sb3_adapter_conventions():
    from stable_baselines3.common.monitor import Monitor

    from train.sb3_vec import SB3VecEnv

    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnv(make_vec("CoopMCL-Localize-v0", 1))
    vec = SB3VecEnv.make("coopmcl_env:CoopMCL-Localize-v0", 2, config=SHORT)
    native = make_vec("CoopMCL-Localize-v0", 2, autoreset_mode=AutoresetMode.SAME_STEP)
    assert vec.observation_space == native.single_observation_space
    assert vec.action_space == native.single_action_space
    assert vec.seed(4) == [4, 5]
    obs = vec.reset()
    want_obs, _ = native.reset(seed=4)
    _assert_same_tree(obs, want_obs)
    assert vec.reset_infos[1]["time_s"] == 0.0 and isinstance(vec.reset_infos[1]["is_success"], bool)
    actions = np.array([0, 3])
    for step in range(5):
        obs, rewards, dones, infos = vec.step(actions)
        want = native.step(actions)
        assert rewards.dtype == np.float32 and np.array_equal(rewards, want[1].astype(np.float32))
        assert dones.dtype == np.bool_ and isinstance(infos, list) and len(infos) == 2
        assert dones.all() == (step == 4)  # the 5-step episodes end together
        _assert_same_tree(obs, want[0])
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        _assert_same_tree(info["terminal_observation"], want[4]["final_obs"][i])
        assert info["time_s"] == pytest.approx(0.5)  # the ended episode's last info
        assert vec.reset_infos[i]["time_s"] == 0.0  # the new episode's
    assert obs["summary"][:, 10].tolist() == [0.0, 0.0]  # obs is the new episode's first
    obs, _, dones, infos = vec.step(actions)
    assert not dones.any() and "terminal_observation" not in infos[0]
    assert infos[0]["TimeLimit.truncated"] is False
    # the single envs inside
    assert vec.get_attr("time") == [pytest.approx(0.1), pytest.approx(0.1)]
    vec.set_attr("marker", "x", indices=[1])
    assert vec.get_attr("marker", indices=1) == ["x"]
    assert vec.env_method("is_localized", indices=[0]) == [False]
    assert vec.env_is_wrapped(Monitor) == [False, False]
    vec.set_options({"pose": native.envs[0].world.true_pose.tolist()})
    vec.reset()
    assert np.array_equal(native.envs[0].world.true_pose, vec.venv.envs[1].world.true_pose)
    vec.close()
    assert vec.venv.closed


def test_ppo_learns_through_the_sb3_adapter():
    """PPO over the adapter for about a thousand steps: the rollouts, the terminal observations
    and the episode statistics of SB3's VecMonitor all go through."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from train.sb3_vec import SB3VecEnv

    config = {**SHORT, "time_limit": 2.0, "observation": {"raster_size": 36}}
    vec = VecMonitor(SB3VecEnv.make("coopmcl_env:CoopMCL-Localize-v0", 4, config), info_keywords=("is_success",))
    model = PPO("MultiInputPolicy", vec, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(1024)
    assert model.num_timesteps >= 1024
    assert len(model.ep_info_buffer) >= 4 and all("is_success" in ep for ep in model.ep_info_buffer)
    vec.close()
