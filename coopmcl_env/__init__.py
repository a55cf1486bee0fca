"""coopmcl_env: the simulated world and (later) the Gymnasium environments of coopmcl."""

__version__ = "0.1.0"
