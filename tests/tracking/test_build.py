from __future__ import annotations

import pytest

from mft_propagate.errors import UsageError
from mft_propagate.estimators.registry import EstimatorOptions
from mft_propagate.tracking.build import TrackerSpec, build_tracker


def ensemble(extra: dict, members: str = "raft+classical-wide") -> TrackerSpec:
    return TrackerSpec(backend="ensemble", ensemble=members, options=EstimatorOptions(device="cpu", extra=extra))


def test_a_plain_key_reaches_only_the_members_that_have_it():
    spec = ensemble({"iterations": 6, "classical-wide.theta_rho": 0.3, "max_batch": 2})
    assert spec.member_options("raft").extra == {"iterations": 6, "max_batch": 2}
    assert spec.member_options("classical-wide").extra == {"theta_rho": 0.3}


def test_a_key_no_member_takes_is_refused_with_the_closest_name():
    with pytest.raises(UsageError, match=r"no setting 'max_sid' \(did you mean max_side\?\)"):
        build_tracker(ensemble({"max_sid": 320}, "classical+classical-wide"))


def test_a_prefixed_key_the_backend_lacks_is_refused():
    with pytest.raises(UsageError, match="the classical backend has no setting 'theta_rho'"):
        build_tracker(ensemble({"classical.theta_rho": 0.5}, "classical+classical-wide"))


def test_a_key_both_members_take_reaches_both():
    spec = ensemble({"max_side": 320}, "classical+classical-wide")
    tracker = build_tracker(spec)
    assert tracker.a.estimator.config.max_side == 320 and tracker.b.estimator.config.max_side == 320
