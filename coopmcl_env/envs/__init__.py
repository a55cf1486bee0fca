"""The Gymnasium environments: :class:`LocalizeEnv` (``CoopMCL-Localize-v0``) and
:class:`CalibrateEnv` (``CoopMCL-Calibrate-v0``), on the common :class:`CoopMCLEnv`."""

from coopmcl_env.envs.base import CoopMCLEnv
from coopmcl_env.envs.calibrate import CalibrateEnv
from coopmcl_env.envs.localize import LocalizeEnv

__all__ = ["CalibrateEnv", "CoopMCLEnv", "LocalizeEnv"]
