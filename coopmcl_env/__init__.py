"""coopmcl_env: the simulated world and the Gymnasium environments of coopmcl.

Importing the package registers the environment ids (``coopmcl_env.registration``) — cheaply:
the environments and the world are imported only when an env is made.
"""

__version__ = "0.1.0"

from coopmcl_env.registration import ENV_SPECS, register_envs

register_envs()

__all__ = ["ENV_SPECS", "register_envs"]
