"""Environments of the dissertation's robot experiments (Ch. 4 wind fields, ...)."""

from safejax.envs import wind

__all__ = ["wind"]
