"""The scripted agents: baselines a learned policy must beat, all behind :class:`agents.base.Policy`.

Each one computes a (v, ω) command from the robot's own state (:class:`~filters.robot_state.RobotState`:
its belief, map, calibrated cameras and latest scan — never the truth), passes it through the
laser shield (:class:`filters.navigation.shield.LaserShield`: commands that the current scan shows would
hit something are replaced by the nearest safe one) and encodes it for the env's action space
(:class:`agents.base.CommandEncoder`).

===================  ==========================================================================
``random-walk``      forward; turns in place by a random angle when the laser shows an obstacle
                     ahead, and now and then at random (Poisson), toward the more open side
``wall-follower``    keeps the wall on its right at 0.7 m (proportional control on the laser's
                     right-hand ranges), turns left in place at a wall ahead
``path-follower``    the scenario's named path (A → B → C on the office, then back), followed
                     by pure pursuit from the *believed* pose (see :class:`PathFollower`)
``entropy-greedy``   one-step look-ahead on the expected entropy of the belief (Active Markov
                     Localization, Fox, Burgard and Thrun 1998): of eight turn-then-drive
                     primitives the most informative; with nothing to learn within one, on to
                     floor not seen lately (see :class:`EntropyGreedy`)
``lookahead``        target-point planner: the reachable target whose path best separates the
                     belief's hypotheses (laser at the target, camera views on the way) per
                     second of travel, driven by Dijkstra + pure pursuit (see :class:`LookAheadPlanner`)
``zigzag``           the paper's Figure 2 calibration drive for ``CoopMCL-Calibrate-v0``
                     (:class:`filters.navigation.zigzag.ZigZagCalibrator` behind the policy interface)
===================  ==========================================================================
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from agents.base import CommandEncoder, Policy, register_policy, wrap
from agents.belief_modes import Hypotheses, hypotheses
from filters.geometry import compose, relative
from filters.mcl.estimates import cluster_estimate, weighted_mean
from filters.mcl.laser_models import laser_model_from_config
from filters.mcl.resampling import low_variance_sampler
from filters.navigation.planner import CostGrid, ShortestPaths, propagate_any, thin_path
from filters.navigation.pursuit import PurePursuit
from filters.navigation.shield import LaserShield, denoised_ranges
from filters.navigation.zigzag import ZigZagCalibrator, ZigZagConfig
from filters.raycast import RangeTable

if TYPE_CHECKING:
    import gymnasium as gym

    from filters.robot_state import RobotState


class ScriptedPolicy(Policy):
    """Common plumbing: robot state in, (v, ω) out, through the laser shield and the encoder."""

    uses_robot_state: ClassVar[bool] = True

    def __init__(self, env: gym.Env, shield: LaserShield | None = None) -> None:
        super().__init__()
        state = env.unwrapped.robot_state()
        self.encoder = CommandEncoder(env.action_space, state.commands, state.command_scale)
        self.shield = shield if shield is not None else LaserShield(radius=state.robot_radius)
        self.speed = float(state.command_scale[0])
        self.turn_rate = float(state.command_scale[1])
        self.step_s = state.step_s
        self.last_command = (0.0, 0.0)
        self._scans: list[Any] = []
        self._blocked = 0
        self._escape = 0
        self._turn_sign = 0.0
        #: Whether the shield replaced the last command (the policy's own command was unsafe).
        self.overridden = False

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.encoder.reset()
        self.last_command = (0.0, 0.0)
        self._scans = []
        self._blocked = 0
        self._escape = 0
        self._turn_sign = 0.0
        self.overridden = False

    def act(self, observation: Any, robot_state: RobotState | None = None) -> Any:
        if robot_state is None:
            raise ValueError(f"policy {self.name!r} plans on the robot's state: pass env.unwrapped.robot_state()")
        scans = self._scans = [*self._scans[-(self.SCAN_MEMORY - 1) :], robot_state.scan]
        v, w = self._escape_command(robot_state) if self._escape > 0 else self.command(observation, robot_state)
        wanted = (v, w)
        candidates = self.encoder.candidates()
        allowed = self.shield.safe(candidates, scans)
        wanted_safe = bool(self.shield.safe([[v, w]], scans)[0])
        # Blocked for a while (a person waiting for the robot to pass, a door the belief
        # misplaces): turn to the open side and drive clear of it.
        self._blocked = 0 if wanted_safe or v <= 0 else self._blocked + 1
        if self._blocked >= self.ESCAPE_AFTER:
            self._blocked = 0
            self._escape = self.ESCAPE_STEPS
        if self.STICKY_TURNS and not wanted_safe and v > 0 and not np.any(allowed & (np.abs(candidates[:, 0]) > 1e-9)):
            # Only turns in place are safe: keep turning one way until a forward command is.
            if self._turn_sign == 0.0:
                self._turn_sign = math.copysign(1.0, w) if abs(w) > 1e-6 else self.shield.open_side(robot_state.scan)
            v, w, wanted_safe = 0.0, self._turn_sign * self.turn_rate, True
        else:
            self._turn_sign = 0.0
        self.overridden = not wanted_safe or (v, w) != wanted
        action = self.encoder.encode(v, w, allowed, wanted_safe)
        self.last_command = self.encoder.command_of(action)
        return action

    #: Scans the shield looks at together; steps of blocked forward motion before escaping; its length.
    SCAN_MEMORY: ClassVar[int] = 3
    #: When the shield leaves only turns in place, turn one way (the wanted turn's side, else the
    #: open side) until a forward command is safe again — instead of the encoder's error diffusion
    #: alternating left and right on the spot, which keeps a robot facing a person for good.
    STICKY_TURNS: ClassVar[bool] = False
    ESCAPE_AFTER: ClassVar[int] = 25
    ESCAPE_STEPS: ClassVar[int] = 30

    def _escape_command(self, state: RobotState) -> tuple[float, float]:
        self._escape -= 1
        if _front_range(state, math.radians(20.0)) < 1.2 and self._escape > self.ESCAPE_STEPS // 2:
            return 0.0, self.turn_rate * self.shield.open_side(state.scan)
        return self.speed, 0.0

    def command(self, observation: Any, state: RobotState) -> tuple[float, float]:
        raise NotImplementedError

    def turn_to(self, heading_error: float) -> tuple[float, float]:
        return 0.0, math.copysign(self.turn_rate, heading_error)


# ====================================================================== laser-only baselines
class RandomWalk(ScriptedPolicy):
    """Forward until the laser shows an obstacle within ``clearance`` ahead (or a random moment,
    rate ``turn_rate_hz``); then turn in place by a random angle (45–180°), toward the more
    open side when blocked. Uses the laser only (no belief)."""

    name = "random-walk"

    def __init__(self, env: gym.Env, clearance: float = 0.7, turn_rate_hz: float = 0.08) -> None:
        super().__init__(env)
        self.clearance = clearance
        self.turn_rate_hz = turn_rate_hz
        self._turn_left = 0.0  # radians of in-place turning still to do (signed)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._turn_left = 0.0

    def command(self, observation: Any, state: RobotState) -> tuple[float, float]:
        if abs(self._turn_left) > 1e-6:
            step = math.copysign(min(abs(self._turn_left), self.turn_rate * self.step_s), self._turn_left)
            self._turn_left -= step
            return 0.0, math.copysign(self.turn_rate, step)
        blocked = _front_range(state, math.radians(35.0)) < self.clearance + self.shield.radius
        if blocked or self.rng.random() < self.turn_rate_hz * self.step_s:
            side = self.shield.open_side(state.scan) if blocked else (1.0 if self.rng.random() < 0.5 else -1.0)
            self._turn_left = side * self.rng.uniform(math.radians(45.0), math.pi)
            return self.command(observation, state)
        return self.speed, 0.0


class WallFollower(ScriptedPolicy):
    """Right-hand wall following on the laser: hold ``distance`` to the wall on the right
    (proportional on the shortest range in the right sector), turn left in place when the
    front is closer than ``front_stop``, curve right when the wall is lost."""

    name = "wall-follower"

    def __init__(self, env: gym.Env, distance: float = 0.7, front_stop: float = 0.75, gain: float = 1.5) -> None:
        super().__init__(env)
        self.distance = distance
        self.front_stop = front_stop
        self.gain = gain

    def command(self, observation: Any, state: RobotState) -> tuple[float, float]:
        if state.scan is None:
            return 0.0, 0.0
        r, a = _scan_arrays(state)
        front = _sector_min(r, a, -math.radians(25.0), math.radians(25.0))
        right = _sector_min(r, a, -math.radians(110.0), -math.radians(45.0))
        if front < self.front_stop:
            return 0.0, self.turn_rate
        if right > 2.0 * self.distance:
            return self.speed, -0.45 * self.turn_rate  # wall lost: curve right to find it again
        w = float(np.clip(self.gain * (self.distance - right), -0.6 * self.turn_rate, 0.6 * self.turn_rate))
        return self.speed, w


def _scan_arrays(state: RobotState) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    scan = state.scan
    r = denoised_ranges(scan)
    a = scan.angle_min + scan.angle_increment * np.arange(r.size)
    return r, a


def _sector_min(r: NDArray[np.float64], a: NDArray[np.float64], lo: float, hi: float) -> float:
    sel = (a >= lo) & (a <= hi)
    return float(r[sel].min()) if sel.any() else math.inf


def _front_range(state: RobotState, half_width: float) -> float:
    if state.scan is None:
        return math.inf
    r, a = _scan_arrays(state)
    return _sector_min(r, a, -half_width, half_width)


# ====================================================================== belief-driven navigation
class BeliefNavigator(ScriptedPolicy):
    """Shared by the path follower and the planner: a plan is a world path under the believed
    pose (the heaviest cluster's mean, :func:`filters.mcl.estimates.cluster_estimate`), followed
    by pure pursuit from that estimate; a jump of the estimate (another hypothesis became the
    heaviest) or a stall re-plans."""

    def __init__(self, env: gym.Env, lookahead: float = 0.45, jump_m: float = 0.6) -> None:
        super().__init__(env)
        state = env.unwrapped.robot_state()
        self.costs = CostGrid(state.grid, radius=state.robot_radius + 0.08)
        self.lookahead = lookahead
        self.jump_m = jump_m
        self.min_replan_s = 1.0
        self._pursuit: PurePursuit | None = None
        self._estimate: NDArray[np.float64] | None = None
        self._planned_at = -math.inf
        self._stall: list[NDArray[np.float64]] = []

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._pursuit = None
        self._estimate = None
        self._planned_at = -math.inf
        self._stall = []

    def believed_pose(self, state: RobotState) -> NDArray[np.float64]:
        return heaviest_cluster_pose(state)

    def needs_plan(self, state: RobotState, pose: NDArray[np.float64], every_s: float) -> bool:
        jumped = self._estimate is not None and float(np.hypot(*(pose[:2] - self._estimate[:2]))) > self.jump_m
        self._estimate = pose.copy()
        self._stall = [*self._stall[-29:], pose[:2].copy()]
        stalled = len(self._stall) == 30 and float(np.hypot(*(self._stall[-1] - self._stall[0]))) < 0.05
        if stalled:
            self._stall = []
        since = state.time - self._planned_at
        # A diffuse belief's heaviest cluster hops between hypotheses from tick to tick: re-plan on
        # a jump at most once a second, or the robot dithers on the spot.
        jumped = jumped and since >= self.min_replan_s
        return self._pursuit is None or jumped or stalled or since >= every_s or self._pursuit.done(pose)

    def follow(self, path: NDArray[np.float64], state: RobotState) -> None:
        self._planned_at = state.time
        pts = thin_path(path)
        if len(pts) < 2:
            pts = np.vstack([pts, pts]) if len(pts) else None
        self._pursuit = (
            None
            if pts is None
            else PurePursuit(pts, speed=self.speed, lookahead=self.lookahead, max_angular_speed=self.turn_rate)
        )

    def pursue(self, pose: NDArray[np.float64]) -> tuple[float, float]:
        if self._pursuit is None:
            return 0.0, self.turn_rate * 0.5
        return self._pursuit.command(pose)


class PathFollower(BeliefNavigator):
    """Drives the scenario's named path (default its first: A → B → C on the office), then back
    along it, again and again — the paper's localization runs as an agent.

    How it follows without knowing where it is: the path is given in the map frame, and the
    robot's only pose is its belief. Each plan takes the believed pose (heaviest cluster), finds
    the path point nearest to it *ahead of the progress made so far*, routes there on the map
    (Dijkstra on the clearance grid) and continues along the rest of the path; pure pursuit
    tracks that route from the believed pose. While the belief is still wrong the robot drives
    a route that is right for a hypothesis only — the laser shield keeps it off the walls — and
    when the belief jumps to another hypothesis it re-plans. (Started at A with the belief
    already there, as in ``coopmcl reproduce``, this is the paper's drive: the path in the
    odometry frame of a robot that knows its start.)
    """

    name = "path-follower"

    def __init__(self, env: gym.Env, path: str | None = None, replan_s: float = 4.0) -> None:
        super().__init__(env)
        self.plan = NamedPathRoute(env.unwrapped.robot_state(), self.costs, path, self.name)
        self.replan_s = replan_s

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.plan.reset()

    def command(self, observation: Any, state: RobotState) -> tuple[float, float]:
        pose = self.believed_pose(state)
        if self.needs_plan(state, pose, self.replan_s):
            self.follow(self.plan.route(pose), state)
        return self.pursue(pose)


def heaviest_cluster_pose(state: RobotState) -> NDArray[np.float64]:
    """The believed pose the belief navigators plan from: the heaviest cluster's mean."""
    c = state.filter_config
    return cluster_estimate(state.particles, state.weights, c.cluster_bin_xy, c.cluster_bin_theta).mean


class NamedPathRoute:
    """The path follower's route: a scenario's named path (default its first), driven there and
    back again and again, joined from wherever the believed pose is."""

    def __init__(self, state: RobotState, costs: CostGrid, path: str | None, who: str) -> None:
        if not state.paths:
            raise ValueError(f"{who}: the scenario has no named path")
        if path is not None and path not in state.paths:
            raise ValueError(f"{who}: no path {path!r}; the scenario has {sorted(state.paths)}")
        self.path = np.asarray(state.paths[path or next(iter(state.paths))], dtype=np.float64)
        self.costs = costs
        self._forward = True

    def reset(self) -> None:
        self._forward = True

    def route(self, pose: NDArray[np.float64]) -> NDArray[np.float64]:
        """From ``pose`` to the nearest path point ahead of this direction's progress (routed on
        the map), then along the rest of the path; at its end the direction turns back."""
        path = self.path if self._forward else self.path[::-1]
        dense = _densify(path, 0.2)
        d = np.hypot(*(dense[:, :2] - pose[:2]).T)
        i = int(np.argmin(d))
        if i >= len(dense) - 2:
            self._forward = not self._forward
            path = path[::-1]
            dense = _densify(path, 0.2)
            i = int(np.argmin(np.hypot(*(dense[:, :2] - pose[:2]).T)))
        tree = self.costs.dijkstra(pose[:2])
        head = tree.path_to(int(self.costs.cell_of(dense[i])[0]))
        return np.vstack([head if len(head) else pose[None, :2], dense[i + 1 :]])


def _densify(points: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    out = [points[:1]]
    for a, b in itertools.pairwise(points):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


# ====================================================================== sensor models on particles
class _Predictor:
    """The robot's sensor models on hypothetical poses: expected laser ranges (the filter's
    range table for the map), the filter's laser model's planning density
    (:meth:`~filters.mcl.laser_models.LaserModel.planning_log_density`, from the filter's own
    parameters), and camera visibility (the calibrated models' :meth:`sees`)."""

    def __init__(self, state: RobotState, beams: int) -> None:
        c = state.filter_config
        scan = state.scan
        self.range_max = float(scan.range_max) if scan is not None else 8.0
        self.table = RangeTable.for_grid(state.grid, self.range_max, c.range_table_headings)
        fov = (scan.angle_increment * (len(scan.ranges) - 1)) if scan is not None else math.pi
        start = scan.angle_min if scan is not None else -math.pi / 2
        self.angles = start + np.linspace(0.0, fov, beams)
        self.laser = laser_model_from_config(c, state.grid)
        self.tempering = min(1.0, float(c.laser_effective_beams) / beams)
        self.cameras = dict(state.cameras)
        self.p_miss = {
            cid: 1.0 - min(m.detection_probability, c.max_detection_probability) for cid, m in self.cameras.items()
        }
        self.sigma_det = {cid: max(max(m.detection_sigma), c.detection_sigma_floor) for cid, m in self.cameras.items()}

    def ranges(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.table.ranges(np.ascontiguousarray(poses, dtype=np.float64), self.angles)

    def log_density(
        self, z: NDArray[np.float64], z_exp: NDArray[np.float64], sigma: float | None = None
    ) -> NDArray[np.float64]:
        return self.laser.planning_log_density(z, z_exp, self.range_max, sigma)

    def seen(self, xy: NDArray[np.float64]) -> dict[str, NDArray[np.bool_]]:
        flat = xy.reshape(-1, 2)
        return {cid: m.sees(flat).reshape(xy.shape[:-1]) for cid, m in self.cameras.items()}


def _mode_entropy(poses: NDArray[np.float64], post: NDArray[np.float64]) -> tuple[float, float]:
    """(entropy of the equally weighted ``poses`` over their modes, mean entropy over the modes
    under each row of ``post`` (J, M)): the modes of :func:`agents.belief_modes.hypotheses` (1 m,
    45°), the particles in none of them counted as one more."""
    labels = hypotheses(poses, np.ones(len(poses)), max_modes=8, min_mass=0.0).labels
    labels = np.where(labels < 0, labels.max() + 1, labels)
    onehot = np.zeros((len(poses), int(labels.max()) + 1))
    onehot[np.arange(len(poses)), labels] = 1.0
    prior = onehot.mean(axis=0)
    mass = post @ onehot
    with np.errstate(divide="ignore", invalid="ignore"):
        h_prior = -float(np.sum(np.where(prior > 0, prior * np.log(prior), 0.0)))
        h_post = -np.sum(np.where(mass > 0, mass * np.log(mass), 0.0), axis=1)
    return h_prior, float(h_post.mean())


class EntropyGreedy(BeliefNavigator):
    """Greedy on the expected entropy of the belief (Active Markov Localization, Fox, Burgard and
    Thrun 1998), with the robot's own models only.

    The actions it weighs are the env's primitives held for a few steps, as Fox et al. weigh
    motions to a relative target: *turn in place by Δθ, then drive straight ``travel_m``*, for
    Δθ ∈ {0, ±45°, ±90°, ±135°, 180°}. It picks the one of most expected information, drives it
    (open loop, through the laser shield; a straight stretch the shield blocks ends it), and
    decides again — one step of look-ahead in the decision sense, a few seconds of motion each.

    How an action is weighed: ``samples`` particles drawn from the belief (low-variance
    resampling, seeded) each stand in turn for the truth. Under every particle the action's
    motion is simulated on the map (the straight stretch stops at a wall); the observations it
    would produce — the expected laser scans (``beams`` beams of the filter's range table) after
    the turn and at the end, and per camera whether the path enters the calibrated view (a
    positive detection near its position, or one negative report per frame in view) — are
    weighed under every particle with the filter's own models. The information gain is the
    entropy of the particles over the belief's modes (:func:`_mode_entropy`: which *place* the
    robot is at — the filter sharpens one place on its own) minus its expectation over the
    stand-ins' posteriors; from it go ``time_cost`` nats per second the action takes and
    ``collision_cost`` times the share of particles under which it would hardly move.

    The weakness of one step, by design: between symmetric hypotheses, or with one hypothesis
    left (right or confidently wrong), no action of a few seconds is expected to tell anything
    (gain below ``min_gain``). Then it explores: it drives (Dijkstra on the map from the
    heaviest hypothesis, pure pursuit) toward the nearest floor further than ``novel_m`` from
    where it has been in the last ``memory_s`` seconds, and weighs its actions again every
    ``decide_s``. That gets it out of a room and on through the building where a one-step
    greedy would dither; but it cannot know that a camera three rooms away would settle the
    question, which is why the look-ahead planner, whose targets are anywhere on the map, beats it.
    """

    name = "entropy-greedy"
    STICKY_TURNS = True

    def __init__(
        self,
        env: gym.Env,
        samples: int = 120,
        beams: int = 16,
        turns_deg: tuple[float, ...] = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0),
        travel_m: float = 1.2,
        collision_cost: float = 1.0,
        time_cost: float = 0.01,
        tolerance: float = 0.05,
        min_gain: float = 0.1,
        decide_s: float = 2.0,
        novel_m: float = 1.5,
        memory_s: float = 60.0,
    ) -> None:
        super().__init__(env)
        self.samples = samples
        self.beams = beams
        self.turns = tuple(math.radians(t) for t in turns_deg)
        self.travel_m = travel_m
        self.collision_cost = collision_cost
        self.time_cost = time_cost
        self.tolerance = tolerance
        self.min_gain = min_gain
        self.decide_s = decide_s
        self.novel_m = novel_m
        self.memory_s = memory_s
        self._predictor: _Predictor | None = None
        self._plan: list[tuple[float, float]] = []
        self._trail: list[tuple[float, NDArray[np.float64]]] = []
        self._exploring_until = -math.inf
        self._lattice = self.costs.lattice(0.5)
        self.last_gain: NDArray[np.float64] | None = None
        self.last_choice: int | None = None
        self.mode = "greedy"

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._plan = []
        self._trail = []
        self._exploring_until = -math.inf
        self.last_gain = None
        self.last_choice = None
        self.mode = "greedy"

    def info(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mode": self.mode}
        if self.last_gain is not None:
            out["max_gain"] = float(self.last_gain.max())
        return out

    def command(self, observation: Any, state: RobotState) -> tuple[float, float]:
        believed = self.believed_pose(state)
        if self._trail and float(np.hypot(*(believed[:2] - self._trail[-1][1]))) > 1.0:
            self._trail = []  # another hypothesis became the heaviest: the old trail is in another frame
            self._pursuit = None
        self._trail = [(t, xy) for t, xy in self._trail if state.time - t <= self.memory_s]
        self._trail.append((state.time, believed[:2].copy()))
        # A straight stretch the shield keeps blocking is over: decide again from here.
        if self._plan and self._plan[0][0] > 0 and self.overridden and self._blocked >= 3:
            self._plan = []
        if self._plan:
            return self._plan.pop(0)
        replan = True
        if self.mode == "explore" and self._pursuit is not None:
            replan = self.needs_plan(state, believed, 6.0)  # (once a tick: it keeps the stall history)
            if state.time < self._exploring_until and not replan:
                return self.pursue(believed)
        if self._predictor is None:
            self._predictor = _Predictor(state, self.beams)
        gain, seconds, stuck = self.evaluate(state)
        self.last_gain = gain
        if float(gain.max()) >= self.min_gain:
            self.mode = "greedy"
            net = gain - self.time_cost * seconds - self.collision_cost * stuck
            near_best = np.flatnonzero(net >= net.max() - self.tolerance)
            # ties toward turning less, then driving on
            k = int(near_best[int(np.argmin(np.abs(np.asarray(self.turns))[near_best] + stuck[near_best]))])
            self.last_choice = k
            n_turn, n_drive = self._steps(self.turns[k])
            turn = math.copysign(self.turn_rate, self.turns[k])
            self._plan = [(0.0, turn)] * n_turn + [(self.speed, 0.0)] * n_drive
            self._pursuit = None
            return self._plan.pop(0)
        # nothing to learn within one action: explore toward floor not seen lately
        self.mode = "explore"
        self._exploring_until = state.time + self.decide_s
        if replan or self._pursuit is None:
            self.follow(self._explore_path(believed), state)
        return self.pursue(believed)

    def _explore_path(self, believed: NDArray[np.float64]) -> NDArray[np.float64]:
        """Path to the nearest lattice cell further than ``novel_m`` from the recent trail."""
        tree = self.costs.dijkstra(believed[:2])
        cells = self._lattice[np.isfinite(tree.dist[self._lattice])]
        if cells.size == 0:
            return np.zeros((0, 2))
        xy = self.costs.centres_flat[cells]
        trail = np.asarray([p for _, p in self._trail], dtype=np.float64).reshape(-1, 2)[::5]
        gap = np.min(np.hypot(xy[:, None, 0] - trail[None, :, 0], xy[:, None, 1] - trail[None, :, 1]), axis=1)
        novel = (gap > self.novel_m) & (tree.dist[cells] >= 1.0)
        if not novel.any():
            novel = gap >= gap.max() - 1e-9
        pick = cells[novel][int(np.argmin(tree.dist[cells[novel]]))]
        return tree.path_to(int(pick))

    def _steps(self, turn: float) -> tuple[int, int]:
        """Steps of turning in place and of driving straight of the action turning by ``turn``."""
        drive = max(1, round(self.travel_m / (self.speed * self.step_s)))
        return round(abs(turn) / (self.turn_rate * self.step_s)), drive

    def evaluate(self, state: RobotState) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Per action of :attr:`turns`: (expected information gain (nats: the entropy of the
        sampled particles where the action leaves them, minus its expectation after the
        action's observations), its duration (s), the share of particles under which it would
        hardly move)."""
        pred = self._predictor
        idx = low_variance_sampler(state.weights / state.weights.sum(), self.rng, self.samples)
        start = state.particles[idx]
        grid = state.grid
        n_samples = 8
        d = np.arange(1, n_samples + 1) * (self.travel_m / n_samples)  # along the straight stretch
        clearance = state.robot_radius + self.shield.margin
        gain = np.empty(len(self.turns))
        seconds = np.empty(len(self.turns))
        stuck = np.empty(len(self.turns))
        for k, turn in enumerate(self.turns):
            n_turn, n_drive = self._steps(turn)
            dtheta = math.copysign(n_turn * self.turn_rate * self.step_s, turn)
            turned = start.copy()
            turned[:, 2] = wrap(start[:, 2] + dtheta)
            heading = np.stack([np.cos(turned[:, 2]), np.sin(turned[:, 2])], axis=1)
            pts = start[:, None, :2] + d[None, :, None] * heading[:, None, :]  # (S, J, 2)
            free = grid.clearance(pts) >= clearance
            first_block = np.where(free.all(axis=1), n_samples, np.argmin(free, axis=1))
            moved = np.where(first_block > 0, d[np.maximum(first_block - 1, 0)], 0.0)
            end = turned.copy()
            end[:, :2] += moved[:, None] * heading
            on_path = np.arange(n_samples)[None, :] < first_block[:, None]  # (S, J)
            # the laser after the turn (if any) and at the end, weighed under every particle
            z = pred.ranges(end)
            loglik = pred.log_density(z[:, None, :], z[None, :, :]).sum(axis=2)
            if n_turn > 0:
                zt = pred.ranges(turned)
                loglik += pred.log_density(zt[:, None, :], zt[None, :, :]).sum(axis=2)
            loglik *= pred.tempering
            frame_s = self.travel_m / n_samples / self.speed
            for cid, seen in pred.seen(pts).items():
                seen &= on_path
                frames = seen.sum(axis=1) * frame_s * 10.0  # ~10 Hz frames while in view
                any_seen = frames > 0
                where = pts[np.arange(len(start)), np.clip(seen.argmax(axis=1), 0, n_samples - 1)]
                d2 = np.sum((where[:, None, :] - where[None, :, :]) ** 2, axis=2)
                s2 = pred.sigma_det[cid] ** 2
                pos = np.logaddexp(math.log(0.95) - 0.5 * d2 / s2, math.log(0.05 * 1e-2))
                neg = frames[None, :] * math.log(pred.p_miss[cid])
                # truth seen: a positive detection at its position; truth unseen: negative reports
                loglik += np.where(any_seen[:, None], np.where(any_seen[None, :], pos, math.log(0.05 * 1e-2)), neg)
            loglik -= loglik.max(axis=1, keepdims=True)
            post = np.exp(loglik)
            post /= post.sum(axis=1, keepdims=True)
            # over the hypotheses (the belief's modes), not the filter's fine bins: what one
            # action can settle is which place the robot is at — the filter sharpens one itself
            before, after = _mode_entropy(end, post)
            gain[k] = max(0.0, float(before - after))
            seconds[k] = (n_turn + n_drive) * self.step_s
            stuck[k] = float(np.mean(moved < 0.3))
        return gain, seconds, stuck


# ====================================================================== the target-point planner
class LookAheadPlanner(BeliefNavigator):
    """Target-point planning on the belief's hypotheses (Fox, Burgard and Thrun 1998's
    target points, with the paper's cameras as the strongest evidence) — the baseline the learned
    policies are measured against, with the path follower (how the two compare:
    ``docs/agents.md``).

    Every ``replan_s`` (or when the believed pose jumps, the robot stalls or the target is
    reached):

    1. the belief's modes (:func:`agents.belief_modes.hypotheses`): up to ``modes`` hypotheses
       x_k with masses π_k; the heaviest, x_1, is the frame the robot drives in;
    2. a Dijkstra search on the clearance grid from x_1 gives every reachable target g and its
       path; a target is a *relative* motion: under hypothesis k the same motion ends at
       T_k(g) = x_k ⊕ (x_1⁻¹ ⊕ g) and follows the transformed path;
    3. for each target (a 0.5 m lattice) and each pair (truth t, hypothesis k) the planner
       predicts with the robot's models whether they will be told apart: a camera view
       entered on the way under t or under k (positive detection on one, negative on the
       other — positions differ, so even twin paths through the same view separate), a wall
       in the way under exactly one of them, and the laser's expected log-likelihood ratio at
       the target (expected scans at T_t(g) and T_k(g), the filter's beam model);
    4. the target's score is the expected entropy of the hypotheses afterwards,
       Σ_t π_t H(π · exp(−separation_t)), plus ``time_cost`` nats per second of travel and
       ``risk_cost`` times the mass of hypotheses under which its path hits a wall; the laser's
       separation counts with ``laser_weight`` (one expected scan at the target over-claims
       what a noisy, tempered filter will make of it, and the scans on the way already were
       counted where the robot stands), and targets nearer than ``min_travel_m`` are
       penalised (what the laser shows here it is showing already);
    5. the best target's path is followed by pure pursuit from x_1, through the laser shield.

    The hypotheses are the belief's modes *and* the laser's aliases of the current scan (see
    :meth:`hypotheses`): the filter's 400 particles often collapse onto the wrong one of two
    twin rooms within two seconds, and a planner that trusted them would never go and check.
    With a single hypothesis left (the belief may still be wide, or confidently wrong), the
    target is the nearest camera view — a positive detection tightens it, a negative one
    exposes a wrong belief.
    """

    name = "lookahead"

    def __init__(
        self,
        env: gym.Env,
        modes: int = 8,
        beams: int = 24,
        lattice_m: float = 0.5,
        max_travel_m: float = 14.0,
        time_cost: float = 0.015,
        risk_cost: float = 0.5,
        replan_s: float = 2.5,
        camera_separation: float = 6.0,
        wall_separation: float = 3.0,
        alias_mass: float = 0.3,
        alias_window: float = 2.5,
        laser_weight: float = 0.3,
        min_travel_m: float = 1.5,
    ) -> None:
        super().__init__(env)
        self.laser_weight = laser_weight
        self.min_travel_m = min_travel_m
        self.alias_mass = alias_mass
        self.alias_window = alias_window
        self._alias_poses: NDArray[np.float64] | None = None
        state = env.unwrapped.robot_state()
        self.modes = modes
        self.beams = beams
        self.max_travel_m = max_travel_m
        self.time_cost = time_cost
        self.risk_cost = risk_cost
        self.replan_s = replan_s
        self.camera_separation = camera_separation
        self.wall_separation = wall_separation
        self._predictor: _Predictor | None = None
        cg = self.costs
        rows, cols = cg.shape
        self._lattice = cg.lattice(lattice_m)
        # the calibrated views on the planning grid: any camera would see the marker there
        seen = np.zeros(rows * cols, dtype=bool)
        for model in state.cameras.values():
            seen |= model.sees(cg.centres_flat)
        self._view_cells = seen
        self._passable = cg.passable
        self.target: NDArray[np.float64] | None = None
        self.last_plan: dict[str, Any] = {}

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.target = None
        self.last_plan = {}

    def info(self) -> dict[str, Any]:
        return dict(self.last_plan)

    def command(self, observation: Any, state: RobotState) -> tuple[float, float]:
        pose = self.believed_pose(state)
        if self.needs_plan(state, pose, self.replan_s):
            if self._predictor is None:
                self._predictor = _Predictor(state, self.beams)
            path = self.plan(state)
            self.follow(path, state)
        return self.pursue(pose)

    # ------------------------------------------------------------------ planning
    def plan(self, state: RobotState) -> NDArray[np.float64]:
        hyp = self.hypotheses(state)
        if len(hyp.mass) == 0:
            return np.zeros((0, 2))
        x1 = hyp.poses[0]
        tree = self.costs.dijkstra(x1[:2], max_cost=self.max_travel_m)
        if len(hyp.mass) == 1:
            goal = self._nearest_view(tree)
            self.last_plan = {
                "hypotheses": 1,
                "target": None if goal is None else self.costs.centres_flat[goal].tolist(),
            }
            return tree.path_to(goal) if goal is not None else np.zeros((0, 2))
        scores, goals = self.score_targets(state, hyp, tree)
        best = int(np.argmin(scores))
        goal = int(goals[best])
        self.target = self.costs.centres_flat[goal]
        self.last_plan = {
            "hypotheses": len(hyp.mass),
            "top_mass": float(hyp.mass[0]),
            "target": self.target.tolist(),
            "score": float(scores[best]),
        }
        return tree.path_to(goal)

    def hypotheses(self, state: RobotState) -> Hypotheses:
        """The belief's modes, plus the laser's *aliases* of the current scan: poses of the map
        (a 0.3 m × 15° lattice) where the robot's beam model explains the scan about as well as
        at the best one, and which no mode of the belief covers. Why: 400 particles collapse
        within seconds onto one of the office's twin rooms, often the wrong one, and a planner
        that believed them would never look for the camera that tells the twins apart. The
        aliases share ``alias_mass`` of the plan's prior, in proportion to their likelihood."""
        hyp = hypotheses(state.particles, state.weights, max_modes=self.modes)
        if state.scan is None or self.alias_mass <= 0 or len(hyp.mass) >= self.modes:
            return hyp
        pred = self._predictor
        if self._alias_poses is None:
            cells = self.costs.centres_flat[self.costs.lattice(0.3)]
            th = np.linspace(-math.pi, math.pi, 24, endpoint=False)
            self._alias_poses = np.c_[np.repeat(cells, th.size, axis=0), np.tile(th, cells.shape[0])]
        scan = state.scan
        idx = np.round(np.linspace(0, len(scan.ranges) - 1, pred.angles.size)).astype(np.int64)
        z = np.minimum(np.asarray(scan.ranges, dtype=np.float64)[idx], pred.range_max)
        loglik = pred.tempering * pred.log_density(z[None, :], pred.ranges(self._alias_poses), sigma=0.3).sum(axis=1)
        keep = loglik >= loglik.max() - self.alias_window
        cand, w = self._alias_poses[keep], np.exp(loglik[keep] - loglik.max())
        alias = hypotheses(cand, w, max_modes=2 * self.modes, min_mass=0.0)
        near = np.hypot(*(alias.poses[:, None, :2] - hyp.poses[None, :, :2]).transpose(2, 0, 1)) <= 1.0
        near &= np.abs(wrap(alias.poses[:, None, 2] - hyp.poses[None, :, 2])) <= math.radians(45.0)
        new = ~near.any(axis=1)
        if not new.any():
            return hyp
        extra = np.flatnonzero(new)[: self.modes - len(hyp.mass)]
        share = alias.mass[extra] / alias.mass[extra].sum()
        mass = np.r_[hyp.mass / hyp.mass.sum() * (1.0 - self.alias_mass), self.alias_mass * share]
        return Hypotheses(np.vstack([hyp.poses, alias.poses[extra]]), mass, hyp.labels)

    def _nearest_view(self, tree: ShortestPaths) -> int | None:
        reach = np.flatnonzero(np.isfinite(tree.dist) & self._view_cells)
        if reach.size == 0:
            return None
        # a little inside the view (not its first cell): the path follows on through it
        d = tree.dist[reach]
        return int(reach[np.argmin(np.abs(d - (d.min() + 1.0)))])

    def outcome_weights(self, mass: NDArray[np.float64]) -> NDArray[np.float64]:
        """How likely each hypothesis is to be the truth when a target's outcome is averaged
        (step 4's π_t): the belief's own masses. A privileged bound (``train.oracle``) that
        knows which hypothesis is true overrides it."""
        return mass

    def score_targets(
        self, state: RobotState, hyp: Any, tree: ShortestPaths
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """(C,) scores of the lattice targets reachable under the heaviest hypothesis, and their cells."""
        pred = self._predictor
        cg = self.costs
        goals = self._lattice[np.isfinite(tree.dist[self._lattice])]
        if goals.size == 0:
            return np.zeros(1), np.array([tree.start])
        pi = hyp.mass / hyp.mass.sum()
        k_modes = len(pi)
        x1 = hyp.poses[0]
        # the motion to each cell, relative to x1, mapped into every hypothesis' frame
        cells = cg.centres_flat
        rel = relative(x1, np.c_[cells, np.zeros(len(cells))])  # (n, 3)
        parent = tree.parent
        arrive = np.where(parent >= 0, parent, np.arange(len(cells)))
        heading = np.arctan2(*(cells - cells[arrive]).T[::-1])  # arrival direction at each cell
        cam_any = np.zeros((k_modes, goals.size), dtype=bool)
        wall_any = np.zeros((k_modes, goals.size), dtype=bool)
        end_poses = np.zeros((k_modes, goals.size, 3))
        for k in range(k_modes):
            xy_k = compose(hyp.poses[k], rel)[:, :2]
            idx = cg.cell_of(xy_k)
            in_view = self._view_cells[idx]
            wall = ~self._passable[idx]
            cam_any[k] = propagate_any(in_view, parent, tree.order)[goals]
            wall_any[k] = propagate_any(wall, parent, tree.order)[goals]
            g_rel = np.c_[rel[goals, :2], wrap(heading[goals] - x1[2])]
            end_poses[k] = compose(hyp.poses[k], g_rel)
        z = pred.ranges(end_poses.reshape(-1, 3)).reshape(k_modes, goals.size, -1)  # (K, C, B)
        # expected log-likelihood ratio of truth t against hypothesis k at the target (≥ 0)
        own = pred.log_density(z, z).sum(axis=2)  # (K, C)
        cross = pred.log_density(z[:, None], z[None, :]).sum(axis=3)  # (t, k, C)
        sep = self.laser_weight * pred.tempering * np.maximum(own[:, None, :] - cross, 0.0)
        sep += self.camera_separation * (cam_any[:, None, :] | cam_any[None, :, :])
        sep += self.wall_separation * (wall_any[:, None, :] ^ wall_any[None, :, :])
        eye = np.eye(k_modes, dtype=bool)[:, :, None]
        sep = np.where(eye, 0.0, sep)
        logpost = np.log(pi)[None, :, None] - sep  # (t, k, C)
        logpost -= logpost.max(axis=1, keepdims=True)
        post = np.exp(logpost)
        post /= post.sum(axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            h = -np.sum(np.where(post > 0, post * np.log(post), 0.0), axis=1)  # (t, C)
        truth = self.outcome_weights(pi)
        expected = truth @ h
        travel = tree.dist[goals] / max(self.speed, 1e-6)
        risk = truth @ wall_any
        score = expected + self.time_cost * travel + self.risk_cost * risk
        # What the laser shows where the robot stands it is showing already: go somewhere.
        score = np.where(tree.dist[goals] < self.min_travel_m, score + 1.0, score)
        return score, goals


# ====================================================================== calibration
class ZigZagPolicy(ScriptedPolicy):
    """The paper's zig-zag calibration drive (:class:`filters.navigation.zigzag.ZigZagCalibrator`) for
    ``CoopMCL-Calibrate-v0``: it approaches along the scenario's first path until the camera
    being calibrated (the task's camera) detects the robot, then sweeps its view. The pose is
    the filter's weighted mean (position tracking: the belief is unimodal); ``detected`` is the
    camera's report of this step; the pairs steering later sweeps are the robot's own
    (``robot_state().task["collector"]``). Commands go through the laser shield, which keeps
    the robot off the walls of camera 1's 2 m corridor where the sweep's legs and turns run
    close to them; when the shield leaves only turns in place the robot keeps turning one way
    (:attr:`ScriptedPolicy.STICKY_TURNS`), and the driver hears that its command was replaced
    (``blocked``): a leg a person stands in is given up within about a second."""

    name = "zigzag"
    STICKY_TURNS = True

    def __init__(self, env: gym.Env, config: ZigZagConfig | None = None) -> None:
        super().__init__(env, shield=None)
        state = env.unwrapped.robot_state()
        self.config = config
        self.approach = next(iter(state.paths.values())) if state.paths else None
        self.grid = state.grid
        self.radius = state.robot_radius
        self.driver: ZigZagCalibrator | None = None
        self._collector: Any = None

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.driver = None
        self._collector = None

    def known_view(self, state: RobotState) -> NDArray[np.bool_] | None:
        """Where the camera being calibrated sees the marker, if known in advance (a floor mask
        of the map; :class:`~filters.navigation.zigzag.ZigZagCalibrator`'s ``known_view``): None, the robot
        has to find out. The privileged bound ``oracle-zigzag`` (``train.oracle``) knows it."""
        return None

    def command(self, observation: Any, state: RobotState) -> tuple[float, float]:
        camera = state.task.get("camera")
        collector = state.task.get("collector")
        if camera is None:
            raise ValueError("zigzag: the env has no camera to calibrate (use CoopMCL-Calibrate-v0)")
        if self.driver is None or collector is not self._collector:
            self._collector = collector
            self.driver = ZigZagCalibrator(
                self.grid,
                approach_path=self.approach,
                collector=collector,
                config=self.config,
                robot_radius=self.radius,
                known_view=self.known_view(state),
            )
        mean = weighted_mean(state.particles, state.weights)
        detected = camera in state.frames_now and state.detections.get(camera) is not None
        return self.driver.command(mean, detected, blocked=self.overridden)


for _policy in (RandomWalk, WallFollower, PathFollower, EntropyGreedy, LookAheadPlanner, ZigZagPolicy):
    register_policy(_policy.name, _policy)
