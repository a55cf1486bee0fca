"""``coopmcl evaluate``: score policies on environments over seeded episodes, paired across policies.

Every policy runs on every env for the same seeds S … S+N−1 (a paired comparison: policy A and
policy B meet the same start poses, people and sensor noise up to where their actions differ),
in ``--jobs`` spawned processes, with a progress bar. Per (policy, env) it reports:

* the success rate (``info["is_success"]`` at the episode's end) with a 95 % Wilson interval;
* the median time to localize with the distribution-free 95 % interval
  (:func:`train.statistics.median_ci`) and its quartiles (order statistics); an episode that
  never succeeds counts as ∞ (censored, not dropped), so a policy that fails often cannot look
  fast. The quartiles say what the median cannot when the times are bimodal, as on the office:
  a share of the starts is localized by the first scans whatever the policy does;
* the restricted mean time to localize: the mean of the time to localize with a failed episode
  counted at the env's time limit (``time_limit_s``), with its t interval. It is the area under
  the curve of the share not yet localized, so it moves smoothly with every episode. The median
  can jump by seconds when a few starts cross the office's cliff between "localized by the first
  scans" and "must drive to a camera";
* each pair of policies compared seed by seed (faster, slower, tied, and the sign test's p) and
  the paired difference of their restricted times with its t interval;
* the final pose error (mean and t interval), collisions (total and per episode), and, for
  ``CoopMCL-Calibrate-v0``, the floor RMS of the calibration, the pairs and the time;
* the paper's sample error over time (the weighted mean distance of the particles from the true
  position, once a second; after an episode ends its last value is carried forward), as a mean
  curve with its 95 % band — plotted per env in ``--plots DIR``.

Output: a table on the terminal, ``--json PATH`` (the figures and every episode's record) and
``--plots DIR``; ``--video DIR`` and ``--mcap DIR`` record every episode (an MP4 of the rendered
frames, a Foxglove MCAP of what the robot received and believed; ``coopmcl_env.recording``)
without changing it. Episodes are written to ``<json>.episodes.jsonl`` as they finish when ``--json``
names a file, and Ctrl-C reports the episodes already finished.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from train.jobs import ResultLog, WorkerDiedError, writable_dir
from train.reporting import add_json_option, emit, format_table, strict_json
from train.statistics import empirical_quantile, mean_ci, median_ci, sign_test

RECORD_EVERY_S = 1.0
#: Policies that load a PPO model, which --ppo-model replaces.
LEARNED_POLICIES = ("ppo", "ppo-curriculum", "ppo-skills")


# ---------------------------------------------------------------------- one episode

def run_episode(
    policy_name: str,
    env_id: str,
    seed: int,
    config: dict[str, Any] | None = None,
    policy_options: dict[str, Any] | None = None,
    recording: dict[str, str | None] | None = None,
) -> dict[str, Any]:
    """One seeded episode of ``policy_name`` on ``env_id``; the record of :func:`summarise`.

    ``policy_options`` are passed to the policy's factory (e.g. ``{"path": model}`` for ``ppo``).
    ``recording`` (``{"video": DIR, "mcap": DIR}``, either None) records the episode into
    ``<policy>_<env>_seed<seed>.mp4`` / ``.mcap``; the record then says what recording cost.

    The env is reset with ``seed`` and the policy with the same seed (its own Generator), so the
    record is reproducible. Truth is read from ``info`` only, to score.
    """
    import train.oracle  # noqa: F401  (registers the privileged bounds)
    from agents.base import make_policy, policy_interface
    from coopmcl_env.envs.config import overlay_config

    started = time.perf_counter()
    interface = policy_interface(policy_name, env_id, **(policy_options or {}))
    if interface:
        config = overlay_config(config, interface)
    env, recorder = _make_env(env_id, config, recording, f"{policy_name}_{env_id}_seed{seed}")
    try:
        policy = make_policy(policy_name, env, **(policy_options or {}))
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        base = env.unwrapped
        times, sample_error = [0.0], [float(info["sample_error_m"])]
        next_record = RECORD_EVERY_S
        terminated = truncated = False
        steps = 0
        person_contacts = 0
        while not (terminated or truncated):
            state = base.robot_state() if policy.uses_robot_state else None
            obs, _, terminated, truncated, info = env.step(policy.act(obs, state))
            steps += 1
            if info["collided"] and _touching_person(base):
                person_contacts += 1
            if info["time_s"] + 1e-9 >= next_record:
                times.append(round(float(info["time_s"]), 6))
                sample_error.append(float(info["sample_error_m"]))
                next_record += RECORD_EVERY_S
        if times[-1] < float(info["time_s"]) - 1e-9:  # the last step, between two records
            times.append(round(float(info["time_s"]), 6))
            sample_error.append(float(info["sample_error_m"]))
        success = bool(info["is_success"])
        record: dict[str, Any] = {
            "policy": policy_name,
            "env": env_id,
            "seed": int(seed),
            "success": success,
            "terminated": bool(terminated),
            "time_s": float(info["time_s"]),
            "time_to_success_s": float(info["time_s"]) if success else math.inf,
            "time_limit_s": float(base.config["time_limit"]),
            "final_pose_error_m": float(info["pose_error_m"]),
            "final_heading_error_deg": float(info["heading_error_deg"]),
            "final_sample_error_m": float(info["sample_error_m"]),
            "collisions": int(info["collisions"]),
            "wall_collisions": int(info["collisions"]) - person_contacts,
            "person_collisions": person_contacts,
            "steps": steps,
            "times": times,
            "sample_error": sample_error,
            "wall_s": 0.0,
        }
        for key in ("floor_rms_m", "pairs", "calibrated", "lost", "camera", "reprojection_rms_px"):
            if key in info:
                record[key] = info[key]
        if recorder is not None and recorder.costs:
            record["recording"] = recorder.costs[-1].as_dict()
        record["wall_s"] = round(time.perf_counter() - started, 3)
        return record
    finally:
        env.close()


def _make_env(
    env_id: str, config: dict[str, Any] | None, recording: dict[str, str | None] | None, name: str
) -> tuple[Any, Any]:
    """The episode's env, wrapped in a recorder when ``recording`` asks for one (and that recorder)."""
    import gymnasium as gym

    video_dir = (recording or {}).get("video")
    mcap_dir = (recording or {}).get("mcap")
    env = gym.make(f"coopmcl_env:{env_id}", config=config or None, render_mode="rgb_array" if video_dir else None)
    if not (video_dir or mcap_dir):
        return env, None
    from coopmcl_env.recording import RecordEpisodes

    recorder = RecordEpisodes(env, video_dir, mcap_dir, name=name)
    return recorder, recorder


def _touching_person(env: Any, slack: float = 0.05) -> bool:
    """Scoring only (truth): whether a contact of this step was with a person, not a wall — a
    walker that yields too late can touch a robot that did nothing wrong, a wall cannot."""
    people = getattr(env.world, "people", None)
    if people is None or len(people) == 0:
        return False
    xy = env.world.true_pose[:2]
    gap = np.hypot(*(people.positions - xy).T) - people.radii - env.world.config.robot.radius
    return bool(np.min(gap) <= slack)


def _task(
    args: tuple[str, str, int, dict[str, Any] | None, dict[str, Any] | None, dict[str, str | None] | None],
) -> dict[str, Any]:
    return run_episode(*args)


# ---------------------------------------------------------------------- statistics
def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (sound at 0 % and 100 %, unlike Wald's)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_curve(records: list[dict[str, Any]], horizon_s: float) -> dict[str, list[float]]:
    """Mean sample error per second over episodes (an episode's value at its last step carried
    forward after it ends) with the 95 % t band."""
    grid = np.arange(0.0, horizon_s + 1e-9, RECORD_EVERY_S)
    rows = []
    for r in records:
        t = np.asarray(r["times"], dtype=np.float64)
        e = np.asarray(r["sample_error"], dtype=np.float64)
        idx = np.clip(np.searchsorted(t, grid + 1e-6, side="right") - 1, 0, len(t) - 1)
        rows.append(e[idx])
    values = np.asarray(rows)
    mean, low, high = [], [], []
    for column in values.T:
        ci = mean_ci(column)
        mean.append(ci.estimate)
        low.append(ci.low)
        high.append(ci.high)
    return {"t": grid.tolist(), "mean": mean, "low": low, "high": high}


def capped_time(record: dict[str, Any]) -> float:
    """The episode's time to localize, a failure counted at the time limit (records written
    before ``time_limit_s`` was kept: their own end time, which is the limit for a truncation)."""
    if record["success"]:
        return float(record["time_to_success_s"])
    return float(record.get("time_limit_s", record["time_s"]))


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per (policy, env) figures of a list of episode records (see the module docstring)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["policy"], r["env"]), []).append(r)
    out: dict[str, Any] = {}
    for (policy, env_id), mine in sorted(groups.items()):
        mine = sorted(mine, key=lambda r: r["seed"])
        n = len(mine)
        wins = sum(r["success"] for r in mine)
        low, high = wilson_interval(wins, n)
        times = [r["time_to_success_s"] for r in mine]
        entry: dict[str, Any] = {
            "policy": policy,
            "env": env_id,
            "episodes": n,
            "seeds": [r["seed"] for r in mine],
            "success_rate": {"estimate": wins / n, "low": low, "high": high, "n": n},
            "time_to_success_s": median_ci(times).as_dict(),
            "time_to_success_quartiles_s": [empirical_quantile(times, 0.25), empirical_quantile(times, 0.75)],
            "time_to_success_restricted_mean_s": mean_ci([capped_time(r) for r in mine]).as_dict(),
            "final_pose_error_m": mean_ci([r["final_pose_error_m"] for r in mine]).as_dict(),
            "collisions_total": int(sum(r["collisions"] for r in mine)),
            "collisions_per_episode": float(np.mean([r["collisions"] for r in mine])),
            "episodes_with_collisions": int(sum(r["collisions"] > 0 for r in mine)),
            "wall_collisions_total": int(sum(r.get("wall_collisions", r["collisions"]) for r in mine)),
            "person_collisions_total": int(sum(r.get("person_collisions", 0) for r in mine)),
            "sample_error_curve": mean_curve(mine, max(max(r["time_s"] for r in mine), RECORD_EVERY_S)),
            "wall_s": float(sum(r["wall_s"] for r in mine)),
        }
        rms = [r["floor_rms_m"] for r in mine if r.get("floor_rms_m") is not None]
        if any("pairs" in r for r in mine):
            entry["calibrated"] = int(sum(bool(r.get("calibrated")) for r in mine))
            entry["floor_rms_m"] = mean_ci(rms).as_dict() if rms else None
            entry["floor_rms_max_m"] = max(rms) if rms else None
            entry["pairs"] = mean_ci([r.get("pairs", 0) for r in mine]).as_dict()
        out[f"{policy} @ {env_id}"] = entry
    return out


def paired_comparisons(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per env, each pair of policies compared seed by seed on the time to localize (∞ when an
    episode never succeeds): on how many of their common seeds the first was faster, slower or
    tied, and the sign test's p-value. The medians alone can hide what the pairing shows: where
    a share of the starts is decided by chance within a second, the median falls among those."""
    times: dict[tuple[str, str], dict[int, float]] = {}
    capped: dict[tuple[str, str], dict[int, float]] = {}
    for r in records:
        times.setdefault((r["env"], r["policy"]), {})[r["seed"]] = float(r["time_to_success_s"])
        capped.setdefault((r["env"], r["policy"]), {})[r["seed"]] = capped_time(r)
    out = []
    for env_id in sorted({env for env, _ in times}):
        names = sorted(policy for env, policy in times if env == env_id)
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                ta, tb = times[(env_id, a)], times[(env_id, b)]
                seeds = sorted(set(ta) & set(tb))
                faster = sum(ta[s] < tb[s] for s in seeds)
                slower = sum(ta[s] > tb[s] for s in seeds)
                ca, cb = capped[(env_id, a)], capped[(env_id, b)]
                difference = mean_ci([ca[s] - cb[s] for s in seeds]).as_dict() if seeds else None
                out.append(
                    {
                        "env": env_id,
                        "policy": a,
                        "versus": b,
                        "seeds": len(seeds),
                        "faster": faster,
                        "slower": slower,
                        "ties": len(seeds) - faster - slower,
                        "sign_test_p": sign_test(faster, slower),
                        "restricted_mean_difference_s": difference,
                    }
                )
    return out


def paired_lines(paired: list[dict[str, Any]]) -> list[str]:
    def difference(c: dict[str, Any]) -> str:
        d = c.get("restricted_mean_difference_s")
        if d is None:
            return ""
        return f"; restricted mean {d['estimate']:+.1f} s [{d['low']:+.1f}, {d['high']:+.1f}]"

    return [
        f"{c['policy']} vs {c['versus']} ({c['env']}, {c['seeds']} seeds): faster on {c['faster']}, "
        f"slower on {c['slower']}, tied on {c['ties']}; sign test p = {c['sign_test_p']:.2g}{difference(c)}"
        for c in paired
    ]


def table_rows(summary: dict[str, Any]) -> list[dict[str, Any]]:
    def fmt(x: float) -> str:
        return "∞" if math.isinf(x) else f"{x:.1f}"

    rows = []
    for entry in summary.values():
        sr, tl, fe = entry["success_rate"], entry["time_to_success_s"], entry["final_pose_error_m"]
        rm = entry["time_to_success_restricted_mean_s"]
        row = {
            "policy": entry["policy"],
            "env": entry["env"],
            "n": entry["episodes"],
            "success": f"{sr['estimate']:.0%} [{sr['low']:.0%}, {sr['high']:.0%}]",
            "median time (s) [95% CI]": f"{fmt(tl['estimate'])} [{fmt(tl['low'])}, {fmt(tl['high'])}]",
            "quartiles (s)": " / ".join(fmt(q) for q in entry["time_to_success_quartiles_s"]),
            "restricted mean (s) [95% CI]": f"{rm['estimate']:.1f} [{rm['low']:.1f}, {rm['high']:.1f}]",
            "final error (m)": f"{fe['estimate']:.2f} ± {max(fe['high'] - fe['estimate'], 0):.2f}",
            "collisions wall/person": f"{entry['wall_collisions_total']}/{entry['person_collisions_total']} "
            f"({entry['episodes_with_collisions']} ep)",
        }
        if entry.get("floor_rms_m"):
            row["floor RMS (cm)"] = (
                f"{100 * entry['floor_rms_m']['estimate']:.2f} (max {100 * entry['floor_rms_max_m']:.2f})"
            )
            row["pairs"] = f"{entry['pairs']['estimate']:.0f}"
        rows.append(row)
    return rows


# ---------------------------------------------------------------------- the job
def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("evaluate", help="score policies on environments over seeded episodes")
    parser.add_argument("--policy", required=True, help="policy name(s), comma-separated (see --list)")
    parser.add_argument("--env", default="CoopMCL-Localize-v0", help="env id(s), comma-separated")
    parser.add_argument("--config", default=None, help="JSON object merged into every env's config")
    parser.add_argument("--episodes", type=int, default=50, help="episodes per policy and env (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="first seed (episodes use seed … seed+N−1)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument(
        "--ppo-model",
        default=None,
        metavar="ZIP",
        help="the model --policy ppo (or ppo-curriculum, ppo-skills) loads (default: the shipped one)",
    )
    parser.add_argument("--plots", default=None, metavar="DIR", help="write the sample-error plots into DIR")
    parser.add_argument("--video", default=None, metavar="DIR", help="write an MP4 of every episode into DIR")
    parser.add_argument(
        "--mcap", default=None, metavar="DIR", help="write a Foxglove MCAP recording of every episode into DIR"
    )
    add_json_option(parser)
    parser.set_defaults(run=run)


def parse_request(args: argparse.Namespace) -> tuple[list[str], list[str], dict[str, Any] | None]:
    """Validated policy names, env ids and config; a SystemExit with a message otherwise."""
    import train.oracle  # noqa: F401  (registers the privileged bounds)
    from agents.base import available_policies
    from coopmcl_env.registration import ENV_SPECS, check_config

    known = available_policies()
    policies = [p.strip() for p in str(args.policy).split(",") if p.strip()]
    bad = [p for p in policies if p not in known]
    if bad or not policies:
        raise SystemExit(f"--policy: unknown {bad or policies}; choose from {', '.join(known)}")
    envs = [e.strip().removeprefix("coopmcl_env:") for e in str(args.env).split(",") if e.strip()]
    bad = [e for e in envs if e not in ENV_SPECS]
    if bad or not envs:
        raise SystemExit(f"--env: unknown {bad or envs}; choose from {', '.join(ENV_SPECS)}")
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    config = parse_config_option(args.config)
    # Each env must accept the config (unknown keys refused with a suggestion) before any worker starts.
    for env_id in envs:
        try:
            check_config(env_id, config)
        except ValueError as exc:
            raise SystemExit(f"--config for {env_id}: {exc}") from exc
    return policies, envs, config


def parse_config_option(text: str | None) -> dict[str, Any] | None:
    """``--config``'s JSON object (None when not given); a SystemExit with a message otherwise."""
    if not text:
        return None
    try:
        config = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SystemExit(f"--config: not valid JSON ({exc})") from exc
    if not isinstance(config, dict):
        raise SystemExit("--config: must be a JSON object")
    return config


def check_model_files(policies: list[str], envs: list[str], options: dict[str, dict[str, Any]]) -> None:
    """Every model file the learned policies of the request will load is intact (and a shipped
    one matches its checksum), before any worker starts: ``SystemExit`` naming the file if not."""
    from agents.base import POLICIES
    from agents.ppo import check_model_file

    for name in policies:
        if name not in LEARNED_POLICIES:
            continue
        given = (options.get(name) or {}).get("path")
        try:
            paths = {Path(given)} if given else {POLICIES[name].model_path(env_id) for env_id in envs}
            for path in sorted(paths):
                check_model_file(path)
        except (ValueError, FileNotFoundError) as exc:
            raise SystemExit(f"--policy {name}: {exc}") from exc


def privileged_policy(name: str) -> bool:
    """Whether the registered policy ``name`` reads the simulator's truth (``train.oracle``)."""
    from agents.base import POLICIES

    return bool(getattr(POLICIES.get(name), "privileged", False))


def run(args: argparse.Namespace) -> int:
    policies, envs, config = parse_request(args)
    plots = writable_dir(args.plots, "--plots") if args.plots else None
    recording = None
    if args.video or args.mcap:
        recording = {
            "video": str(writable_dir(args.video, "--video")) if args.video else None,
            "mcap": str(writable_dir(args.mcap, "--mcap")) if args.mcap else None,
        }
    log_path = None
    if args.json and args.json != "-":
        target = Path(args.json)
        writable_dir(target.parent, "--json")
        log_path = target.with_name(target.name + ".episodes.jsonl")
    options = {}
    if args.ppo_model is not None:
        learned = [p for p in LEARNED_POLICIES if p in policies]
        if len(learned) != 1:
            asked = ", ".join(learned) if learned else "none of them"
            raise SystemExit(f"--ppo-model is for one of --policy {', '.join(LEARNED_POLICIES)}, asked for {asked}")
        if not Path(args.ppo_model).is_file():
            raise SystemExit(f"--ppo-model {args.ppo_model}: no such file")
        options[learned[0]] = {"path": args.ppo_model}
    check_model_files(policies, envs, options)
    report = evaluate(policies, envs, config, args.episodes, args.seed, args.jobs, log_path, options, recording)
    if plots is not None and report["episodes"]:
        draw_curves(report, plots)
        report["plots"] = str(plots)
    rows = table_rows(report["summary"])
    columns = ["policy", "env", "n", "success", "median time (s) [95% CI]", "quartiles (s)",
               "restricted mean (s) [95% CI]", "final error (m)", "collisions wall/person"]
    if any("floor RMS (cm)" in r for r in rows):
        columns += ["floor RMS (cm)", "pairs"]
    table = format_table(rows, columns)
    if report["paired"]:
        lines = paired_lines(report["paired"])
        table += "\npaired, seed by seed, time to localize:\n" + "\n".join("  " + line for line in lines)
    if report["privileged"]:
        names = ", ".join(report["privileged"])
        table += f"\nprivileged (read the simulator's truth; bounds, not agents): {names}"
    table += f"\n{report['episodes_finished']} episodes in {report['wall_s']:.0f} s wall time ({args.jobs} jobs)"
    if report["interrupted"]:
        table += f"\nINTERRUPTED: {report['episodes_finished']} of {report['episodes_planned']} episodes finished"
    emit(strict_json(report), table, args.json)
    return 130 if report["interrupted"] else 0


def evaluate(
    policies: list[str],
    envs: list[str],
    config: dict[str, Any] | None,
    episodes: int,
    seed: int,
    jobs: int,
    log_path: Path | None = None,
    policy_options: dict[str, dict[str, Any]] | None = None,
    recording: dict[str, str | None] | None = None,
) -> dict[str, Any]:
    """Run every (policy, env, seed) episode; the report (also after Ctrl-C: the finished ones).

    ``policy_options`` maps a policy name to its factory's keyword arguments; ``recording`` is
    :func:`run_episode`'s."""
    started = time.perf_counter()
    options = policy_options or {}
    tasks = [
        (p, e, s, config, options.get(p), recording)
        for s in range(seed, seed + episodes)
        for e in envs
        for p in policies
    ]
    records, interrupted = run_episodes(_task, tasks, jobs, log_path)
    records.sort(key=lambda r: (r["policy"], r["env"], r["seed"]))
    return {
        "policies": policies,
        "envs": envs,
        "config": config,
        "seeds": [seed, seed + episodes - 1],
        "episodes_planned": len(tasks),
        "episodes_finished": len(records),
        "interrupted": interrupted,
        "wall_s": round(time.perf_counter() - started, 1),
        "privileged": [p for p in policies if privileged_policy(p)],
        "summary": summarise(records) if records else {},
        "paired": paired_comparisons(records),
        "episodes": records,
    }


def run_episodes(
    function: Callable[[Any], dict[str, Any]], tasks: Sequence[Any], jobs: int, log_path: Path | None = None
) -> tuple[list[dict[str, Any]], bool]:
    """``function`` (one task → one episode record) on every task in ``jobs`` processes, with a
    progress bar; each record is appended to ``log_path`` (JSONL) as it finishes. Returns the
    records in the order they finished and whether Ctrl-C stopped the run."""
    log = ResultLog(log_path, len(tasks), "episodes", "ep", line=strict_json, postfix=_progress_note)
    try:
        interrupted = log.run(function, tasks, jobs)
    except WorkerDiedError as exc:
        kept = f"; the {len(log.results)} finished episodes are in {log_path}" if log_path is not None else ""
        raise WorkerDiedError(f"{exc}{kept}") from None
    return log.results, interrupted


def _progress_note(record: dict[str, Any]) -> str:
    """The progress bar's note on the episode just finished."""
    return f"{record['policy']} seed {record['seed']}: {'ok' if record['success'] else 'fail'}"


def draw_curves(report: dict[str, Any], out: Path) -> list[Path]:
    """One plot per env: each policy's mean sample error over time with its 95 % band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for env_id in report["envs"]:
        entries = [e for e in report["summary"].values() if e["env"] == env_id]
        if not entries:
            continue
        fig, ax = plt.subplots(figsize=(7, 4))
        for entry in entries:
            c = entry["sample_error_curve"]
            ax.plot(c["t"], c["mean"], label=f"{entry['policy']} (n={entry['episodes']})")
            ax.fill_between(c["t"], c["low"], c["high"], alpha=0.2)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("sample error (m)")
        ax.set_title(f"{env_id}: mean sample error, 95 % band")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"sample_error_{env_id}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


