"""Cooperative Monte Carlo Localization (Liang et al. 2010, Table 1): the robot's belief.

Reads top to bottom like Probabilistic Robotics: :mod:`.motion` (sample_motion_model_odometry),
:mod:`.beam_model` (beam_range_finder_model), :mod:`.likelihood_field` (both behind one interface
in :mod:`.laser_models`), :mod:`.detection`
(positive and negative camera evidence), :mod:`.synchronisation` (late frames),
:mod:`.resampling` (low_variance_sampler, kld_sampling, augmented_mcl), :mod:`.estimates`
(mean, covariance, entropy, raster), :mod:`.modes` (the belief's modes, its hypotheses), and
:mod:`.filter` (the :class:`CoopMCL` class).

The package exports the filter, its configuration and the types of its interface; the
algorithms are imported from their modules.
"""

from filters.mcl.camera_interface import CameraModel
from filters.mcl.config import MCLConfig
from filters.mcl.filter import CoopMCL, PoseEstimate, UpdateResult

__all__ = ["CameraModel", "CoopMCL", "MCLConfig", "PoseEstimate", "UpdateResult"]
