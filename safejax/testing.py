"""Test helpers for code built on safejax: prove a value check in eager and checked (jit) mode.

Use with ``chex.variants``::

    class MyTest(chex.TestCase):
        @chex.variants(with_jit=True, without_jit=True)
        def test_rejects_negative_noise(self):
            f = self.variant(lambda v: gp.condition(k, X, y, noise_var=v).alpha)
            safejax.testing.assert_rejects(self.variant, f, -1.0, match="noise_var: expected")

In the ``without_jit`` variant the plain call must raise the ``ValueError`` at once; in both
variants the call under :func:`safejax.checked` (values traced, checks as ``checkify``) must
raise the same message.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import chex

from safejax._checks import checked

__all__ = ["assert_rejects"]

# chex variants whose call is a plain Python call (no jit): the eager check must fire there.
_EAGER = (None, chex.ChexVariantType.WITHOUT_JIT, chex.ChexVariantType.WITHOUT_DEVICE)


def _raises(call: Callable[[], object], match: str, mode: str) -> None:
    try:
        call()
    except ValueError as err:
        if not re.search(match, str(err)):
            raise AssertionError(
                f"{mode}: ValueError message {str(err)!r} does not match {match!r}"
            ) from err
        return
    raise AssertionError(f"{mode}: expected ValueError matching {match!r}, nothing was raised")


def assert_rejects(variant, fn: Callable, *args, match: str, **kwargs) -> None:
    """Assert that ``fn(*args, **kwargs)`` is rejected with a ``ValueError`` matching ``match``.

    Args:
      variant: ``self.variant`` of a ``chex.variants`` test (its ``type`` tells eager from
        jit), or None for a plain function (treated as eager).
      fn: the function under test (already wrapped by ``self.variant``).
      args, kwargs: the bad input.
      match: regular expression the message must contain (``re.search``).
    """
    kind = getattr(variant, "type", None)
    if kind in _EAGER:
        _raises(lambda: fn(*args, **kwargs), match, "eager")
    label = "eager" if kind is None else str(kind).lstrip("_")
    _raises(lambda: checked(fn, jit=False)(*args, **kwargs), match, f"checked {label}")
