"""The record a reproduction declares, ``EXPERIMENT = Experiment(...)``, and its chunk axes.

The protocol (what ``simulate`` / ``summarize`` receive and return) is described in
``experiments/__init__.py``; the runner reads nothing from a reproduction but this record.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal, NamedTuple

from experiments.framework.config import config_keys

MODES = ("host", "traced")


class Chunk(NamedTuple):
    """The chunk ``simulate`` computes (its key is ``fold_in(key, index)``).

    Attributes:
      index: the chunk number in ``0 .. n - 1`` (its checkpoint ``chunk_<index>``): a Python int
        in host-side mode, a traced int32 scalar in traced mode.
      at: ``{axis: position along it}`` for every axis of a :class:`Grid` (``{}`` for a plain
        count): ints, or traced int32 scalars in traced mode.
      value: ``{axis: value at that position}`` (a count axis' value is its position); host-side
        mode only, ``{}`` in traced mode (a traced position cannot index Python values).
    """

    index: Any
    at: Mapping[str, Any]
    value: Mapping[str, Any]


class Grid:
    """Declared chunk axes: ``Grid(method=lambda c: c.methods, r_w=lambda c: c.r_w)``.

    Each keyword is one axis, a function of the config returning the axis' values (a non-empty
    sequence) or their count (an int >= 1). The chunks are the product of the axes in row-major
    order (the last axis varies fastest): chunk ``i`` sits at position
    ``(i // s_a) % n_a`` on axis ``a``, where ``n_a`` is the axis' length and ``s_a`` the product
    of the lengths of the axes after it: with 2 values on ``a`` and 3 on ``b``, chunk 4 is at
    position 1 on both (``divmod(4, 3)``).

    Raises:
      ValueError: no axis, or an axis that is not a function.
    """

    __slots__ = ("axes",)

    def __init__(self, **axes: Callable[[Any], Sequence[Any] | int]):
        if not axes:
            raise ValueError("Grid: expected at least one axis, e.g. Grid(seed=lambda c: c.n)")
        for name, fn in axes.items():
            if not callable(fn):
                raise ValueError(f"Grid.{name}: expected a function of the config, got {fn!r}")
        self.axes: tuple[tuple[str, Callable[[Any], Any]], ...] = tuple(axes.items())

    def __repr__(self) -> str:
        return f"Grid({', '.join(name for name, _ in self.axes)})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Grid) and self.axes == other.axes

    def __hash__(self) -> int:
        return hash(self.axes)

    def values(self, config) -> dict[str, Sequence[Any]]:
        """``{axis: its values}`` for ``config`` (``range(n)`` for a count axis).

        Raises:
          ValueError: an axis function returned neither a non-empty sequence nor an int >= 1.
        """
        out = {}
        for name, fn in self.axes:
            v = fn(config)
            if isinstance(v, int) and not isinstance(v, bool) and v >= 1:
                out[name] = range(v)
            elif isinstance(v, Sequence) and not isinstance(v, str) and len(v) >= 1:
                out[name] = tuple(v)
            else:
                raise ValueError(
                    f"chunks: axis {name!r}: expected a non-empty sequence or an int >= 1, "
                    f"got {v!r}"
                )
        return out

    def shape(self, config) -> tuple[int, ...]:
        """The axes' lengths ``(n_1, ..., n_d)``; there are ``prod(shape)`` chunks."""
        return tuple(len(v) for v in self.values(config).values())

    def decode(self, config, index, with_values: bool = True) -> Chunk:
        """The :class:`Chunk` of flat index ``index`` (an int, or a traced int32 scalar: only
        ``//`` and ``%`` are applied to it; then pass ``with_values=False``).

        Raises:
          ValueError: an int ``index`` outside ``0 .. prod(shape) - 1``.
        """
        values = self.values(config)
        stride = math.prod(len(v) for v in values.values())
        if isinstance(index, int) and not 0 <= index < stride:
            raise ValueError(f"chunk: expected an index in 0..{stride - 1}, got {index}")
        at = {}
        for name, v in values.items():
            stride //= len(v)
            at[name] = index // stride % len(v)
        value = {name: values[name][at[name]] for name in values} if with_values else {}
        return Chunk(index, at, value)


@dataclasses.dataclass(frozen=True)
class Experiment:
    """What the runner needs of a reproduction; its package sets, e.g.::

        EXPERIMENT = Experiment(
            Config,
            simulate,
            summarize,
            description="Seed 2 A.4.3: toy path, Algorithm 1 vs bisection grid",
            chunks=lambda config: config.n_seeds,
        )

    The first three fields are passed by position, the others by keyword.

    Attributes:
      config_cls: the frozen ``Config`` dataclass (hashable: static under jit).
      simulate: ``simulate(config, key, chunk: Chunk, traced) -> pytree of arrays``, one chunk.
      summarize: ``summarize(config, outputs, extras) -> experiments.Results``, once at the end.
      description: one line shown by ``python -m experiments list`` and ``show`` (keyword, as
        every field below).
      chunks: the units of checkpointed work: a :class:`Grid` of named axes, a function
        ``config -> int`` (a plain count), or None (one chunk).
      mode: ``"host"`` (the default): ``simulate`` is ordinary Python calling jitted pieces; the
        runner vmaps it over seeds / traced sweep values without jitting it. ``"traced"``:
        ``simulate`` is pure jax and each chunk is one ``jit(vmap(simulate))``.
      traced: config keys ``simulate`` reads from its ``traced`` dict (a ``--sweep`` over one
        of them is one vmapped call); a nested config's field is dotted, ``"options.eps"``.
      nan_metrics: ``fnmatch`` patterns of metrics paths that may be nan / inf.
      measure: optional ``measure(config) -> dict`` (wall-clock timings), called after the chunks,
        outside jit; its dict is ``extras["measure"]``.

    Raises:
      ValueError: a field of the wrong kind (named in the message).
    """

    config_cls: type
    simulate: Callable[..., Any]
    summarize: Callable[..., Any]
    _: dataclasses.KW_ONLY
    description: str
    chunks: Grid | Callable[[Any], int] | None = None
    mode: Literal["host", "traced"] = "host"
    traced: tuple[str, ...] = ()
    nan_metrics: tuple[str, ...] = ()
    measure: Callable[[Any], Mapping[str, Any]] | None = None

    def __post_init__(self):
        cls = self.config_cls
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            raise ValueError(f"config_cls: expected a dataclass, got {cls!r}")
        if not cls.__dataclass_params__.frozen:
            raise ValueError(f"config_cls: {cls.__name__} must be frozen (static under jit)")
        for name in ("simulate", "summarize"):
            if not callable(getattr(self, name)):
                raise ValueError(f"{name}: expected a function, got {getattr(self, name)!r}")
        if self.measure is not None and not callable(self.measure):
            raise ValueError(f"measure: expected a function or None, got {self.measure!r}")
        if not isinstance(self.description, str) or len(self.description.splitlines()) != 1:
            raise ValueError(f"description: expected one line of text, got {self.description!r}")
        if not (self.chunks is None or isinstance(self.chunks, Grid) or callable(self.chunks)):
            raise ValueError(f"chunks: expected a Grid, a function or None, got {self.chunks!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        for name in ("traced", "nan_metrics"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise ValueError(f"{name}: expected a tuple of strings, got {value!r}")
            object.__setattr__(self, name, tuple(value))
        unknown = [k for k in self.traced if k not in config_keys(cls)]  # dotted: nested
        if unknown:
            raise ValueError(f"traced: {unknown} are not fields of {cls.__name__}")

    def num_chunks(self, config) -> int:
        """How many chunks ``config`` has (``prod`` of a Grid's shape).

        Raises:
          ValueError: a count that is not an int >= 1.
        """
        if isinstance(self.chunks, Grid):
            return math.prod(self.chunks.shape(config))
        n = 1 if self.chunks is None else self.chunks(config)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"chunks: expected an int >= 1, got {n!r}")
        return n

    def chunk(self, config, index) -> Chunk:
        """The :class:`Chunk` ``simulate`` gets for chunk ``index`` (a traced int32 scalar in
        traced mode, where ``value`` stays empty; an int in host-side mode)."""
        traced = self.mode == "traced"
        if not traced:
            index = int(index)
        if isinstance(self.chunks, Grid):
            return self.chunks.decode(config, index, with_values=not traced)
        return Chunk(index, {}, {})
