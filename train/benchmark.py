"""``coopmcl benchmark``: the fixed, versioned evaluation protocol of the Localize envs.

The suite (``train/benchmark_suite.yml``, with its ``version``) names the floors — an env id, a
config and a seed range each — the filter draws and the default policies. Every policy runs on
every start of every floor twice, the env's ``filter_seed`` taking each of the suite's
``filter_draws``: the world and the policy meet the same start, people and sensor noise, and the
filter draws its own random stream anew. The episodes are :func:`train.evaluate.run_episode`'s,
run in ``--jobs`` processes and written to a JSONL as they finish (Ctrl-C reports the finished).

Per floor and policy it reports the success rate and the median time to localize over all the
episodes (a failure counts as ∞), the restricted mean (a failure counted at the time limit)
averaged over the draws of each start, with the t interval over the starts, and the paired,
start-by-start difference of that mean against the best scripted agent: the policy neither
privileged nor learned with the lowest restricted mean on that floor. ``gap_closed`` is a
policy's share of the gap between the best scripted agent (0) and the oracle (1).

``--select-floors`` applies the suite's rule for its generated floors and prints the ones it
chooses; it was run once, and its choice and figures are recorded in the suite file.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from train.evaluate import (
    capped_time,
    parse_config_option,
    privileged_policy,
    run_episode,
    run_episodes,
    wilson_interval,
)
from train.jobs import writable_dir
from train.reporting import add_json_option, emit, format_table, strict_json
from train.statistics import empirical_quantile, mean_ci, median_ci, sign_test

DEFAULT_SUITE = Path(__file__).with_name("benchmark_suite.yml")


# ---------------------------------------------------------------------- the suite
@dataclass(frozen=True)
class Floor:
    """One floor of the suite: an env id, the config merged into it, the first and last seed."""

    name: str
    env: str
    config: dict[str, Any]
    seeds: tuple[int, int]

    def seed_list(self, starts: int | None = None) -> list[int]:
        """The floor's seeds, or its first ``starts`` of them."""
        first, last = self.seeds
        count = last - first + 1 if starts is None else min(starts, last - first + 1)
        return list(range(first, first + count))


@dataclass(frozen=True)
class SelectionRule:
    """How the generated floors are chosen (see the suite file's ``generated_floors``)."""

    env: str
    policy: str
    map_prefix: str
    first_map_seed: int
    last_map_seed: int
    selection_seeds: tuple[int, int]
    median_above_s: float
    count: int
    benchmark_seeds: tuple[int, int]
    chosen: tuple[str, ...] = ()


@dataclass(frozen=True)
class Suite:
    version: int
    filter_draws: tuple[int, ...]
    policies: tuple[str, ...]
    oracle: str
    floors: dict[str, Floor]
    selection: SelectionRule
    path: Path = field(default=DEFAULT_SUITE)


def _seed_range(value: Any, where: str) -> tuple[int, int]:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value)
        or value[0] > value[1]
    ):
        raise ValueError(f"{where}: must be [first, last] seeds (integers, 0 <= first <= last), got {value!r}")
    return int(value[0]), int(value[1])


def load_suite(path: str | Path | None = None) -> Suite:
    """The suite of ``path`` (default: the shipped one), checked: a ``ValueError`` naming the bad
    entry otherwise. Every floor's config must be one its env accepts."""
    import yaml

    from coopmcl_env.registration import check_config

    source = DEFAULT_SUITE if path is None else Path(path)
    try:
        data = yaml.safe_load(source.read_text())
    except OSError as exc:
        raise ValueError(f"suite {source}: cannot read ({exc.strerror or exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"suite {source}: not a mapping")
    missing = [k for k in ("version", "filter_draws", "policies", "oracle", "floors") if k not in data]
    if missing:
        raise ValueError(f"suite {source}: missing {missing}")
    draws = data["filter_draws"]
    if (
        not isinstance(draws, list)
        or not draws
        or len(set(draws)) != len(draws)
        or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in draws)
    ):
        raise ValueError(f"suite {source}: filter_draws must be distinct integers >= 0, got {draws!r}")
    floors: dict[str, Floor] = {}
    for name, entry in (data["floors"] or {}).items():
        where = f"suite {source}, floor {name!r}"
        if not isinstance(entry, dict) or "env" not in entry or "seeds" not in entry:
            raise ValueError(f"{where}: needs 'env' and 'seeds'")
        config = dict(entry.get("config") or {})
        try:
            check_config(str(entry["env"]), config)
        except KeyError as exc:
            raise ValueError(f"{where}: unknown env {entry['env']!r}") from exc
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from exc
        floors[str(name)] = Floor(str(name), str(entry["env"]), config, _seed_range(entry["seeds"], f"{where}, seeds"))
    if not floors:
        raise ValueError(f"suite {source}: no floors")
    rule = _selection_rule(data.get("generated_floors"), source, floors)
    return Suite(
        version=int(data["version"]),
        filter_draws=tuple(int(d) for d in draws),
        policies=tuple(str(p) for p in data["policies"]),
        oracle=str(data["oracle"]),
        floors=floors,
        selection=rule,
        path=source,
    )


def _selection_rule(data: Any, source: Path, floors: Mapping[str, Floor]) -> SelectionRule:
    where = f"suite {source}, generated_floors"
    if not isinstance(data, dict):
        raise ValueError(f"{where}: missing or not a mapping")
    try:
        rule = SelectionRule(
            env=str(data["env"]),
            policy=str(data["policy"]),
            map_prefix=str(data["map_prefix"]),
            first_map_seed=int(data["first_map_seed"]),
            last_map_seed=int(data["last_map_seed"]),
            selection_seeds=_seed_range(data["selection_seeds"], f"{where}.selection_seeds"),
            median_above_s=float(data["median_above_s"]),
            count=int(data["count"]),
            benchmark_seeds=_seed_range(data["benchmark_seeds"], f"{where}.benchmark_seeds"),
            chosen=tuple(str(m) for m in data.get("chosen") or ()),
        )
    except KeyError as exc:
        raise ValueError(f"{where}: missing {exc.args[0]!r}") from exc
    low, high = rule.selection_seeds
    for floor in floors.values():
        if floor.seeds[0] <= high and low <= floor.seeds[1]:
            raise ValueError(f"{where}: selection seeds {list(rule.selection_seeds)} overlap floor {floor.name!r}'s")
    maps = {floor.config.get("map") for floor in floors.values()}
    absent = [m for m in rule.chosen if m not in maps]
    if absent:
        raise ValueError(f"{where}: chosen map(s) {absent} are not among the floors")
    return rule


# ---------------------------------------------------------------------- policies
def policy_kind(name: str) -> str:
    """``"privileged"`` (reads the simulator's truth), ``"learned"`` (a name starting with
    ``ppo``) or ``"scripted"``."""
    import train.oracle  # noqa: F401  (registers the privileged bounds)

    if privileged_policy(name):
        return "privileged"
    if name.startswith("ppo"):
        return "learned"
    return "scripted"


def best_scripted(restricted_means: Mapping[str, float]) -> str | None:
    """The scripted policy (neither privileged nor learned) with the lowest restricted mean; ties
    go to the first name in sorted order. None without a scripted policy."""
    scripted = sorted(p for p in restricted_means if policy_kind(p) == "scripted")
    if not scripted:
        return None
    return min(scripted, key=lambda p: restricted_means[p])


def gap_closed(best_scripted_s: float, policy_s: float, oracle_s: float) -> float | None:
    """The share of the gap between the best scripted agent (0) and the oracle (1) that a policy's
    restricted mean closes; None when the oracle is no faster than the best scripted agent."""
    gap = best_scripted_s - oracle_s
    if not gap > 0:
        return None
    return (best_scripted_s - policy_s) / gap


# ---------------------------------------------------------------------- the episodes
def _benchmark_task(task: tuple[str, int, tuple[Any, ...]]) -> dict[str, Any]:
    floor, draw, episode = task
    record = run_episode(*episode)
    record["floor"] = floor
    record["draw"] = draw
    return record


def floor_config(floor: Floor, override: Mapping[str, Any] | None, draw: int | None) -> dict[str, Any]:
    """The config an episode of ``floor`` runs with: the floor's, the user's override, the draw."""
    from coopmcl_env.envs.config import overlay_config

    config = overlay_config(floor.config, override)
    if draw is not None:
        config["filter_seed"] = draw
    return config


def benchmark_tasks(
    suite: Suite,
    floors: Sequence[str],
    policies: Sequence[str],
    starts: int | None,
    override: Mapping[str, Any] | None = None,
    policy_options: Mapping[str, dict[str, Any]] | None = None,
) -> list[tuple[str, int, tuple[Any, ...]]]:
    """Every (floor, draw, episode) task, start by start across the floors, so that a run stopped
    early has the same starts for every policy of a floor."""
    options = policy_options or {}
    seeds = {name: suite.floors[name].seed_list(starts) for name in floors}
    tasks = []
    for index in range(max(len(s) for s in seeds.values())):
        for name in floors:
            if index >= len(seeds[name]):
                continue
            floor = suite.floors[name]
            for draw in suite.filter_draws:
                config = floor_config(floor, override, draw)
                for policy in policies:
                    episode = (policy, floor.env, seeds[name][index], config, options.get(policy))
                    tasks.append((name, draw, episode))
    return tasks


# ---------------------------------------------------------------------- the figures
def _per_start(records: Sequence[dict[str, Any]], draws: int) -> dict[int, float]:
    """Start → the restricted time averaged over its draws, for the starts with every draw."""
    by_seed: dict[int, list[float]] = {}
    for r in records:
        by_seed.setdefault(int(r["seed"]), []).append(capped_time(r))
    return {seed: sum(t) / len(t) for seed, t in sorted(by_seed.items()) if len(t) == draws}


def floor_figures(records: Sequence[dict[str, Any]], draws: int, oracle: str) -> dict[str, Any]:
    """One floor's figures per policy (the module docstring), the best scripted agent and the gap."""
    by_policy: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_policy.setdefault(r["policy"], []).append(r)
    policies: dict[str, dict[str, Any]] = {}
    starts: dict[str, dict[int, float]] = {}
    for policy, mine in sorted(by_policy.items()):
        n = len(mine)
        wins = sum(bool(r["success"]) for r in mine)
        low, high = wilson_interval(wins, n)
        times = [float(r["time_to_success_s"]) for r in mine]
        starts[policy] = _per_start(mine, draws)
        entry: dict[str, Any] = {
            "kind": policy_kind(policy),
            "episodes": n,
            "starts": len(starts[policy]),
            "success": wins / n,
            "success_interval": [low, high],
            "median_s": median_ci(times).estimate,
            "median_interval_s": [median_ci(times).low, median_ci(times).high],
            "quartiles_s": [empirical_quantile(times, 0.25), empirical_quantile(times, 0.75)],
            "restricted_mean_s": _interval(list(starts[policy].values())),
            "collisions_per_episode": sum(int(r["collisions"]) for r in mine) / n,
        }
        policies[policy] = entry
    means = {p: e["restricted_mean_s"]["estimate"] for p, e in policies.items() if e["restricted_mean_s"]}
    best = best_scripted(means)
    oracle_s = means.get(oracle)
    oracle_gap = None if best is None or oracle_s is None else means[best] - oracle_s
    for policy, entry in policies.items():
        entry["versus_best_scripted"] = None if best is None else _paired(starts[policy], starts[best])
        closed = None
        if oracle_gap is not None and policy in means:
            closed = gap_closed(means[best], means[policy], oracle_s)
        entry["gap_closed"] = closed
    return {
        "policies": policies,
        "best_scripted": best,
        "oracle": oracle if oracle in policies else None,
        "oracle_gap_s": oracle_gap,
        "oracle_gap_share": None if oracle_gap is None or not means[best] > 0 else oracle_gap / means[best],
    }


def _interval(values: Sequence[float]) -> dict[str, float] | None:
    if not values:
        return None
    ci = mean_ci(values)
    return {"estimate": ci.estimate, "low": ci.low, "high": ci.high, "n": ci.n}


def _paired(mine: Mapping[int, float], best: Mapping[int, float]) -> dict[str, Any] | None:
    """This policy minus the best scripted agent, start by start (restricted times averaged over
    the draws): the mean difference with its t interval, and the sign test's counts."""
    seeds = sorted(set(mine) & set(best))
    if not seeds:
        return None
    differences = [mine[s] - best[s] for s in seeds]
    faster = sum(d < 0 for d in differences)
    slower = sum(d > 0 for d in differences)
    return {
        "restricted_mean_difference_s": _interval(differences),
        "starts": len(seeds),
        "faster": faster,
        "slower": slower,
        "ties": len(seeds) - faster - slower,
        "sign_test_p": sign_test(faster, slower),
    }


def floor_table(name: str, floor: dict[str, Any]) -> str:
    """One floor's table, with the best scripted agent and the oracle's gap under it."""

    def fmt(x: float) -> str:
        return "∞" if math.isinf(x) else f"{x:.1f}"

    rows = []
    for policy, e in floor["policies"].items():
        rm, paired = e["restricted_mean_s"], e["versus_best_scripted"]
        difference = paired["restricted_mean_difference_s"] if paired else None
        rows.append(
            {
                "policy": policy + ("" if e["kind"] == "scripted" else f" ({e['kind']})"),
                "starts": e["starts"],
                "success": f"{e['success']:.0%} [{e['success_interval'][0]:.0%}, {e['success_interval'][1]:.0%}]",
                "median (s) [95% CI]": f"{fmt(e['median_s'])} [{fmt(e['median_interval_s'][0])}, "
                f"{fmt(e['median_interval_s'][1])}]",
                "restricted mean (s) [95% CI]": (
                    f"{rm['estimate']:.1f} [{rm['low']:.1f}, {rm['high']:.1f}]" if rm else ""
                ),
                "vs best scripted (s) [95% CI]": f"{difference['estimate']:+.1f} [{difference['low']:+.1f}, "
                f"{difference['high']:+.1f}]"
                if difference and policy != floor["best_scripted"]
                else "",
                "gap closed": "" if e["gap_closed"] is None else f"{e['gap_closed']:.2f}",
            }
        )
    columns = ["policy", "starts", "success", "median (s) [95% CI]", "restricted mean (s) [95% CI]",
               "vs best scripted (s) [95% CI]", "gap closed"]
    lines = [f"{name} ({floor['env']}, seeds {floor['seeds'][0]}-{floor['seeds'][1]})", format_table(rows, columns)]
    if floor["best_scripted"] is not None:
        gap = floor["oracle_gap_s"]
        note = f"best scripted: {floor['best_scripted']}"
        if gap is not None and gap > 0:
            share = floor["oracle_gap_share"]
            note += f"; the oracle ({floor['oracle']}) is {gap:.1f} s faster in restricted mean"
            note += f" ({share:.0%})" if share is not None else ""
        elif gap is not None:
            note += f"; the oracle ({floor['oracle']}) is no faster (gap {gap:.1f} s): no gap to close"
        lines.append(note)
    return "\n".join(lines)


# ---------------------------------------------------------------------- the job
def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("benchmark", help="run the fixed, versioned benchmark suite of the Localize envs")
    parser.add_argument(
        "--policy",
        default=None,
        help="policy names, comma-separated (default: the suite's); names starting with + are added to the suite's",
    )
    parser.add_argument("--floors", default=None, help="floor names, comma-separated (default: all of the suite)")
    parser.add_argument(
        "--episodes", type=int, default=None, help="run each floor's first N starts only (default: all of them)"
    )
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--suite", default=None, metavar="YAML", help="the suite file (default: the shipped one)")
    parser.add_argument(
        "--config", default=None, help="JSON object merged into every floor's config (not the protocol then)"
    )
    parser.add_argument(
        "--ppo-model", default=None, metavar="ZIP", help="the model the one learned policy of --policy loads"
    )
    parser.add_argument(
        "--log",
        default=None,
        metavar="JSONL",
        help="where every episode is written as it finishes (default: <json>.episodes.jsonl, "
        "or benchmark-v<version>.episodes.jsonl here)",
    )
    parser.add_argument(
        "--select-floors",
        action="store_true",
        help="apply the suite's rule for its generated floors and print the chosen ones (runs no benchmark)",
    )
    add_json_option(parser)
    parser.set_defaults(run=run)


@dataclass(frozen=True)
class Request:
    suite: Suite
    floors: list[str]
    policies: list[str]
    starts: int | None
    override: dict[str, Any] | None
    policy_options: dict[str, dict[str, Any]]


def parse_request(args: argparse.Namespace) -> Request:
    """The validated request; a SystemExit with a message otherwise."""
    import train.oracle  # noqa: F401  (registers the privileged bounds)
    from agents.base import available_policies
    from coopmcl_env.registration import check_config

    try:
        suite = load_suite(args.suite)
    except ValueError as exc:
        raise SystemExit(f"--suite: {exc}") from exc
    floors = list(suite.floors)
    if args.floors is not None:
        floors = [f.strip() for f in str(args.floors).split(",") if f.strip()]
    bad = [f for f in floors if f not in suite.floors]
    if bad or not floors:
        raise SystemExit(f"--floors: unknown {bad or floors}; choose from {', '.join(suite.floors)}")
    asked = [p.strip() for p in str(args.policy).split(",") if p.strip()] if args.policy is not None else []
    added = [p.removeprefix("+") for p in asked if p.startswith("+")]
    if added and len(added) < len(asked):
        raise SystemExit("--policy: either list the policies or add to the suite's with +name, not both")
    policies = list(dict.fromkeys(asked if asked and not added else [*suite.policies, *added]))
    known = available_policies()
    bad = [p for p in policies if p not in known]
    if bad or not policies:
        raise SystemExit(f"--policy: unknown {bad or policies}; choose from {', '.join(known)}")
    if args.episodes is not None and args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    override = parse_config_option(args.config)
    if override is not None:
        for name in floors:
            floor = suite.floors[name]
            try:
                check_config(floor.env, floor_config(floor, override, suite.filter_draws[0]))
            except ValueError as exc:
                raise SystemExit(f"--config for floor {name!r}: {exc}") from exc
    options: dict[str, dict[str, Any]] = {}
    if args.ppo_model is not None:
        learned = [p for p in policies if policy_kind(p) == "learned"]
        if len(learned) != 1:
            raise SystemExit(f"--ppo-model is for one learned policy of --policy, asked for {learned or 'none'}")
        if not Path(args.ppo_model).is_file():
            raise SystemExit(f"--ppo-model {args.ppo_model}: no such file")
        options[learned[0]] = {"path": args.ppo_model}
    return Request(suite, floors, policies, args.episodes, override, options)


def _log_path(args: argparse.Namespace, version: int) -> Path:
    if args.log:
        path = Path(args.log)
    elif args.json and args.json != "-":
        path = Path(args.json).with_name(Path(args.json).name + ".episodes.jsonl")
    else:
        path = Path(f"benchmark-v{version}.episodes.jsonl")
    writable_dir(path.parent, "--log")
    return path


def run(args: argparse.Namespace) -> int:
    if args.select_floors:
        return run_selection(args)
    request = parse_request(args)
    if args.json and args.json != "-":
        writable_dir(Path(args.json).parent, "--json")
    log_path = _log_path(args, request.suite.version)
    report = benchmark(request, args.jobs, log_path)
    tables = [floor_table(name, floor) for name, floor in report["floors"].items()]
    text = "\n\n".join(tables)
    if not report["protocol"]:
        text += "\n\nnot the full protocol: a subset of floors or starts, or a config override"
    text += (
        f"\n{report['episodes_finished']} episodes in {report['wall_s']:.0f} s wall time ({args.jobs} jobs); "
        f"every episode in {log_path}"
    )
    if report["interrupted"]:
        text += f"\nINTERRUPTED: {report['episodes_finished']} of {report['episodes_planned']} episodes finished"
    emit(strict_json(report), text, args.json)
    return 130 if report["interrupted"] else 0


def benchmark(request: Request, jobs: int, log_path: Path | None = None) -> dict[str, Any]:
    """Run the request's episodes; the report (also after Ctrl-C: the finished ones)."""
    started = time.perf_counter()
    suite = request.suite
    tasks = benchmark_tasks(
        suite, request.floors, request.policies, request.starts, request.override, request.policy_options
    )
    records, interrupted = run_episodes(_benchmark_task, tasks, jobs, log_path)
    floors: dict[str, Any] = {}
    for name in request.floors:
        floor = suite.floors[name]
        seeds = floor.seed_list(request.starts)
        mine = [r for r in records if r["floor"] == name]
        entry: dict[str, Any] = {
            "env": floor.env,
            "config": floor_config(floor, request.override, None),
            "seeds": [seeds[0], seeds[-1]],
            "episodes": len(mine),
        }
        entry.update(floor_figures(mine, len(suite.filter_draws), suite.oracle) if mine else _no_figures())
        floors[name] = entry
    full = request.starts is None or all(
        len(suite.floors[n].seed_list(request.starts)) == len(suite.floors[n].seed_list()) for n in request.floors
    )
    return {
        "version": suite.version,
        "suite": str(suite.path),
        "protocol": full and request.override is None and request.floors == list(suite.floors),
        "filter_draws": list(suite.filter_draws),
        "policies": request.policies,
        "config_override": request.override,
        "episodes_planned": len(tasks),
        "episodes_finished": len(records),
        "interrupted": interrupted,
        "episodes_log": None if log_path is None else str(log_path),
        "wall_s": round(time.perf_counter() - started, 1),
        "floors": floors,
    }


def _no_figures() -> dict[str, Any]:
    return {"policies": {}, "best_scripted": None, "oracle": None, "oracle_gap_s": None, "oracle_gap_share": None}


# ---------------------------------------------------------------------- the generated floors
def run_selection(args: argparse.Namespace) -> int:
    """``--select-floors``: the suite's rule applied, floor by floor, until it has chosen enough."""
    from train.evaluate import evaluate

    try:
        suite = load_suite(args.suite)
    except ValueError as exc:
        raise SystemExit(f"--suite: {exc}") from exc
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {args.jobs}")
    rule = suite.selection
    first, last = rule.selection_seeds
    log_path = Path(args.log or f"benchmark-v{suite.version}-selection.episodes.jsonl")
    writable_dir(log_path.parent, "--log")
    log = log_path.open("w")
    started = time.perf_counter()
    tried: list[dict[str, Any]] = []
    chosen: list[str] = []
    try:
        for map_seed in range(rule.first_map_seed, rule.last_map_seed + 1):
            name = f"{rule.map_prefix}{map_seed}"
            config = {"map": name}
            problem = _unbuildable(rule.env, config)
            if problem is not None:
                tried.append({"map": name, "skipped": problem})
                print(f"{name}: skipped ({problem})")
                continue
            report = evaluate([rule.policy], [rule.env], config, last - first + 1, first, args.jobs)
            for record in report["episodes"]:
                log.write(json.dumps(strict_json(record)) + "\n")
            log.flush()
            if report["interrupted"]:
                raise KeyboardInterrupt
            entry = next(iter(report["summary"].values()))
            median = entry["time_to_success_s"]
            figures = {
                "map": name,
                "median_s": median["estimate"],
                "median_interval_s": [median["low"], median["high"]],
                "success": entry["success_rate"]["estimate"],
                "restricted_mean_s": entry["time_to_success_restricted_mean_s"]["estimate"],
                "qualifies": median["estimate"] > rule.median_above_s,
            }
            tried.append(figures)
            print(
                f"{name}: {rule.policy} median {figures['median_s']:.1f} s "
                f"[{median['low']:.1f}, {median['high']:.1f}], "
                f"success {figures['success']:.0%}, restricted mean {figures['restricted_mean_s']:.1f} s"
                f" -> {'chosen' if figures['qualifies'] else 'not chosen'}",
                flush=True,
            )
            if figures["qualifies"]:
                chosen.append(name)
                if len(chosen) == rule.count:
                    break
    except KeyboardInterrupt:
        print("interrupted: the floors tried so far are below")
    finally:
        log.close()
    report = {
        "version": suite.version,
        "rule": {k: getattr(rule, k) for k in ("env", "policy", "map_prefix", "first_map_seed", "last_map_seed",
                                               "selection_seeds", "median_above_s", "count")},
        "tried": tried,
        "chosen": chosen,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    text = f"chosen: {', '.join(chosen) or 'none'} ({report['wall_s']:.0f} s; episodes in {log_path})"
    if len(chosen) < rule.count:
        text += f"\nonly {len(chosen)} of the {rule.count} floors asked for qualified"
    emit(strict_json(report), text, args.json)
    return 0 if len(chosen) == rule.count else 1


def _unbuildable(env_id: str, config: dict[str, Any]) -> str | None:
    """Why the env cannot be built on this floor (its cameras not self-calibrated, say), or None.
    Building it here also self-calibrates the floor's cameras once, before any worker starts."""
    import gymnasium as gym

    try:
        env = gym.make(f"coopmcl_env:{env_id}", config=config)
    except (ValueError, RuntimeError) as exc:
        return str(exc)
    env.close()
    return None
