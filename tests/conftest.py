"""Tests run in float64 unless a test asks for float32 explicitly (the library never sets this)."""

import jax

jax.config.update("jax_enable_x64", True)

import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop each test module's compiled XLA programs when it ends, so that the one process running the
    whole CI set does not hold every module's executables at once."""
    yield
    jax.clear_caches()
    gc.collect()
