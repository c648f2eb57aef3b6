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


def test_one_name_per_kind_of_event():
    values = {t.value for t in EventType}
    assert all(t.value == t.name.lower() for t in EventType)
    assert {"recovery", "imu_saturated", "imu_gap", "imu_gap_cut", "wheel_samples_dropped"} <= values
    drifted = {"smoother_restart", "imu_saturation", "recovery_failed", "imu_error", "input_finding"}
    assert not drifted & values


def test_every_event_type_is_documented_in_the_run_json_schema():
    from pathlib import Path

    doc = (Path(__file__).parents[1] / "docs" / "format.md").read_text(encoding="utf-8")
    section = doc.split("## Run outputs: run.json", 1)[1]
    missing = [t.value for t in EventType if f"`{t.value}`" not in section]
    assert not missing
