"""Environments of the dissertation's robot experiments: Ch. 4 wind fields and Zermelo boats."""

from safejax.envs import wind, zermelo

__all__ = ["wind", "zermelo"]
