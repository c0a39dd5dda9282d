"""safejax: JAX-native functional library for safe learning in multi-robot systems."""

__version__ = "0.1.0"
