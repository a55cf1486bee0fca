"""The filter's configuration: one frozen dataclass, validated once at construction.

Every field is checked in ``__post_init__`` and a bad value raises ``ValueError`` naming the
field, so a typo cannot silently change the filter (HighwayEnv users' most common complaint).
``MCLConfig.from_dict`` refuses unknown keys and suggests the closest valid one.

Defaults follow the paper where it says something (400 particles), otherwise ROS amcl / nav2
where they are sound (α = 0.2, σ_hit = 0.2 m, λ_short = 0.1 /m, KLD ε = 0.05, δ = 0.01, bins
0.5 m × 0.5 m × 10°, α_slow = 0.001), and a normalised beam mixture otherwise (amcl's default
weights sum to 1.1; ours must sum to 1). Recovery is tuned on the office's kidnapping test
(tests/test_mcl_behaviour.py): α_fast = 0.2 (amcl 0.1), the scan proposal with its search, a cap
on the share injected per resampling and the foreground filter re-localize where uniform
injection and every beam weighed did not (the figures: ``docs/robot.md``).
"""

from __future__ import annotations

import difflib
import functools
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from filters.mcl.laser_models import laser_model_class


@dataclass(frozen=True)
class MCLConfig:
    """Parameters of :class:`filters.mcl.filter.CoopMCL`.

    Particles
        ``n_particles``: set size without KLD-sampling (the paper's 400);
        ``init_clearance``: global initialisation draws poses in free cells at least this far (m)
        from any blocked cell; ``global_init_candidates``: after ``reset_global`` the first scan
        redraws the particles from this many uniform candidates in proportion to its likelihood
        (importance-sampling start; 0: keep the uniform set).
    Motion (odometry model, variance form, Probabilistic Robotics Table 5.6)
        ``alpha1`` (rot ← rot), ``alpha2`` (rot ← trans), ``alpha3`` (trans ← trans),
        ``alpha4`` (trans ← rot).
    Laser
        ``laser_model``: the name of a registered :class:`~filters.mcl.laser_models.LaserModel`:
        ``"beam"`` (beam_range_finder_model on a ray-cast table), ``"likelihood_field"``, or one
        defined elsewhere; ``laser_beams``: beams used, subsampled evenly from the scan;
        ``scan_beams``: the length every scan must have (``None``: fixed by the first scan);
        ``z_hit``, ``z_short``, ``z_max``, ``z_rand``: mixture weights (sum 1); ``sigma_hit`` (m);
        ``lambda_short`` (1/m); ``max_range_bin``: width (m) of the uniform bin at the maximum
        range that stands for the point mass; ``laser_effective_beams``: the beams are treated as
        this many independent ones, i.e. the scan log-likelihood is multiplied by
        τ = min(1, laser_effective_beams / laser_beams) (``math.inf``: plain product);
        ``update_min_distance`` (m), ``update_min_angle`` (rad): a scan — and a camera's
        "not seen" report — is folded in only once the odometry has moved this far or turned
        this much since that source's last report used, like amcl's ``update_min_d``/
        ``update_min_a`` (0.2 m, π/6 there): reports from one pose are not independent
        evidence. Detections are always used. Default 0, 0 (every report): on the office's
        kidnapping test, amcl's values re-localized 10 of 20 within 30 s against 16 of 20 with
        every scan (the Localize envs use 0.05 m, 0.12 rad: see their docstring);
        ``laser_min_ess_fraction``: a scan's likelihood is further tempered, only as much as
        needed, so that the belief keeps at least this share of N as effective sample size —
        progressive correction against particle deprivation while the belief is spread (see
        :func:`filters.mcl.particles.adaptive_tempering`; 0 disables it);
        ``foreground_max_width`` (m), ``foreground_min_jump`` (m): beams on a *foreground blob* —
        a run of returns at most this wide, standing more than the jump in front of both
        neighbouring beams: most likely a person — are left out of every scan's weighing (see
        :mod:`filters.mcl.foreground`; width 0 keeps every beam). A walker half a metre ahead
        covers 40° of the scan with readings the beam model can only call "short", which end up
        favouring whichever pose has a wall where the person stands (on the office's kidnapping
        test, the half-turned twin of a robot waiting in a doorway);
        ``range_quantum``: spacing (m) of the table of log p(z | z*) over readings z and
        expected ranges z*, interpolated bilinearly
        (:class:`~filters.mcl.beam_model.SensorModelTable`); ``likelihood_field_max_distance``:
        distances to obstacles are capped here (m); ``laser_pose``: the laser's (x, y, θ) in the
        robot frame; ``range_table_headings``: heading bins of the expected-range table;
        ``scan_health``: a scan that carries no range information — every beam at or beyond its
        ``range_max``, or every beam at or below ``laser_range_min`` (m; the laser's minimum
        range, 0 for the simulated laser) — is refused: not weighed, and not fed to the
        recovery's likelihood averages, so the belief moves with the odometry alone until the
        laser reports again (a blacked-out or blinded laser; see :meth:`CoopMCL.begin_laser`).
        A scan with a single usable beam is weighed as usual: an empty hall legitimately reads
        almost every beam at maximum range (on by default).
    Cameras
        ``detection_epsilon``: weight of the uniform part mixed into the positive-detection
        likelihood; ``detection_sigma_floor`` (m): the positive update uses
        max(the camera's fitted σ, this) — a calibration good to a centimetre in the middle of
        the view can be off by a decimetre at its edge, and a Gaussian narrower than the
        particles' spacing weighs particles by luck; ``max_detection_probability``: the negative
        update uses min(the camera's fitted P_D, this) — a detector that never missed in a few
        hundred training frames will still miss now and then, and P_D = 1 would erase the true
        pose on one such miss; ``detection_reset_fraction``, ``detection_reset_bayes_factor``:
        sensor resetting (Lenser and Veloso 2000) for positive detections — when the belief
        predicts the detected position no better than ``detection_reset_bayes_factor`` times a
        uniform belief would (Σ wᵢ·N(r; xᵢ, σ²) < factor / free area), that share of the
        particles is redrawn from the detection (position from the Gaussian, heading uniform)
        and carries that share of the mass (0 disables it); ``negative_reset_probability``:
        the same for negative reports, through the scan-proposal recovery — a "not seen" that
        the belief gave a probability below this (it was sure the camera would see the robot)
        asks the search for poses that explain the scan, and counts against the belief and
        against the hypotheses the camera would have seen in the injection test: a belief
        collapsed onto a twin room inside a camera's view is lost on normalising alone, as every
        particle loses the same share (0 disables it); ``odometry_history``:
        seconds of odometry kept to apply late detections; ``detection_stamp_tolerance`` (s): a
        camera report stamped later than the newest odometry by more than this, or earlier than
        the odometry kept, is refused (:class:`filters.runtime.RobotRuntime` counts it): its
        camera's clock is wrong, or it comes too late to be placed;
        ``positive_outlier``: the positive update's uniform part is the camera's own fitted
        false-detection rate ε (``CalibratedCamera.false_detection_rate``, at least
        ``positive_outlier_min_epsilon``; ``detection_epsilon`` for a camera without one) spread
        over that camera's visible floor, instead of ``detection_epsilon`` over the whole free
        space; ``camera_defence``: the runtime judges each camera's reports against a
        concentrated belief (its RMS spread at most ``camera_defence_spread`` m), gates single
        inconsistent detections, quarantines a camera whose evidence of being wrong exceeds
        ``camera_defence_threshold`` nats and re-calibrates it online from
        ``camera_defence_pairs`` pairs (0: never) before re-admitting it
        (:mod:`filters.mcl.camera_health`; off by default). Why 150 pairs: pairs collected while
        driving past spread less over the image than a calibration drive's, and Tsai's fit from
        a few dozen of them is erratic; the paper's offline calibration uses 200.
    Resampling
        ``resample_threshold``: resample when N_eff < threshold · N; ``kld_sampling``,
        ``kld_min_particles``, ``kld_max_particles``, ``kld_epsilon``, ``kld_delta``,
        ``kld_bin_xy`` (m), ``kld_bin_theta`` (rad); ``recovery`` (augmented MCL),
        ``alpha_slow``, ``alpha_fast``, ``recovery_max_fraction``: the injected share of one
        resampling is min(1 − w_fast/w_slow, this) — uncapped, a belief that has just found the
        kidnapped robot again (its likelihood still below the long-term average, which decays
        over ~1/α_slow updates) would be replaced wholesale at every step and never settle;
        ``recovery_proposal``: where the injected particles come from — ``"uniform"`` over the
        free space (Thrun's Table 8.3) or ``"scan"`` (the default): from a search for poses that
        explain the scans (sensor resetting with the laser, a stand-in for Mixture MCL's dual
        proposal), drawn in proportion to the scan's likelihood, and only when the best of them
        explains the scan at least e^``recovery_min_log_ratio`` times better than the belief
        itself does (:meth:`CoopMCL._inject_from_scan`). The search (:meth:`CoopMCL._search`)
        runs only while recovery asks for particles: it keeps ``recovery_pool`` hypotheses
        (``None``: N/8, at least 16) between scans, moved with the odometry, each climbing by one
        jittered trial per scan (``recovery_jitter``: σ of x, y (m) and θ (rad)), and weighs
        ``recovery_candidates`` (``None``: N) fresh uniform free poses per scan — about
        2·pool + candidates pose evaluations per such scan. A true pose's basin is narrow
        (~0.2 m, 0.1 rad): uniform injection almost never lands in it, and one scan's worth of
        uniform candidates rarely does (what the first version of this proposal was; 14 of 20
        within 30 s). Without the ratio test, the scan proposal re-seeds the twin the belief was
        about to rule out at every scan of a recovery that w_fast/w_slow keeps asking for.
    Entropy
        ``entropy_bin_xy`` (m), ``entropy_bin_theta`` (rad): the histogram the entropy uses.
    Cluster estimate
        ``cluster_bin_xy`` (m), ``cluster_bin_theta`` (rad): the bins whose connected groups are
        the clusters of :meth:`CoopMCL.cluster_estimate` (amcl's k-d tree leaf size).
    """

    # particles
    n_particles: int = 400
    init_clearance: float = 0.0
    global_init_candidates: int = 20000
    # motion
    alpha1: float = 0.2
    alpha2: float = 0.2
    alpha3: float = 0.2
    alpha4: float = 0.2
    # laser
    laser_model: str = "beam"
    laser_beams: int = 60
    scan_beams: int | None = None
    z_hit: float = 0.8
    z_short: float = 0.05
    z_max: float = 0.05
    z_rand: float = 0.1
    sigma_hit: float = 0.2
    lambda_short: float = 0.1
    max_range_bin: float = 0.05
    laser_effective_beams: float = 10.0
    laser_min_ess_fraction: float = 0.1
    foreground_max_width: float = 0.45
    foreground_min_jump: float = 0.3
    update_min_distance: float = 0.0
    update_min_angle: float = 0.0
    range_quantum: float = 0.02
    likelihood_field_max_distance: float = 2.0
    laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    range_table_headings: int = 360
    scan_health: bool = True
    laser_range_min: float = 0.0
    # cameras
    detection_epsilon: float = 0.05
    detection_sigma_floor: float = 0.05
    max_detection_probability: float = 0.95
    detection_reset_fraction: float = 0.3
    detection_reset_bayes_factor: float = 1.0
    negative_reset_probability: float = 0.2
    odometry_history: float = 2.0
    detection_stamp_tolerance: float = 0.2
    positive_outlier: bool = False
    positive_outlier_min_epsilon: float = 0.001
    camera_defence: bool = False
    camera_defence_spread: float = 0.5
    camera_defence_threshold: float = 10.0
    camera_defence_pairs: int = 150
    # resampling
    resample_threshold: float = 0.5
    kld_sampling: bool = False
    kld_min_particles: int = 100
    kld_max_particles: int = 5000
    kld_epsilon: float = 0.05
    kld_delta: float = 0.01
    kld_bin_xy: float = 0.5
    kld_bin_theta: float = math.radians(10.0)
    recovery: bool = True
    alpha_slow: float = 0.001
    alpha_fast: float = 0.2
    recovery_max_fraction: float = 0.1
    recovery_proposal: str = "scan"
    recovery_candidates: int | None = None
    recovery_pool: int | None = None
    recovery_jitter: tuple[float, float, float] = (0.1, 0.1, 0.05)
    recovery_min_log_ratio: float = 1.0
    # entropy
    entropy_bin_xy: float = 0.25
    entropy_bin_theta: float = math.radians(15.0)
    # cluster estimate
    cluster_bin_xy: float = 0.5
    cluster_bin_theta: float = math.radians(10.0)

    def __post_init__(self) -> None:
        """Check every field (a ``ValueError`` names the field, the rule and the value) and store
        counts as ints and triples as tuples of floats."""
        laser_model_class(self.laser_model)  # refuses a name no laser model is registered under
        for check, names in _FIELD_CHECKS:
            for name in names:
                check(self, name)
        _positive_or_infinite(self, "laser_effective_beams")
        _finite_triple(self, "laser_pose", "a finite (x, y, theta)", minimum=-math.inf)
        _finite_triple(self, "recovery_jitter", "three finite numbers >= 0 (m, m, rad)", minimum=0.0)
        _one_of(self, "recovery_proposal", ("scan", "uniform"))
        self._check_consistency()

    def _check_consistency(self) -> None:
        """The rules that tie fields together or need more than a range; the fields' types are checked by now."""
        total = self.z_hit + self.z_short + self.z_max + self.z_rand
        if abs(total - 1.0) > 1e-6:
            raise ValueError(
                f"MCLConfig.z_hit + z_short + z_max + z_rand must sum to 1 (a normalised mixture), got {total:.6g}"
            )
        if self.detection_epsilon <= 0.0:
            raise ValueError("MCLConfig.detection_epsilon must be > 0, so that one false detection cannot annihilate "
                             f"the belief; got {self.detection_epsilon!r}")
        if 0 < self.camera_defence_pairs < 5:
            raise ValueError(f"MCLConfig.camera_defence_pairs must be 0 (no re-calibration) or >= 5 (Tsai's "
                             f"coplanar minimum), got {self.camera_defence_pairs!r}")
        if self.kld_max_particles < self.kld_min_particles:
            raise ValueError(
                f"MCLConfig.kld_max_particles ({self.kld_max_particles}) must be >= kld_min_particles "
                f"({self.kld_min_particles})"
            )
        if self.recovery and self.alpha_fast <= self.alpha_slow:
            raise ValueError(
                f"MCLConfig.alpha_fast ({self.alpha_fast}) must exceed alpha_slow ({self.alpha_slow}) for recovery"
            )

    @property
    def laser_tempering(self) -> float:
        """The exponent τ on the product of the beam likelihoods (see the class docstring)."""
        return min(1.0, self.laser_effective_beams / self.laser_beams)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> MCLConfig:
        """Build from a plain dict (e.g. an env's ``config["filter"]``); unknown keys are refused."""
        known = {f.name for f in fields(cls)}
        for key in values:
            if key not in known:
                close = difflib.get_close_matches(key, sorted(known), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ValueError(f"MCLConfig: unknown field {key!r}{hint}")
        return cls(**values)


def _is_finite_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(float(value))


def _number(
    cfg: MCLConfig, name: str, minimum: float, maximum: float = math.inf, strict: bool = False,
    open_above: bool = False,
) -> None:
    """A finite real above ``minimum`` (``strict``: excluded) and below ``maximum`` (``open_above``: excluded)."""
    value = getattr(cfg, name)
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = float(value)
    low_ok = _is_finite_number(value) and (value > minimum if strict else value >= minimum)
    if not (low_ok and (value < maximum if open_above else value <= maximum)):
        bound = f"> {minimum}" if strict else f">= {minimum}"
        upper = f" and {'<' if open_above else '<='} {maximum}" if math.isfinite(maximum) else ""
        raise ValueError(f"MCLConfig.{name} must be a finite number {bound}{upper}, got {value!r}")


def _integer(cfg: MCLConfig, name: str, minimum: int) -> None:
    """An integer (not a bool) at least ``minimum``, stored as a Python int."""
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"MCLConfig.{name} must be an integer >= {minimum}, got {value!r}")
    object.__setattr__(cfg, name, int(value))


def _optional_positive_integer(cfg: MCLConfig, name: str) -> None:
    """``None`` (the filter picks the value) or an integer >= 1."""
    if getattr(cfg, name) is not None:
        _integer(cfg, name, minimum=1)


def _boolean(cfg: MCLConfig, name: str) -> None:
    value = getattr(cfg, name)
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"MCLConfig.{name} must be True or False, got {value!r}")


def _positive_or_infinite(cfg: MCLConfig, name: str) -> None:
    """A real > 0, where ``math.inf`` is allowed (it switches the feature off)."""
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(value) or value <= 0:
        raise ValueError(f"MCLConfig.{name} must be a positive number or inf, got {value!r}")


def _finite_triple(cfg: MCLConfig, name: str, expected: str, minimum: float) -> None:
    """Three finite numbers, each >= ``minimum``, stored as a tuple of floats."""
    value = getattr(cfg, name)
    if not (isinstance(value, (tuple, list)) and len(value) == 3
            and all(_is_finite_number(v) and v >= minimum for v in value)):
        raise ValueError(f"MCLConfig.{name} must be {expected}, got {value!r}")
    object.__setattr__(cfg, name, tuple(float(v) for v in value))


def _one_of(cfg: MCLConfig, name: str, choices: tuple[str, ...]) -> None:
    value = getattr(cfg, name)
    if value not in choices:
        raise ValueError(f"MCLConfig.{name} must be {' or '.join(repr(c) for c in choices)}, got {value!r}")


# Fields that share a rule, checked in this order by ``MCLConfig.__post_init__``; the fields with a rule
# of their own (laser_model, laser_effective_beams, laser_pose, recovery_jitter, recovery_proposal) and
# the rules across fields follow it there.
_FIELD_CHECKS: tuple[tuple[Callable[[MCLConfig, str], None], tuple[str, ...]], ...] = (
    (functools.partial(_integer, minimum=1),
     ("n_particles", "laser_beams", "kld_min_particles", "kld_max_particles")),
    (functools.partial(_integer, minimum=0), ("global_init_candidates", "camera_defence_pairs")),
    (functools.partial(_integer, minimum=4), ("range_table_headings",)),
    (_optional_positive_integer, ("scan_beams", "recovery_candidates", "recovery_pool")),
    (_boolean, ("kld_sampling", "recovery", "positive_outlier", "camera_defence", "scan_health")),
    (functools.partial(_number, minimum=0.0),  # finite and >= 0
     ("init_clearance", "alpha1", "alpha2", "alpha3", "alpha4", "foreground_max_width", "update_min_distance",
      "update_min_angle", "detection_sigma_floor", "detection_reset_bayes_factor", "recovery_min_log_ratio",
      "detection_stamp_tolerance", "laser_range_min")),
    (functools.partial(_number, minimum=0.0, strict=True),  # finite and > 0
     ("sigma_hit", "lambda_short", "max_range_bin", "range_quantum", "likelihood_field_max_distance",
      "foreground_min_jump", "odometry_history", "kld_epsilon", "kld_bin_xy", "kld_bin_theta", "entropy_bin_xy",
      "entropy_bin_theta", "cluster_bin_xy", "cluster_bin_theta", "camera_defence_spread",
      "camera_defence_threshold")),
    (functools.partial(_number, minimum=0.0, maximum=1.0),  # in [0, 1]
     ("z_hit", "z_short", "z_max", "z_rand", "laser_min_ess_fraction", "detection_epsilon",
      "max_detection_probability", "detection_reset_fraction", "negative_reset_probability", "resample_threshold",
      "recovery_max_fraction")),
    (functools.partial(_number, minimum=0.0, maximum=1.0, strict=True),  # (0, 1]
     ("alpha_slow", "alpha_fast", "positive_outlier_min_epsilon")),
    (functools.partial(_number, minimum=0.0, maximum=1.0, strict=True, open_above=True), ("kld_delta",)),  # (0, 1)
)
