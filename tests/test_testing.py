"""``safejax.testing.assert_rejects`` itself: it must fail on a function whose check does not
fire eagerly, and on one whose check fires only eagerly (so a test built on it can fail)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.gp import aggregation
from safejax.testing import assert_rejects

MEANS = jnp.array([[0.0, 1.0], [1.0, 1.0]])
BAD = jnp.array([[1.0, -0.5], [1.0, 1.0]])


def _poe_var(v):
    return aggregation.poe(MEANS, v)[1]


def _only_traced(v):
    """The library's check, reached only through a jit inside: the eager call sees no error."""
    return jax.jit(_poe_var)(v)


def _only_eager(v):
    """Raises for concrete input, passes tracers through unchecked."""
    if not isinstance(v, jax.core.Tracer) and np.any(np.asarray(v) <= 0):
        raise ValueError("variances: expected values > 0")
    return v


class Variant:
    """A stand-in for ``self.variant`` of ``chex.variants``: its type, and the wrapping it does
    (``jax.jit`` for the jit variant, nothing otherwise)."""

    def __init__(self, kind):
        self.type = kind

    def __call__(self, fn):
        return jax.jit(fn) if self.type == chex.ChexVariantType.WITH_JIT else fn


EAGER = Variant(chex.ChexVariantType.WITHOUT_JIT)
JITTED = Variant(chex.ChexVariantType.WITH_JIT)


@pytest.mark.parametrize("variant", [EAGER, JITTED], ids=["without_jit", "jit"])
def test_passes_a_function_checked_in_both_modes(variant):
    assert_rejects(variant, variant(_poe_var), BAD, match="^variances: expected values > 0")
    assert_rejects(None, _poe_var, BAD, match="^variances: expected values > 0")


@pytest.mark.parametrize("variant", [None, EAGER], ids=["plain", "without_jit"])
def test_fails_when_the_eager_call_does_not_raise(variant):
    with pytest.raises(AssertionError, match="^eager: expected ValueError"):
        assert_rejects(variant, _only_traced, BAD, match="^variances: expected values > 0")


def test_the_jit_variant_does_not_ask_for_an_eager_error():
    assert_rejects(JITTED, JITTED(_only_traced), BAD, match="^variances: expected values > 0")


def test_fails_when_only_the_eager_call_raises():
    """Under the jit variant the check must reach the traced value (checked mode)."""
    assert_rejects(EAGER, _only_eager, BAD, match="^variances: expected values > 0")
    with pytest.raises(AssertionError, match="^checked with_jit: .*nothing was raised"):
        assert_rejects(JITTED, JITTED(_only_eager), BAD, match="^variances: expected values > 0")


def test_fails_on_a_message_that_does_not_match():
    with pytest.raises(AssertionError, match="does not match"):
        assert_rejects(EAGER, _poe_var, BAD, match="^means:")
