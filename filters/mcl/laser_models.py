"""The laser's perception models as objects behind one interface, chosen by name from the config.

:class:`LaserModel` is what :class:`~filters.mcl.filter.CoopMCL` weighs scans with (nav2 amcl's
``Laser`` with its beam and likelihood-field subclasses). A model is one subclass with a
``name`` class attribute: defining it registers it, and ``MCLConfig(laser_model=<name>)`` then
selects it (:func:`laser_model_from_config`). Each class states in ``backend`` which map-derived
structure it reads, so whoever builds the filter (the env) can supply a shared one:

=====================  ===============================  =============================================
``beam``               :class:`BeamModel`               expected-range table (ray casts on the map)
``likelihood_field``   :class:`LikelihoodFieldModel`    distance field to the map's surfaces
=====================  ===============================  =============================================

The models call the compiled kernels of :mod:`filters.mcl.beam_model` and
:mod:`filters.mcl.likelihood_field`; nothing here loops over particles or beams.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

from filters.maps import OccupancyGrid
from filters.mcl.beam_model import BeamModelParams, ExpectedRanges, beam_log_likelihoods
from filters.mcl.likelihood_field import LikelihoodField, likelihood_field_range_finder_model
from filters.raycast import RangeTable
from filters.registry import Registered, Registry

if TYPE_CHECKING:
    from filters.mcl.config import MCLConfig


class LaserBackend(enum.Enum):
    """The map-derived structure a laser model reads."""

    NONE = "none"
    """Nothing beyond the map (or the model builds what it needs itself, unshared)."""
    RANGE_TABLE = "range_table"
    """Expected ranges per pose and beam: a :class:`~filters.raycast.RangeTable` or any
    :class:`~filters.mcl.beam_model.ExpectedRanges`, handed in as ``expected_ranges``."""
    DISTANCE_FIELD = "distance_field"
    """The distance from each cell to the nearest obstacle surface (``grid.surface_distance``)."""


#: name → class of every defined :class:`LaserModel` (filled as the classes are defined).
LASER_MODELS = Registry("laser model")


class LaserModel(Registered, ABC):
    """log p(scan | pose) for many poses at once, from the filter's config and map.

    Subclasses set ``name`` (registers the class under it) and ``backend``, and implement
    :meth:`log_likelihoods`. ``expected_ranges`` is the expected-range backend the builder
    supplies to models whose ``backend`` is :attr:`LaserBackend.RANGE_TABLE` (others ignore it).
    """

    registry = LASER_MODELS
    backend: ClassVar[LaserBackend] = LaserBackend.NONE

    def __init__(
        self, config: MCLConfig, grid: OccupancyGrid, expected_ranges: ExpectedRanges | None = None
    ) -> None:
        self.config = config
        self.grid = grid
        self.expected_ranges = expected_ranges

    @abstractmethod
    def log_likelihoods(
        self, poses: NDArray[np.float64], z: NDArray[np.float64], beam_angles: NDArray[np.float64], range_max: float
    ) -> NDArray[np.float64]:
        """Tempered log p(z | pose) for each of the (N, 3) robot poses, shape (N,).

        ``z`` are the ranges of the beams used, already capped at ``range_max``; ``beam_angles``
        their angles in the robot frame. The tempering τ (``MCLConfig.laser_tempering``) and the
        laser's mounting pose come from the config."""

    def planning_log_density(
        self, z: NDArray[np.float64], z_expected: NDArray[np.float64], range_max: float, sigma: float | None = None
    ) -> NDArray[np.float64]:
        """log p of reading ``z`` where the map predicts ``z_expected`` (elementwise, broadcast),
        the simplified density planners compare predicted scans with: the Gaussian hit part
        (``z_hit``, σ = ``sigma`` or ``sigma_hit``, not renormalised) plus the random floor
        ``z_rand / range_max`` — no short-reading or max-range part, so a scan predicted at one
        pose is judged against another by how far their ranges lie apart."""
        c = self.config
        s = float(c.sigma_hit) if sigma is None else sigma
        u = (z - z_expected) / s
        hit = float(c.z_hit) * np.exp(-0.5 * u * u) / (math.sqrt(2 * math.pi) * s)
        return np.log(hit + float(c.z_rand) / range_max)


class BeamModel(LaserModel):
    """The beam model (:mod:`filters.mcl.beam_model`) on expected ranges: the backend handed in,
    or the map's :class:`~filters.raycast.RangeTable` built (and cached) at the first scan for
    that scan's ``range_max``."""

    name = "beam"
    backend = LaserBackend.RANGE_TABLE

    def log_likelihoods(
        self, poses: NDArray[np.float64], z: NDArray[np.float64], beam_angles: NDArray[np.float64], range_max: float
    ) -> NDArray[np.float64]:
        c = self.config
        params = BeamModelParams(c.z_hit, c.z_short, c.z_max, c.z_rand, c.sigma_hit, c.lambda_short,
                                 range_max, c.max_range_bin)
        return beam_log_likelihoods(self._expected_for(range_max), poses, z, beam_angles, params,
                                    c.laser_tempering, c.laser_pose, c.range_quantum)

    def _expected_for(self, range_max: float) -> ExpectedRanges:
        expected = self.expected_ranges
        if expected is None:
            expected = self.expected_ranges = RangeTable.for_grid(self.grid, range_max,
                                                                  self.config.range_table_headings)
        table_max = getattr(expected, "max_range", None)
        if table_max is not None and abs(float(table_max) - range_max) > 1e-9:
            raise ValueError(
                f"LaserScan.range_max is {range_max} m but the expected-range table was built for {table_max} m"
            )
        return expected


class LikelihoodFieldModel(LaserModel):
    """The likelihood field (:mod:`filters.mcl.likelihood_field`) on the map's surface distances,
    its log-density grid built (and shared) for the first scan's ``range_max``, and again if it
    changes. ``z_short`` has no counterpart here: it counts as hit."""

    name = "likelihood_field"
    backend = LaserBackend.DISTANCE_FIELD

    def __init__(
        self, config: MCLConfig, grid: OccupancyGrid, expected_ranges: ExpectedRanges | None = None
    ) -> None:
        super().__init__(config, grid, expected_ranges)
        self._field: LikelihoodField | None = None

    def log_likelihoods(
        self, poses: NDArray[np.float64], z: NDArray[np.float64], beam_angles: NDArray[np.float64], range_max: float
    ) -> NDArray[np.float64]:
        c = self.config
        field = self._field
        if field is None or field.max_range != range_max:
            field = self._field = LikelihoodField.for_grid(
                self.grid, c.z_hit + c.z_short, c.z_rand, c.sigma_hit, range_max, c.likelihood_field_max_distance
            )
        return likelihood_field_range_finder_model(field, poses, z, beam_angles, c.z_max, c.z_rand,
                                                   c.max_range_bin, c.laser_tempering, c.laser_pose)


def laser_model_names() -> tuple[str, ...]:
    """The registered laser models' names, sorted."""
    return tuple(sorted(LASER_MODELS))


def laser_model_class(name: str) -> type[LaserModel]:
    """The laser model class registered as ``name``; ``ValueError`` listing the registered names
    otherwise."""
    return LASER_MODELS.lookup(name, "MCLConfig.laser_model")


def laser_model_from_config(
    config: MCLConfig, grid: OccupancyGrid, expected_ranges: ExpectedRanges | None = None
) -> LaserModel:
    """The laser model ``config.laser_model`` names, for ``grid`` (``expected_ranges``: the
    expected-range backend for a model that reads one; default: it builds its own)."""
    return laser_model_class(config.laser_model)(config, grid, expected_ranges)
