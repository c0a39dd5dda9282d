"""Environments of the dissertation's robot experiments: Ch. 4 wind fields and Zermelo boats
(functional API in ``zermelo``, a ``brax.envs.Env`` in ``brax_boat``)."""

from safejax.envs import wind, zermelo

__all__ = ["wind", "zermelo"]
