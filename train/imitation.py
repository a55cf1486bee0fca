"""Warm-starting PPO from a scripted expert: demonstrations, then behaviour cloning of actor and critic.

PPO from scratch spends its first hundreds of thousands of steps learning not to drive into
walls, and in the budget of this machine never finds the long detours (out of a twin room, into
a camera's view) that resolve a symmetric belief. A scripted planner already drives them. So
``coopmcl train --expert lookahead`` first records the expert's episodes on training seeds
(:func:`collect_demonstrations`, through the same wrappers the learner trains in), then fits the
PPO policy to them (:func:`clone`): the actor by maximum likelihood of the expert's actions, the
critic by regression on the demonstrations' discounted returns, so that PPO starts with a
policy worth keeping and a value function that does not wreck it in the first updates. PPO then
optimises the shaped reward from there (Hester et al.'s and VPT's recipe, in its simplest form).
Between the two, rounds of DAgger (Ross et al.) may label the states the clone itself drives
into (:func:`collect_demonstrations` with a ``learner_path``), so that it learns to come back from
its own mistakes, which the expert's episodes never show it.

The expert acts through the robot's own state (``robot_state``), like in ``coopmcl evaluate``;
the learner never sees that state — it learns to act from the observation alone. The expert may
even be a privileged bound (``train.oracle``, e.g. ``oracle-coverage-goals``, which knows where a
camera sees the marker): a teacher that knows the truth labels, a student that sees only what the
robot sees learns (Chen et al.'s "learning by cheating").
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from train.ppo_config import TrainingSpec


def _episode(args: tuple[str, str, dict[str, Any] | None, list, int, float, str | None, float]) -> dict[str, Any]:
    """One episode through the training wrappers, labelled by the expert: observations, the
    expert's actions, discounted returns.

    With a ``learner`` (a saved PPO zip) the learner drives with probability ``1 - beta`` at each
    step, and the expert only labels what it would have done (DAgger): the states are the ones
    the learner's own mistakes lead to. The expert still sees every step, so that its own state
    (a route's progress) follows the robot."""
    import gymnasium as gym

    import train.oracle  # noqa: F401  (registers the privileged bounds, which may be experts)
    from agents.base import make_policy

    expert, env_id, config, wrappers, seed, gamma, learner_path, beta = args
    base = gym.make(f"coopmcl_env:{env_id}", config=config)
    env = base
    for cls, kwargs in wrappers:
        env = cls(env, **kwargs)
    policy = make_policy(expert, base)
    learner = None if learner_path is None else _learner(learner_path)
    mixing = np.random.default_rng([seed, 1])  # which of the two drives: its own stream
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    observations: dict[str, list] = {k: [] for k in _parts(obs)}
    actions, rewards = [], []
    done = False
    info: dict[str, Any] = {}
    while not done:
        state = base.unwrapped.robot_state() if policy.uses_robot_state else None
        action = policy.act(obs, state)
        for key, value in _parts(obs).items():
            observations[key].append(value)
        actions.append(action)
        if learner is not None and mixing.random() >= beta:
            action, _ = learner.predict(obs, deterministic=True)
            action = action.item() if np.ndim(action) == 0 else action
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        done = terminated or truncated
    env.close()
    returns = np.zeros(len(rewards))
    running = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        running = rewards[i] + gamma * running
        returns[i] = running
    return {
        "observations": {k: np.stack(v) for k, v in observations.items()},
        "actions": np.asarray(actions),
        "returns": returns.astype(np.float32),
        "success": bool(info.get("is_success", False)),
        "time_s": float(info.get("time_s", 0.0)),
    }


#: Per process, the learner of the saved zip being used (loaded once per file version).
_LEARNERS: dict[tuple[str, float], Any] = {}


def _learner(path: str) -> Any:
    """The PPO model saved at ``path`` (loaded once per process and file version)."""
    from stable_baselines3 import PPO

    key = (path, os.stat(path).st_mtime)
    if key not in _LEARNERS:
        _LEARNERS.clear()
        _LEARNERS[key] = PPO.load(path, device="cpu")
    return _LEARNERS[key]


#: The one key an array observation (not a ``Dict`` space's) is kept under.
ARRAY_KEY = ""


def _parts(observation: Any) -> dict[str, Any]:
    """A ``Dict`` observation as it is; an array observation under :data:`ARRAY_KEY`."""
    return dict(observation) if isinstance(observation, dict) else {ARRAY_KEY: observation}


def collect_demonstrations(
    expert: str,
    spec: TrainingSpec,
    config: dict[str, Any] | None,
    episodes: int,
    seed_base: int,
    gamma: float,
    jobs: int = 1,
    learner_path: str | None = None,
    beta: float = 1.0,
) -> dict[str, Any]:
    """``episodes`` seeded episodes (seeds ``seed_base`` …) labelled by ``expert``, concatenated;
    driven by the expert alone, or mixed with a learner (see :func:`_episode`)."""
    tasks = [(expert, spec.env_id, config, spec.env_wrappers, seed_base + i, gamma, learner_path, beta)
             for i in range(episodes)]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(_episode, tasks))
    else:
        results = [_episode(t) for t in tasks]
    keys = results[0]["observations"].keys()
    return {
        "observations": {k: np.concatenate([r["observations"][k] for r in results]) for k in keys},
        "actions": np.concatenate([r["actions"] for r in results]),
        "returns": np.concatenate([r["returns"] for r in results]),
        "success_rate": float(np.mean([r["success"] for r in results])),
        "median_time_s": float(np.median([r["time_s"] if r["success"] else np.inf for r in results])),
        "episodes": episodes,
    }


def aggregate(first: dict[str, Any], second: dict[str, Any]) -> dict[str, Any]:
    """Two demonstration sets as one (DAgger's growing data set)."""
    return {
        "observations": {k: np.concatenate([first["observations"][k], second["observations"][k]])
                         for k in first["observations"]},
        "actions": np.concatenate([first["actions"], second["actions"]]),
        "returns": np.concatenate([first["returns"], second["returns"]]),
    }


def clone(model: Any, demos: dict[str, Any], epochs: int = 8, batch_size: int = 256, lr: float = 1e-3,
          seed: int = 0) -> dict[str, float]:
    """Fit ``model.policy`` to the demonstrations (actor: NLL of the actions; critic: MSE on returns).

    The history's last epoch reports how well the actor's mode reproduces the actions: ``accuracy``
    (the share it gets right) for a discrete action, ``action_error`` (its mean absolute error
    per action component) for a continuous one."""
    import torch as th

    policy = model.policy
    policy.set_training_mode(True)
    optimizer = th.optim.Adam(policy.parameters(), lr=lr)
    n = len(demos["actions"])
    rng = np.random.default_rng(seed)
    observations = {k: th.as_tensor(v) for k, v in demos["observations"].items()}
    actions = th.as_tensor(demos["actions"])
    returns = th.as_tensor(demos["returns"])
    # A discrete action is right or wrong; a continuous one is off by so much (mean |mode − action|).
    continuous = actions.is_floating_point()
    key, label = ("action_error", "action error") if continuous else ("accuracy", "action accuracy")
    history = {}
    for epoch in range(epochs):
        order = rng.permutation(n)
        nll_sum = value_sum = agreement = 0.0
        for start in range(0, n, batch_size):
            idx = th.as_tensor(order[start : start + batch_size])
            batch = observations[ARRAY_KEY][idx] if ARRAY_KEY in observations else {
                k: v[idx] for k, v in observations.items()}
            values, log_prob, _ = policy.evaluate_actions(batch, actions[idx])
            nll = -log_prob.mean()
            value_loss = th.nn.functional.mse_loss(values.flatten(), returns[idx])
            loss = nll + 0.5 * value_loss
            optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)
            optimizer.step()
            nll_sum += float(nll.detach()) * len(idx)
            value_sum += float(value_loss.detach()) * len(idx)
            with th.no_grad():
                mode = policy.get_distribution(batch).mode()
                if continuous:
                    agreement += float((mode - actions[idx]).abs().reshape(len(idx), -1).mean(dim=1).sum())
                else:
                    agreement += float((mode == actions[idx]).float().sum())
        history = {"epoch": epoch + 1, "nll": nll_sum / n, "value_mse": value_sum / n, key: agreement / n}
        print(f"behaviour cloning epoch {epoch + 1}/{epochs}: NLL {history['nll']:.3f}, "
              f"value MSE {history['value_mse']:.3f}, {label} {history[key]:.3f}")
    policy.set_training_mode(False)
    return history
