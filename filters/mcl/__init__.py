"""Cooperative Monte Carlo Localization (Liang et al. 2010, Table 1): the robot's belief.

Reads top to bottom like Probabilistic Robotics: :mod:`.motion` (sample_motion_model_odometry),
:mod:`.beam_model` (beam_range_finder_model), :mod:`.likelihood_field` (both behind one interface
in :mod:`.laser_models`), :mod:`.detection`
(positive and negative camera evidence), :mod:`.synchronisation` (late frames),
:mod:`.resampling` (low_variance_sampler, kld_sampling, augmented_mcl), :mod:`.estimates`
(mean, covariance, entropy, raster), and :mod:`.filter` (the :class:`CoopMCL` class).
"""

from filters.mcl.beam_model import BeamModelParams, beam_log_likelihoods, beam_range_finder_model
from filters.mcl.camera_interface import CameraModel
from filters.mcl.config import MCLConfig
from filters.mcl.detection import negative_detection_model, positive_detection_model
from filters.mcl.estimates import (
    ClusterEstimate,
    belief_entropy,
    belief_raster,
    cluster_estimate,
    effective_sample_size,
    sample_error,
    weighted_covariance,
    weighted_mean,
)
from filters.mcl.filter import CoopMCL, PoseEstimate, UpdateResult
from filters.mcl.likelihood_field import LikelihoodField, likelihood_field_range_finder_model
from filters.mcl.motion import decompose_odometry, sample_motion_model_odometry
from filters.mcl.resampling import augmented_mcl, kld_bound, kld_sampling, low_variance_sampler
from filters.mcl.synchronisation import OdometryHistory, poses_at_stamp

__all__ = [
    "BeamModelParams",
    "CameraModel",
    "ClusterEstimate",
    "CoopMCL",
    "LikelihoodField",
    "MCLConfig",
    "OdometryHistory",
    "PoseEstimate",
    "UpdateResult",
    "augmented_mcl",
    "beam_log_likelihoods",
    "beam_range_finder_model",
    "belief_entropy",
    "belief_raster",
    "cluster_estimate",
    "decompose_odometry",
    "effective_sample_size",
    "kld_bound",
    "kld_sampling",
    "likelihood_field_range_finder_model",
    "low_variance_sampler",
    "negative_detection_model",
    "poses_at_stamp",
    "positive_detection_model",
    "sample_error",
    "sample_motion_model_odometry",
    "weighted_covariance",
    "weighted_mean",
]
