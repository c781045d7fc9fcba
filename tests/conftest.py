"""Suite-wide: the tests run with one BLAS thread (``lightloop.cli.blas_threads``), as the
``lightloop`` commands do: the suite's many small dense products are faster so, and numpy's
and scipy's OpenBLAS pools do not stall each other on the 2-core CI machine."""

from __future__ import annotations

import pytest

from lightloop.cli import blas_threads


@pytest.fixture(scope="session", autouse=True)
def _one_blas_thread():
    with blas_threads(1):
        yield
