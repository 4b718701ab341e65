"""Fixtures of the farm tests (defined in tests/farm_clip.py, shared with tests/commands)."""
from farm_clip import assert_same_exrs, clip, single_run  # noqa: F401
