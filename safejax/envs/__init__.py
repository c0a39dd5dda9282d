"""Environments of the dissertation's robot experiments: Ch. 4 wind fields and Zermelo boats
(functional API in ``zermelo``, a ``brax.envs.Env`` in ``brax_boat``), and Ch. 6's Frozen Lake
and Acrobot as gymnax environments (``gymnax_mdps``, over the pure functions of
``frozen_lake`` and ``acrobot``; imported on first access, as gymnax is slow to import)."""

import importlib

from safejax.envs import wind, zermelo

__all__ = ["wind", "zermelo", "gymnax_mdps"]


def __getattr__(name):
    if name == "gymnax_mdps":
        return importlib.import_module("safejax.envs.gymnax_mdps")
    raise AttributeError(f"module 'safejax.envs' has no attribute {name!r}")
