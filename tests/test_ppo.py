"""PPO hyper-parameter files, training with checkpoint and resume, the learned policies."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import coopmcl_env  # noqa: F401  (registers the ids)
from agents.base import make_policy
from agents.features import BeliefExtractor, BeliefPolicy
from agents.ppo import SHIPPED, PPOPolicy
from coopmcl_env.registration import ENV_SPECS
from coopmcl_env.wrappers import HoldAction, ShapedReward
from train.learning_curves import load_curve
from train.ppo_config import DEFAULT_HYPERPARAMS, HyperparameterError, load_hyperparams, ppo_arguments
from train.train_ppo import TrainingError, check_compatible, latest_checkpoint, train

TINY = {
    "n_envs": 1,
    "n_timesteps": 256,
    "policy": "agents.features.BeliefPolicy",
    "policy_kwargs": "dict(net_arch=dict(pi=[16], vf=[16]), features_extractor_kwargs=dict(raster_features=16))",
    "env_wrapper": [{"coopmcl_env.wrappers.ShapedReward": {"step_cost": 0.01, "success_bonus": 1.0}}],
    "n_steps": 128,
    "batch_size": 64,
    "n_epochs": 1,
    "learning_rate": "lin_3e-4",
}


def _write(tmp_path: Path, entries: dict) -> Path:
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump(entries))
    return path


# ---------------------------------------------------------------------- hyper-parameter files
@pytest.mark.parametrize("env_id", sorted(ENV_SPECS))
def test_every_env_id_has_an_entry_that_builds_ppo(env_id):
    from stable_baselines3 import PPO

    spec = load_hyperparams(env_id)
    env = spec.wrap(gym.make(f"coopmcl_env:{env_id}", config=spec.config(None)))
    model = PPO(spec.policy, env, device="cpu", **spec.ppo_kwargs)
    if isinstance(env.observation_space, gym.spaces.Dict):  # the belief raster: its CNN
        assert isinstance(model.policy, BeliefPolicy)
        assert isinstance(model.policy.features_extractor, BeliefExtractor)
    else:  # the hypotheses vector: an MLP
        assert spec.policy == "MlpPolicy"
    assert model.n_steps * spec.n_envs % model.batch_size == 0, "batches must tile the rollout"
    assert 0 < model.lr_schedule(1.0) <= 1e-3
    assert spec.n_timesteps >= 100_000
    env.close()


HYPERPARAM_FILES = sorted(DEFAULT_HYPERPARAMS.parent.glob("*.yml"))
#: The interface each policy class trains in: the hypotheses vector (an MLP), with an egocentric
#: raster beside it (MultiInputPolicy), or the default belief raster (BeliefPolicy's CNN).
INTERFACE = {
    "MlpPolicy": {"action": {"type": "goal"}, "observation": {"type": "hypotheses"}},
    "MultiInputPolicy": {"action": {"type": "goal"}, "observation": {"type": "hypotheses", "egocentric_size": 36}},
}


@pytest.mark.parametrize(
    ("path", "env_id"),
    [(path, env_id) for path in HYPERPARAM_FILES for env_id in yaml.safe_load(path.read_text())],
    ids=lambda v: v.stem if isinstance(v, Path) else v,
)
def test_every_recipe_of_every_file_builds_ppo_in_its_interface(path, env_id):
    from stable_baselines3 import PPO

    spec = load_hyperparams(env_id, path)
    # a recipe that names its interface (env_kwargs) trains in it; the others in their policy's
    env = spec.wrap(gym.make(f"coopmcl_env:{env_id}", config=spec.env_config or INTERFACE.get(spec.policy)))
    model = PPO(spec.policy, env, device="cpu", **spec.ppo_kwargs)
    assert model.n_steps * spec.n_envs % model.batch_size == 0, "batches must tile the rollout"
    env.close()


def test_the_file_is_rl_zoo3_format():
    document = yaml.safe_load(DEFAULT_HYPERPARAMS.read_text())
    for env_id, entry in document.items():
        assert env_id in ENV_SPECS
        # rl-zoo3 evaluates policy_kwargs as a string, and takes an SB3 policy alias or imports a
        # dotted policy path.
        assert isinstance(entry["policy_kwargs"], str)
        assert entry["policy"] in {"MlpPolicy", "MultiInputPolicy"} or "." in entry["policy"]
        assert set(entry) - {"n_envs", "n_timesteps", "policy", "policy_kwargs", "env_wrapper", "env_kwargs"} \
            <= ppo_arguments()
        # rl-zoo3 passes env_kwargs to gym.make: a coopmcl env takes its config there
        assert set(entry.get("env_kwargs", {})) <= {"config"}


def test_a_recipes_env_config_is_the_runs_with_the_command_lines_over_it(tmp_path):
    recipe = {**TINY, "policy": "MlpPolicy", "policy_kwargs": "dict(net_arch=[16])",
              "env_kwargs": {"config": {"observation": {"type": "hypotheses", "hypotheses": 2}, "time_limit": 3.0}}}
    spec = load_hyperparams("CoopMCL-Localize-v0", _write(tmp_path, {"CoopMCL-Localize-v0": recipe}))
    assert spec.env_config == recipe["env_kwargs"]["config"]
    assert spec.config(None) == spec.env_config
    merged = spec.config({"observation": {"hypotheses": 3}, "action": {"type": "continuous"}})
    assert merged == {"observation": {"type": "hypotheses", "hypotheses": 3}, "time_limit": 3.0,
                      "action": {"type": "continuous"}}
    record = train(hyperparams=tmp_path / "ppo.yml", vec="dummy", out=tmp_path / "run", eval_freq=0, progress=False,
                   timesteps=128, config={"time_limit": 2.0})
    assert record["config"] == {"observation": {"type": "hypotheses", "hypotheses": 2}, "time_limit": 2.0}
    from stable_baselines3 import PPO

    model = PPO.load(tmp_path / "run" / "model.zip", device="cpu")
    assert model.coopmcl_interface["observation"] == {"type": "hypotheses", "hypotheses": 2}
    # a bad key of the recipe's config is named with the file
    recipe["env_kwargs"]["config"]["partcles"] = 10
    path = _write(tmp_path, {"CoopMCL-Localize-v0": recipe})
    with pytest.raises(TrainingError, match=rf"{path} \[CoopMCL-Localize-v0\] env_kwargs.config.*'particles'"):
        train(hyperparams=path, vec="dummy", out=tmp_path / "run2", eval_freq=0, progress=False, timesteps=128)


def test_schedule_and_wrapper_are_interpreted(tmp_path):
    spec = load_hyperparams("CoopMCL-Localize-v0", _write(tmp_path, {"CoopMCL-Localize-v0": TINY}))
    assert spec.ppo_kwargs["learning_rate"](1.0) == pytest.approx(3e-4)
    assert spec.ppo_kwargs["learning_rate"](0.5) == pytest.approx(1.5e-4)
    assert spec.env_wrappers == [(ShapedReward, {"step_cost": 0.01, "success_bonus": 1.0})]
    assert spec.ppo_kwargs["policy_kwargs"]["net_arch"] == {"pi": [16], "vf": [16]}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"learning_rat": 1e-4}, "unknown key 'learning_rat'; did you mean 'learning_rate'"),
        ({"normalize": True}, "rl-zoo3 key 'normalize' is not supported"),
        ({"learning_rate": "exp_0.1"}, "learning_rate 'exp_0.1' must be a number or 'lin_<number>'"),
        ({"policy": "agents.nowhere.Policy"}, "cannot import 'agents.nowhere.Policy'"),
        ({"policy_kwargs": "dict(net_arch=[64]"}, "does not evaluate"),
        ({"env_wrapper": [{"coopmcl_env.wrappers.ShapedReward": {"cost": 1}}]}, "has no argument 'cost'"),
        ({"n_envs": 0}, "n_envs must be an integer >= 1"),
        ({"n_steps": "lots"}, "n_steps must be an integer, got 'lots' (str)"),
        ({"n_steps": 64.0}, "n_steps must be an integer, got 64.0"),
        ({"gamma": "high"}, "gamma must be a number, got 'high'"),
        ({"normalize_advantage": "yes"}, "normalize_advantage must be true or false, got 'yes'"),
        ({"target_kl": [0.1]}, "target_kl must be a number or null, got [0.1]"),
        ({"learning_rate": None}, "learning_rate must be a number or 'lin_<number>', got None"),
        ({"rollout_buffer_kwargs": "big"}, "rollout_buffer_kwargs must be a mapping or null"),
        ({"rollout_buffer_class": "RolloutBuffer"}, "rollout_buffer_class must be a class or null"),
        ({"env_kwargs": {"config": {}, "render_mode": "human"}}, "env_kwargs may set only 'config'"),
        ({"env_kwargs": ["config"]}, "env_kwargs must be a mapping"),
        ({"env_kwargs": {"config": [1]}}, "env_kwargs.config must be a mapping"),
    ],
)
def test_bad_hyperparameters_are_refused_by_name(tmp_path, change, message):
    path = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, **change}})
    with pytest.raises(HyperparameterError) as err:
        load_hyperparams("CoopMCL-Localize-v0", path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_a_value_ppo_refuses_is_named_with_the_file(tmp_path):
    path = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, "n_steps": 0}})
    with pytest.raises(TrainingError, match=rf"{path} \[CoopMCL-Localize-v0\]: PPO refuses these hyper-parameters"):
        train(hyperparams=path, vec="dummy", out=tmp_path / "run", eval_freq=0, progress=False, timesteps=64)


def test_missing_file_and_missing_entry(tmp_path):
    with pytest.raises(HyperparameterError, match="hyper-parameter file not found"):
        load_hyperparams("CoopMCL-Localize-v0", tmp_path / "none.yml")
    path = _write(tmp_path, {"CoopMCL-Calibrate-v0": TINY})
    with pytest.raises(HyperparameterError, match="no entry for env id 'CoopMCL-Localize-v0'"):
        load_hyperparams("CoopMCL-Localize-v0", path)


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os').getcwd()",
        "th.os.system('echo hacked')",
        "dict(net_arch=[64], activation_fn=th.nn.modules.activation.ReLU.__init__)",
        "dict(**{'net_arch': [64]})",
        "dict(net_arch=[64], activation_fn=nn.Module)",
        "[x for x in range(3)]",
    ],
)
def test_policy_kwargs_are_parsed_never_run(tmp_path, text, capfd):
    path = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, "policy_kwargs": text}})
    with pytest.raises(HyperparameterError, match="does not evaluate"):
        load_hyperparams("CoopMCL-Localize-v0", path)
    assert "hacked" not in capfd.readouterr().out


def test_policy_kwargs_literals_dicts_and_activations(tmp_path):
    from torch import nn

    text = "dict(net_arch=dict(pi=[32, 32], vf=[-1, 2.5]), activation_fn=nn.Tanh, ortho_init=False, x={'a': (1, None)})"
    path = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, "policy_kwargs": text}})
    kwargs = load_hyperparams("CoopMCL-Localize-v0", path).ppo_kwargs["policy_kwargs"]
    assert kwargs == {
        "net_arch": {"pi": [32, 32], "vf": [-1, 2.5]},
        "activation_fn": nn.Tanh,
        "ortho_init": False,
        "x": {"a": (1, None)},
    }


# ---------------------------------------------------------------------- the shaping wrapper
def test_shaped_reward_adds_its_terms():
    env = ShapedReward(gym.make("coopmcl_env:CoopMCL-Localize-v0"), step_cost=0.05, success_bonus=3.0,
                       sample_error=2.0)
    _, info = env.reset(seed=1)
    errors = [info["sample_error_m"]]
    progress = 0.0
    for _ in range(20):
        _, reward, terminated, truncated, info = env.step(0)
        terms = info["reward_terms"]
        errors.append(info["sample_error_m"])
        assert terms["shaping_step_cost"] == -0.05
        assert terms["shaping_sample_error"] == pytest.approx(2.0 * (errors[-2] - errors[-1]))
        assert reward == pytest.approx(sum(terms.values()))
        assert terms["shaping_success"] == (3.0 if terminated and info["is_success"] else 0.0)
        progress += terms["shaping_sample_error"]
        if terminated or truncated:
            break
    # A potential: the terms telescope to the weight times the total drop of the sample error.
    assert progress == pytest.approx(2.0 * (errors[0] - errors[-1]))
    with pytest.raises(ValueError, match="step_cost must be a finite number >= 0"):
        ShapedReward(env, step_cost=-1.0)


def test_shaped_reward_time_cost_is_per_simulated_second():
    # Goal actions last unequally long: the time cost follows the clock, not the step count.
    env = ShapedReward(gym.make("coopmcl_env:CoopMCL-Localize-Goal-v0"), time_cost=0.5)
    _, info = env.reset(seed=1001)
    clock = [info["time_s"]]
    for action in (8, 0, 4, 2, 8, 6):
        _, reward, terminated, truncated, info = env.step(action)
        clock.append(info["time_s"])
        assert info["reward_terms"]["shaping_time_cost"] == pytest.approx(-0.5 * (clock[-1] - clock[-2]))
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        if terminated or truncated:
            break
    durations = np.diff(clock)
    assert durations.min() > 0 and len(set(np.round(durations, 6))) > 1
    with pytest.raises(ValueError, match="time_cost must be a finite number >= 0"):
        ShapedReward(env, time_cost=float("nan"))


def test_hold_action_is_k_steps_of_the_same_action():
    held = HoldAction(gym.make("coopmcl_env:CoopMCL-Localize-v0"), steps=3)
    plain = gym.make("coopmcl_env:CoopMCL-Localize-v0")
    held.reset(seed=4)
    plain.reset(seed=4)
    for action in (0, 1, 3):
        obs, reward, *_, info = held.step(action)
        total = 0.0
        for _ in range(3):
            plain_obs, r, *_ = plain.step(action)
            total += r
        assert reward == pytest.approx(total)
        assert info["time_s"] == pytest.approx(plain.unwrapped.time)
        for key in obs:
            np.testing.assert_array_equal(obs[key], plain_obs[key])
    with pytest.raises(ValueError, match="steps must be an integer >= 1"):
        HoldAction(plain, steps=0)


# ---------------------------------------------------------------------- training
def test_short_training_checkpoints_and_resumes(tmp_path):
    hyper = _write(tmp_path, {"CoopMCL-Localize-v0": TINY, "CoopMCL-Calibrate-v0": TINY})
    out = tmp_path / "run"
    common = dict(hyperparams=hyper, vec="dummy", out=out, save_freq=256, eval_freq=256, eval_episodes=1,
                  progress=False, config={"time_limit": 5.0})
    first = train(timesteps=512, **common)
    assert first["timesteps"] == 512 and not first["interrupted"]
    assert latest_checkpoint(out).name == "ppo_512_steps.zip"
    assert (out / "model.zip").is_file() and (out / "eval" / "evaluations.npz").is_file()
    evaluations = np.load(out / "eval" / "evaluations.npz")
    # Each held-out episode's end time (the time to localize, or the limit): the restricted mean.
    times = np.load(out / "eval" / "episode_times.npz")
    assert times["timesteps"].tolist() == evaluations["timesteps"].tolist()
    assert times["times"].shape == evaluations["ep_lengths"].shape
    assert np.all((times["times"] > 0) & (times["times"] <= 5.0 + 1e-9))
    assert np.all(times["times"][~times["successes"].astype(bool)] >= 5.0 - 1e-9)
    curve = load_curve(out)
    assert curve.decisions == evaluations["timesteps"].tolist() and curve.restricted_mean_s is not None
    assert "successes" in evaluations.files, "EvalCallback must log the success rate from info['is_success']"
    assert any((out / "tb").rglob("events.out.tfevents.*"))

    # A new run in the same folder without --resume is refused; with it, training continues.
    with pytest.raises(TrainingError, match="already holds checkpoints"):
        train(timesteps=768, **common)
    second = train(timesteps=768, resume=True, **common)
    assert second["timesteps"] == 768
    record = json.loads((out / "run.json").read_text())
    assert [s["to_steps"] for s in record["segments"]] == [512, 768]

    # A checkpoint of Localize cannot resume a Calibrate run.
    with pytest.raises(TrainingError, match="trained on CoopMCL-Localize-v0"):
        train(env_id="CoopMCL-Calibrate-v0", timesteps=1024, resume=True, **common)


def test_a_model_of_another_observation_space_is_refused(tmp_path):
    from stable_baselines3 import PPO

    # A plain SB3 model (no coopmcl metadata) of Localize offered to Calibrate: the spaces differ.
    path = tmp_path / "foreign.zip"
    PPO(BeliefPolicy, gym.make("coopmcl_env:CoopMCL-Localize-v0"), n_steps=64, batch_size=64, device="cpu").save(path)
    calibrate = gym.make("coopmcl_env:CoopMCL-Calibrate-v0")
    with pytest.raises(TrainingError, match=r"its observation_space .* does not match"):
        check_compatible(path, calibrate, "CoopMCL-Calibrate-v0", None)
    with pytest.raises(ValueError, match="observation space"):
        PPOPolicy(calibrate, path=path)


def test_a_killed_env_worker_saves_a_checkpoint_and_stops_with_a_message(tmp_path, monkeypatch):
    """SubprocVecEnv with a worker killed mid-rollout: no hang in close(), a checkpoint of the
    model as it is, and a TrainingError naming the worker; --resume continues from there."""
    import os
    import signal
    import time

    from stable_baselines3.common import callbacks as sb3_callbacks

    class KillWorkerOne(sb3_callbacks.CheckpointCallback):
        def _on_step(self) -> bool:
            if self.n_calls == 20:
                env = self.training_env
                while not hasattr(env, "processes"):
                    env = env.venv
                os.kill(env.processes[1].pid, signal.SIGKILL)
            return super()._on_step()

    monkeypatch.setattr(sb3_callbacks, "CheckpointCallback", KillWorkerOne)
    hyper = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, "n_envs": 2, "n_steps": 32, "batch_size": 64}})
    out = tmp_path / "run"
    started = time.monotonic()
    message = (r"env worker 1 of 2 \(pid \d+\) was killed by signal 9 \(SIGKILL\) at [\d,]+ steps; "
               r"saved .*ppo_\d+_steps\.zip: continue the run with --resume")
    with pytest.raises(TrainingError, match=message):
        train(hyperparams=hyper, vec="subproc", out=out, timesteps=100_000, save_freq=10_000, eval_freq=0,
              progress=False, config={"time_limit": 4.0})
    assert time.monotonic() - started < 60, "the dead worker must not leave the run waiting"
    record = json.loads((out / "run.json").read_text())
    assert record["interrupted"] and "env worker 1 of 2" in record["segments"][-1]["worker_died"]
    assert latest_checkpoint(out).name == f"ppo_{record['timesteps']}_steps.zip"
    monkeypatch.undo()
    resumed = train(hyperparams=hyper, vec="dummy", out=out, timesteps=record["timesteps"] + 64, resume=True,
                    eval_freq=0, progress=False, config={"time_limit": 4.0})
    assert resumed["timesteps"] == record["timesteps"] + 64 and not resumed["interrupted"]


def test_seeded_training_is_reproducible(tmp_path):
    hyper = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, "n_steps": 64}})
    params = []
    for name in ("a", "b"):
        train(timesteps=128, hyperparams=hyper, vec="dummy", out=tmp_path / name, eval_freq=0, progress=False,
              config={"time_limit": 3.0}, seed=3)
        with zipfile.ZipFile(tmp_path / name / "model.zip") as zf:
            params.append(zf.read("policy.pth"))
    assert params[0] == params[1]


def test_native_vector_env_training_is_the_single_envs_training(tmp_path):
    """--vec native (the robots batched in one process, the recipe's wrappers as vector forms)
    trains the very model --vec dummy trains: same observations, rewards and episode ends."""
    wrappers = [{"coopmcl_env.wrappers.ShapedReward": {"step_cost": 0.02, "success_bonus": 5.0, "sample_error": 1.0}},
                {"coopmcl_env.wrappers.HoldAction": {"steps": 3}}]
    hyper = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, "n_envs": 2, "n_steps": 64, "env_wrapper": wrappers}})
    params = []
    # the single envs; the robots batched in this process; and split over two worker processes
    for vec, workers, name in (("dummy", 0, "DummyVecEnv"), ("native", 0, "SB3VecEnv"), ("native", 2, "ShardedVecEnv")):
        out = tmp_path / f"{vec}{workers}"
        record = train(timesteps=128, hyperparams=hyper, vec=vec, workers=workers, out=out, save_freq=128,
                       eval_freq=0, progress=False, config={"time_limit": 3.0}, seed=3)
        assert record["vec"] == name
        with zipfile.ZipFile(out / "model.zip") as zf:
            params.append(zf.read("policy.pth"))
    assert params[0] == params[1] == params[2]
    # resumed from its checkpoint, and evaluated on the held-out episodes
    resumed = train(timesteps=256, hyperparams=hyper, vec="native", workers=0, out=tmp_path / "native0", resume=True,
                    save_freq=128, eval_freq=128, eval_episodes=1, progress=False, config={"time_limit": 3.0}, seed=3)
    assert resumed["timesteps"] == 256 and (tmp_path / "native0" / "eval" / "evaluations.npz").is_file()
    with pytest.raises(TrainingError, match="unknown vector env 'ray'"):
        train(vec="ray", out=tmp_path / "ray", progress=False)


def test_bad_training_requests(tmp_path):
    with pytest.raises(TrainingError, match="unknown env id 'CoopMCL-Nope-v0'"):
        train(env_id="CoopMCL-Nope-v0", out=tmp_path)
    with pytest.raises(TrainingError, match="no checkpoint"):
        train(resume=True, out=tmp_path / "empty", progress=False)
    with pytest.raises(TrainingError, match="unknown config key 'partciles'"):
        train(config={"partciles": 10}, out=tmp_path, progress=False)
    with pytest.raises(TrainingError, match=r"--workers 2: .* --vec dummy"):
        train(vec="dummy", workers=2, out=tmp_path / "w", progress=False)
    with pytest.raises(TrainingError, match=r"--workers 40: more worker processes than robots \(--n-envs 32\)"):
        train(vec="native", workers=40, out=tmp_path / "w", progress=False)


# ---------------------------------------------------------------------- learned policies
def test_missing_or_foreign_model_files_are_named(tmp_path):
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0")
    with pytest.raises(FileNotFoundError, match=r"nowhere.zip"):
        PPOPolicy(env, path=tmp_path / "nowhere.zip")
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"junk.zip is not a readable zip"):
        PPOPolicy(env, path=junk)


def test_the_manifest_matches_the_shipped_policies():
    """Whoever replaces a shipped zip must regenerate agents/policies/SHA256SUMS."""
    from agents.ppo import MANIFEST_NAME, POLICY_DIR, file_sha256, read_manifest

    recorded = read_manifest()
    shipped = {path.name: file_sha256(path) for path in POLICY_DIR.glob("*.zip")}
    assert recorded == shipped, f"regenerate {POLICY_DIR / MANIFEST_NAME}: python -m agents.ppo --write-manifest"


@pytest.fixture
def policy_dir(tmp_path, monkeypatch):
    """A copy of the shipped Localize policy and the manifest, standing in for agents/policies."""
    import shutil

    import agents.ppo as ppo

    folder = tmp_path / "policies"
    folder.mkdir()
    shutil.copy(SHIPPED["CoopMCL-Localize"], folder / "ppo_localize.zip")
    monkeypatch.setattr(ppo, "POLICY_DIR", folder)
    ppo.write_manifest(folder)
    return folder


def _flip_a_byte(path: Path, where: float = 0.5) -> None:
    data = bytearray(path.read_bytes())
    data[int(len(data) * where)] ^= 0xFF
    path.write_bytes(bytes(data))


def test_a_damaged_shipped_policy_is_refused_by_its_checksum(policy_dir):
    from agents.ppo import load_model, write_manifest

    path = policy_dir / "ppo_localize.zip"
    assert load_model(path) is not None
    _flip_a_byte(path)
    with pytest.raises(ValueError, match=r"ppo_localize\.zip: its SHA-256 checksum differs .*SHA256SUMS"):
        load_model(path)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match="checksum differs"):
        load_model(path)
    (policy_dir / "SHA256SUMS").write_text("")
    with pytest.raises(ValueError, match=r"ppo_localize\.zip is not listed in .*SHA256SUMS.*--write-manifest"):
        load_model(path)
    write_manifest(policy_dir)  # replaced on purpose and re-listed: now the zip itself is checked
    with pytest.raises(ValueError, match="not a readable zip"):
        load_model(path)


@pytest.mark.parametrize("damage", ["truncated", "flipped"])
def test_a_damaged_model_outside_the_folder_is_a_clear_error(tmp_path, damage):
    from agents.ppo import load_model
    from train.cli import main

    path = tmp_path / "mine.zip"
    data = SHIPPED["CoopMCL-Localize"].read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncated" else data)
    if damage == "flipped":
        _flip_a_byte(path, 0.3)  # inside policy.pth's compressed bytes
    with pytest.raises(ValueError, match=r"mine\.zip (is not a readable zip|is damaged)"):
        load_model(path)
    with pytest.raises(SystemExit, match=r"--policy ppo: PPO policy file .*mine\.zip"):
        main(["evaluate", "--policy", "ppo", "--ppo-model", str(path), "--episodes", "1"])


def test_a_damaged_checkpoint_is_refused_on_resume(tmp_path):
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0")
    path = tmp_path / "ppo_64_steps.zip"
    path.write_bytes(SHIPPED["CoopMCL-Localize"].read_bytes()[:5000])
    with pytest.raises(TrainingError, match=r"ppo_64_steps\.zip is not a readable zip"):
        check_compatible(path, env, "CoopMCL-Localize-v0", None)


@pytest.mark.parametrize("env_id", ["CoopMCL-Localize-v0", "CoopMCL-Localize-Depth-v0", "CoopMCL-Calibrate-v0"])
def test_shipped_policy_loads_and_drives_an_episode(env_id):
    from agents.base import policy_interface
    from coopmcl_env.envs.config import overlay_config

    prefix = env_id.rsplit("-", 1)[0]
    assert SHIPPED[prefix].is_file(), f"the shipped policy {SHIPPED[prefix]} is missing"
    assert SHIPPED[prefix].stat().st_size < 5 * 2**20, "shipped policies stay small"
    # All see the hypotheses vector (the Localize ones on any Localize floor): the Localize
    # policies command (v, ω) from it; the Calibrate one acts through goals, with an egocentric
    # raster of its pairs and its pose on the office's map beside it.
    interface = policy_interface("ppo", env_id)
    observation = {"type": "hypotheses"}
    if "Calibrate" in env_id:
        observation.update(egocentric_size=36, map_pose=True)
    action = "goal" if "Calibrate" in env_id else "discrete"
    assert interface == {"action": {"type": action}, "observation": observation}
    env = gym.make(f"coopmcl_env:{env_id}", config=overlay_config({"time_limit": 10.0}, interface))
    policy = make_policy("ppo", env)
    obs, _ = env.reset(seed=0)
    policy.reset(0)
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        done = terminated or truncated
        steps += 1
    assert steps >= 1 and info["time_s"] <= 10.0 + 1e-6


def _drive_episode(env: gym.Env, policy, seed: int) -> dict:
    """One episode of ``policy`` from ``seed``: the last step's info."""
    obs, info = env.reset(seed=seed)
    policy.reset(seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        done = terminated or truncated
    return info


@pytest.mark.slow
def test_the_shipped_calibrate_policy_calibrates_a_held_out_start():
    """Seed 3 of the test seeds: the learned drive collects its 200 pairs and calibrates the
    camera to within the task's 5 cm, in about the zig-zag's time."""
    from agents.base import policy_interface

    env = gym.make("coopmcl_env:CoopMCL-Calibrate-v0", config=policy_interface("ppo", "CoopMCL-Calibrate-v0"))
    info = _drive_episode(env, make_policy("ppo", env), seed=3)
    assert info["is_success"] and info["pairs"] == 200 and info["floor_rms_m"] <= 0.05
    assert info["time_s"] < 300.0


def test_the_curriculum_policy_is_shipped_and_drives_a_real_map():
    from agents.ppo import CURRICULUM_MODEL

    assert CURRICULUM_MODEL.is_file() and CURRICULUM_MODEL.stat().st_size < 5 * 2**20
    env = gym.make(
        "coopmcl_env:CoopMCL-Localize-LaserOnly-v0", config={"map": "willow-garage-office", "time_limit": 5.0}
    )
    policy = make_policy("ppo-curriculum", env)
    assert policy.path == CURRICULUM_MODEL and not policy.deterministic
    info = _drive_episode(env, policy, seed=0)
    assert info["time_s"] <= 5.0 + 1e-6


@pytest.mark.slow
def test_rl_zoo3_trains_from_the_same_file(tmp_path):
    """The hyper-parameter file is rl-zoo3's format: its own trainer reads it and trains."""
    import os
    import subprocess
    import sys

    pytest.importorskip("rl_zoo3", reason="rl_zoo3 is not installed (pip install -e '.[dev]' installs it)")
    command = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "CoopMCL-Localize-v0",
        "--gym-packages", "coopmcl_env", "--conf-file", str(DEFAULT_HYPERPARAMS), "-n", "64",
        "--hyperparams", "n_envs:1", "n_steps:64", "batch_size:64", "n_epochs:1",
        # rl-zoo3's --env-kwargs replaces the recipe's env_kwargs: the recipe's interface, shortened
        "--env-kwargs", "config:dict(time_limit=3.0,observation=dict(type='hypotheses'))",
        "--eval-freq", "-1", "-f", str(tmp_path), "--seed", "1",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, cwd=Path(__file__).parents[1])
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert list(tmp_path.glob("ppo/CoopMCL-Localize-v0_1/CoopMCL-Localize-v0.zip"))


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_and_resume_finishes(tmp_path):
    """Interrupting loses nothing: the stop itself checkpoints, --resume continues from there."""
    import os
    import signal
    import subprocess
    import sys
    import time

    # Two envs in worker processes: a stop must not leave the parent waiting on their pipes.
    hyper = _write(tmp_path, {"CoopMCL-Localize-v0": {**TINY, "n_envs": 2, "n_steps": 32, "batch_size": 64}})
    out = tmp_path / "run"
    command = [sys.executable, "-m", "train.cli", "train", "--hyperparams", str(hyper), "--out", str(out),
               "--timesteps", "100000", "--save-freq", "64", "--eval-freq", "0", "--vec", "subproc", "--no-progress",
               "--config", json.dumps({"time_limit": 4.0})]
    root = Path(__file__).parents[1]
    process = subprocess.Popen(command, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.monotonic() + 300
    while latest_checkpoint(out) is None or latest_checkpoint(out).name == "ppo_64_steps.zip":
        assert process.poll() is None and time.monotonic() < deadline, process.communicate()
        time.sleep(0.5)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr[-2000:]
    record = json.loads((out / "run.json").read_text())
    assert record["interrupted"] and "interrupted: saved" in stderr
    stopped_at = record["timesteps"]
    assert latest_checkpoint(out).name == f"ppo_{stopped_at}_steps.zip"
    finished = train(hyperparams=hyper, out=out, timesteps=stopped_at + 64, resume=True, vec="dummy", eval_freq=0,
                     progress=False, config={"time_limit": 4.0})
    assert finished["timesteps"] == stopped_at + 64 and not finished["interrupted"]


def test_a_goal_model_brings_its_interface_to_any_floor(tmp_path):
    """A model trained on the Goal variant acts on a floor of another id through the action and
    observation it was trained in; the floor's map and sensors stay the floor's."""
    from stable_baselines3 import PPO

    from agents.base import policy_interface
    from train.evaluate import run_episode

    path = tmp_path / "goal.zip"
    model = PPO("MlpPolicy", gym.make("coopmcl_env:CoopMCL-Localize-Goal-v0"), n_steps=64, batch_size=64,
                device="cpu")
    model.coopmcl_env_id = "CoopMCL-Localize-Goal-v0"
    model.save(tmp_path / "unrecorded.zip")  # no interface recorded: the default one
    assert policy_interface("ppo", "CoopMCL-Localize-v0", path=tmp_path / "unrecorded.zip") == {}
    goal_interface = {"action": {"type": "goal"}, "observation": {"type": "hypotheses"}}
    model.coopmcl_interface = goal_interface
    model.save(path)
    assert policy_interface("ppo", "CoopMCL-Localize-Depth-v0", path=path) == goal_interface
    assert policy_interface("path-follower-goals", "CoopMCL-Localize-v0") == {"action": {"type": "goal"}}
    assert policy_interface("lookahead", "CoopMCL-Localize-v0") == {}
    # What coopmcl train records in a model: the variant's sections with --config's over them.
    from train.train_ppo import training_interface

    assert training_interface("CoopMCL-Localize-Goal-v0", {"reward": {"collision": 0.1}}) == goal_interface
    assert training_interface("CoopMCL-Localize-Depth-v0", goal_interface) == goal_interface
    # the action type always named: a command-level model keeps its actions on the Goal variant
    assert training_interface("CoopMCL-Localize-v0", None) == {"action": {"type": "discrete"}}
    hypotheses = {"observation": {"type": "hypotheses"}}
    assert training_interface("CoopMCL-Localize-v0", hypotheses) == {"action": {"type": "discrete"}, **hypotheses}
    record = run_episode("ppo", "CoopMCL-Localize-Depth-v0", 0, {"time_limit": 3.0}, {"path": path})
    assert record["env"] == "CoopMCL-Localize-Depth-v0" and record["steps"] >= 1
