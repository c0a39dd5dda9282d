"""safejax: JAX-native functional library for safe learning in multi-robot systems.

``safejax.checked(fn)`` runs ``fn`` with the library's value checks active under ``jit``
(``jax.experimental.checkify``); ``safejax.checking()`` turns them on for your own ``checkify``
transformations. See ``safejax._checks`` for what is checked eagerly and how.
"""

from safejax._checks import checked, checking

__version__ = "0.1.0"

__all__ = ["checked", "checking"]
