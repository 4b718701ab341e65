"""Fixtures of the compositing tests (defined in tests/synthetic_shot.py, shared with tests/commands)."""
from synthetic_shot import shot, shot_flows  # noqa: F401
