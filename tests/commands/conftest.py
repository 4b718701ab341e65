"""Fixtures of the command tests that other test folders share (tests/*.py helpers); each
command test may define its own `clip` instead."""
from farm_clip import assert_same_exrs, clip, single_run  # noqa: F401
from synthetic_shot import shot, shot_flows  # noqa: F401
