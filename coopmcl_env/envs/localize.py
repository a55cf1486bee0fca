"""``CoopMCL-Localize-v0``: active global localization with environmental cameras."""

from __future__ import annotations

from typing import Any

from coopmcl_env.envs.base import CoopMCLEnv


class LocalizeEnv(CoopMCLEnv):
    """
    ## Description

    Global localization as a decision problem (Liang et al. 2010, with the active twist of Fox,
    Burgard and Thrun 1998). A differential-drive robot (a Pioneer 3-DX: 0.3 m/s, a 180° laser,
    odometry) starts at an unknown pose in an office whose map it knows. Cameras on the walls
    watch parts of the floor; the robot has calibrated them itself beforehand
    (``coopmcl_env.calibration_runs``), so its cooperative Monte Carlo Localization folds in, at
    each tick, the odometry, the laser scan, and each camera's report — a *positive* detection
    (the camera saw the marker: particles are reweighted by a Gaussian around the detected
    position) or a *negative* one (it did not: particles in the camera's unoccluded view lose
    weight). The policy chooses where the robot drives so that its belief collapses onto the
    truth as fast as possible — e.g. into a camera's view, or where the laser tells symmetric
    rooms apart.

    The range sensor is ``range_sensor``: its field of view (``fov_deg``, 180), range
    (``range_m``, 8) and rays per scan (``rays``, 181) — the laser's, by default. The world
    simulates that sensor and the robot's filter models it from the scans themselves (beam angles,
    ``range_max``) and builds its expected-range table for ``range_m``; it weighs ``laser_beams``
    (60) of the rays, which may not exceed ``rays``.

    The filter folds in a scan, or a camera's "not seen" report, only once the odometry has
    moved 5 cm or turned 0.12 rad since the last one used (``filter.update_min_distance``,
    ``filter.update_min_angle``; detections always count): ten reports a second from a robot
    that has hardly moved would make the belief over-confident in whatever the first said.

    ## Action Space

    ``action.type = "discrete"`` (default): ``Discrete(5)`` — each action is a (v, ω) command,
    as fractions of ``action.linear_speed`` (0.3 m/s) and ``action.angular_speed`` (0.8 rad/s),
    held for one step (``dt`` × ``action_repeat`` s):

    | Num | Action        | (v, ω) fraction |
    |-----|---------------|-----------------|
    | 0   | forward       | (1, 0)          |
    | 1   | forward-left  | (1, 0.5)        |
    | 2   | forward-right | (1, -0.5)       |
    | 3   | turn left     | (0, 1)          |
    | 4   | turn right    | (0, -1)         |

    (``action.actions`` changes the list, e.g. adds ``[0, 0]``, stop.)
    ``action.type = "continuous"``: ``Box(-1, 1, (2,), float32)``, (v, ω) scaled by the same
    speeds (negative v reverses). An action outside the space or a NaN raises ``ValueError``.
    With ``action.shield = true`` (default false) either command type passes each tick's command
    through the robot's laser shield on its latest scans: as it is when safe, else the same arc
    slower, else its turn alone in place.

    ``action.type = "goal"`` (``CoopMCL-Localize-Goal-v0``): ``Discrete(17)`` — each action is a
    goal relative to the robot's estimated pose, from ``action.goals`` ([heading offset °,
    distance m]): 1 m at sixteen headings 22.5° apart (0, 22.5, …, 180, −157.5, …, −22.5), and
    [360, 0], a full turn in place. The goal is fixed in the map frame from the filter's estimate
    when the step starts and driven by the robot's own controller (pure pursuit, routed on its map
    around walls, through the laser shield); the step lasts until the goal is reached (``action.goal_tolerance``), the
    shield blocks it (``action.goal_blocked_ticks``), ``action.goal_timeout_s`` passes, or the
    episode ends. ``info["goal_outcome"]`` says which ("reached", "blocked", "timeout",
    "episode_end"), ``info["goal_ticks"]`` how many ticks it took.

    ## Observation Space

    ``observation.type = "belief"`` (default): a flat ``Dict`` (SB3 ``MultiInputPolicy``):

    | Key     | Shape            | Dtype   | Min | Max | Content                                         |
    |---------|------------------|---------|-----|-----|-------------------------------------------------|
    | raster  | (K+2, S, S)      | uint8   | 0   | 255 | belief per heading sector (K = 4), map, views   |
    | summary | (14,)            | float32 | −1  | 1   | estimate, covariance, entropy, ESS, time, cmd   |
    | laser   | (32,)            | float32 | 0   | 1   | latest scan, subsampled, range / range_max      |
    | cameras | (4·max_cameras,) | float32 | 0   | 1   | model known, frame now, marker seen, recency    |

    ``raster`` (S = 64, channels-first): K heading channels of particle mass, 255·sqrt(m / max m);
    the map (255 = blocked); the floor the cameras see *as the robot's calibrated models say*.

    The summary vector:

    | Index | Observation                                     | Min | Max |
    |-------|-------------------------------------------------|-----|-----|
    | 0     | estimated x, 0..1 across the raster window      | 0   | 1   |
    | 1     | estimated y, 0..1 across the raster window      | 0   | 1   |
    | 2     | cos θ (estimate)                                | -1  | 1   |
    | 3     | sin θ (estimate)                                | -1  | 1   |
    | 4     | σx / window side                                | 0   | 1   |
    | 5     | σy / window side                                | 0   | 1   |
    | 6     | ρxy                                             | -1  | 1   |
    | 7     | σθ / π                                          | 0   | 1   |
    | 8     | entropy, 0 = one histogram bin, 1 = uniform     | 0   | 1   |
    | 9     | effective sample size / N                       | 0   | 1   |
    | 10    | elapsed time / time limit                       | 0   | 1   |
    | 11    | collided in the last step                       | 0   | 1   |
    | 12    | last v / linear_speed                           | -1  | 1   |
    | 13    | last ω / angular_speed                          | -1  | 1   |

    ``observation.type = "vector"``: summary, laser and cameras concatenated into one ``Box``.
    A robot-centred crop of the raster is :class:`coopmcl_env.wrappers.EgocentricRaster`.

    ## Rewards

    ``reward.entropy`` × (H(before) − H(after)), the drop of the belief's entropy (nats, by the
    filter's histogram estimator) over the step; minus ``reward.step_cost`` per step; minus
    ``reward.collision`` when the motion was stopped by a wall or a person; plus
    ``reward.success`` on the step that localizes. Defaults 1, 0, 1, 0. Every term is in
    ``info["reward_terms"]``.

    ## Starting State

    The robot stands at a pose drawn uniformly over the free space (clear of walls and people)
    from the env's ``np_random`` — or at ``reset(options={"pose": [x, y, θ]})`` / ``start.pose``;
    its belief is uniform over the free space and all headings (``particles`` = 400). People walk
    their routes (``world.people``); the occluding person of the paper's experiment 4.3 stands in
    camera 1's view when ``world.occluders`` is set.

    The world (start, people, sensor noise) and the filter draw from the env's ``np_random``, one
    stream. ``filter_seed`` (an integer ≥ 0; default None) gives the filter a stream of its own,
    seeded at ``reset(seed=s)`` from ``(s, filter_seed)``: two values give the same start and the
    same world with two independent draws of the filter (until the robot's paths part).

    ## Episode End

    * Termination — the robot is localized: the estimate (weighted mean) is within
      ``success.position_m`` (0.5 m) and ``success.heading_deg`` (30°) of the truth, and the
      belief is concentrated: the particles' RMS distance from their mean is at most
      ``success.spread_m`` (0.5 m). ``info["is_success"]`` is then True.
    * Truncation — ``time_limit`` (60 s of simulated time; 600 steps at the default dt) elapsed.

    ``info`` also has ``pose_error_m``, ``heading_error_deg``, ``sample_error_m`` (the paper's
    error: the weighted mean distance of all particles from the true position), ``spread_m``,
    ``entropy``, ``ess``, ``time_s``, ``collisions`` and ``collided``; with ``world.faults``
    configured (or once the robot has refused a camera report for an impossible stamp),
    ``refused_detections`` (refused reports by camera id), and with a drawn fault ``fault``;
    once the robot has refused a scan without range information (``filter.scan_health``, on by
    default: a blacked-out laser), ``refused_scans``;
    with ``filter.camera_defence``, ``quarantined_cameras``, ``gated_detections`` and
    ``recalibrated_cameras`` (:mod:`filters.mcl.camera_health`).

    ## Arguments

    ``config`` (dict) overrides :meth:`default_config` key by key (nested dicts merge); unknown
    keys are refused with the closest valid one suggested. ``render_mode`` is ``"rgb_array"``
    or ``"human"``. ``camera_models`` (not in the spec) replaces the robot's cached calibration.

    >>> import gymnasium as gym
    >>> env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"cameras": {"negative": False}})
    >>> obs, info = env.reset(seed=0)
    >>> sorted(obs)
    ['cameras', 'laser', 'raster', 'summary']

    Variants registered as data: ``CoopMCL-Localize-LaserOnly-v0`` (no cameras),
    ``-Positive-v0`` (positive detections only), ``-PositiveNegative-v0`` (both),
    ``-Occluded-v0`` (both, with the scenario's occluding person in camera 1's view),
    ``-Goal-v0`` (goal-level actions),
    ``-Depth-v0`` (a depth camera's range sensor instead of the laser: a Kinect-class camera's
    image rows read as one scan, 60° wide and 5 m deep, 64 rays of which the filter weighs 32;
    cameras as in the default), ``-Faulty-v0`` (each episode one fault of the camera network or
    the laser drawn from its seed, :mod:`coopmcl_env.world.faults`, reported in ``info["fault"]``).

    ## Version History

    * v0: initial version. Revised before any release: the Goal variant's goal table from eight
      headings of 1.5 m to sixteen of 1 m, and its observation the ``"hypotheses"`` vector.
    """

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        config = super().default_config()
        # amcl's update gate, a quarter of its values: a scan, or a camera's "not seen", from
        # where the last one was taken is no new evidence (MCLConfig.update_min_distance); how it
        # was chosen, and what amcl's own values do: docs/agents.md, "The update gate".
        config["filter"] = {"update_min_distance": 0.05, "update_min_angle": 0.12}
        return config
