"""Contract of the typed run events (hybrid_tio.core.events)."""
import json

import pytest

from hybrid_tio.core.events import EventType, RunEvent, event


def test_round_trip_through_json_keeps_every_field():
    e = event(EventType.RELPOSE_GATED, 3.0, 3.2, "rejected", chi2=40.5)
    d = json.loads(json.dumps(e.to_dict()))
    assert d == {"type": "relpose_gated", "t_s": 3.0, "t_end_s": 3.2, "message": "rejected", "chi2": 40.5}
    assert RunEvent.from_dict(d) == RunEvent(EventType.RELPOSE_GATED, 3.0, 3.2, "rejected", {"chi2": 40.5})


def test_moment_omits_the_optional_keys():
    assert event(EventType.INIT, 0.5, stationary=True).to_dict() == {"type": "init", "t_s": 0.5, "stationary": True}


def test_type_given_as_string_is_coerced_and_unknown_type_refused():
    assert RunEvent("zupt", 1.0, 2.0).type is EventType.ZUPT
    with pytest.raises(ValueError):
        RunEvent("imu_saturation", 1.0)


@pytest.mark.parametrize("t0, t1", [(2.0, 1.0), (float("nan"), None), (0.0, float("inf"))])
def test_bad_times_are_refused(t0, t1):
    with pytest.raises(ValueError):
        RunEvent(EventType.ZUPT, t0, t1)


def test_details_cannot_shadow_reserved_keys():
    with pytest.raises(ValueError, match="reserved"):
        RunEvent(EventType.WARNING, 0.0, details={"type": "x"})


def test_events_are_frozen():
    e = event(EventType.WARNING, 0.0, message="m")
    with pytest.raises(AttributeError):
        e.t_s = 1.0  # type: ignore[misc]
