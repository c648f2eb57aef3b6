"""Shared test support, in the spirit of GTSAM's ``utils/test_case.py`` and kornia's ``testing/``.

Test modules import helpers from here (``from tests.support.sequences import write_tiny_sequence``), never
from one another; fixtures built on these helpers live in ``tests/conftest.py``.
"""
