"""Mode manager: debounce, hysteresis, PX4 warning, no automatic return, operator switch."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.modes import LOW_BATTERY, NORMAL, ModeManager, ModePolicy, ModeRequestRefused

MODES = (NORMAL, LOW_BATTERY)


def manager(**kw: float) -> ModeManager:
    return ModeManager(MODES, ModePolicy(**kw))  # type: ignore[arg-type]


def test_switches_after_the_dwell_not_before() -> None:
    m = manager(low_battery_percent=30, dwell_s=2.0, hysteresis_percent=2)
    assert m.battery(0.0, 35) is None
    assert m.battery(1.0, 29.5) is None  # below: the dwell starts at 1.0
    assert m.battery(2.9, 29.0) is None
    sw = m.battery(3.0, 29.0)
    assert sw is not None and sw.to_mode == LOW_BATTERY and sw.from_mode == NORMAL
    assert sw.crossing_t_s == 1.0 and sw.t_s == 3.0
    assert m.mode == LOW_BATTERY


def test_a_rise_above_the_hysteresis_band_restarts_the_dwell() -> None:
    m = manager(low_battery_percent=30, dwell_s=2.0, hysteresis_percent=2)
    m.battery(0.0, 29)
    assert m.battery(1.0, 31.0) is None  # inside the band: the dwell keeps running
    assert m.battery(2.0, 29) is not None
    m = manager(low_battery_percent=30, dwell_s=2.0, hysteresis_percent=2)
    m.battery(0.0, 29)
    m.battery(1.0, 32.5)  # above the band: restart
    assert m.battery(2.0, 29) is None
    assert m.battery(3.9, 29) is None
    assert m.battery(4.0, 29) is not None


def test_px4_warning_switches_at_once_and_can_be_ignored() -> None:
    assert manager().battery(0.0, 80, px4_warning=True) is not None
    assert manager(use_px4_warning=False).battery(0.0, 80, px4_warning=True) is None


def test_no_automatic_return_and_bad_samples_rejected() -> None:
    m = manager(dwell_s=0.0)
    assert m.battery(0.0, 10) is not None
    assert m.battery(1.0, 90) is None and m.mode == LOW_BATTERY
    m2 = manager(dwell_s=0.0)
    for bad in (math.nan, math.inf, -1.0, 101.0):
        assert m2.battery(0.0, bad) is None
    assert m2.mode == NORMAL
    assert m2.battery(5.0, 10) is not None
    assert m2.battery(4.0, 10) is None  # out of order


def test_operator_switch_either_way_and_unknown_mode() -> None:
    m = manager()
    sw = m.request(1.0, LOW_BATTERY, "ground link")
    assert sw is not None and "operator" in sw.reason
    assert m.request(2.0, LOW_BATTERY, "ground link") is None  # already there
    assert m.request(3.0, NORMAL, "ground link") is not None
    with pytest.raises(ValueError, match="unknown mode"):
        m.request(4.0, "turbo", "ground link")
    assert len(m.history) == 2


def test_no_remote_relaxing_while_the_battery_is_low() -> None:
    m = manager(low_battery_percent=30, dwell_s=0.0)
    m.battery(0.0, 25)
    assert m.mode == LOW_BATTERY and m.battery_low
    with pytest.raises(ModeRequestRefused, match="not allowed"):
        m.request(1.0, NORMAL, "ground link", override=True, allow_override=False)
    with pytest.raises(ModeRequestRefused, match="override: true"):
        m.request(1.0, NORMAL, "ground link", override=False, allow_override=True)
    assert m.mode == LOW_BATTERY and len(m.history) == 1
    sw = m.request(2.0, NORMAL, "ground link", override=True, allow_override=True)
    assert sw is not None and sw.override and m.mode == NORMAL
    # the automatic trigger does not undo the operator's override ...
    assert m.battery(3.0, 24) is None and m.battery(9.0, 24) is None
    # ... until the battery has read above threshold + hysteresis (a new battery)
    assert m.battery(10.0, 90) is None
    assert m.battery(11.0, 20) is not None and m.mode == LOW_BATTERY


def test_low_battery_in_the_dwell_or_by_px4_warning_also_refuses() -> None:
    m = manager(low_battery_percent=30, dwell_s=5.0)
    m.request(0.0, LOW_BATTERY, "ground link")
    m.battery(1.0, 29)  # low, the automatic dwell not yet over
    with pytest.raises(ModeRequestRefused, match="29.0 %"):
        m.request(2.0, NORMAL, "ground link")
    m2 = manager()
    m2.battery(0.0, 80, px4_warning=True)
    m2.battery(1.0, 80)  # PX4's warning stays in force
    with pytest.raises(ModeRequestRefused, match="PX4 warned"):
        m2.request(2.0, NORMAL, "ground link")
    m3 = manager()  # battery fine: the operator may switch either way
    m3.battery(0.0, 80)
    assert m3.request(1.0, LOW_BATTERY, "ground link") is not None
    assert m3.request(2.0, NORMAL, "ground link") is not None


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-4.0, 4.0), min_size=10, max_size=300),
    st.floats(0.5, 3.0),
)
def test_noisy_battery_around_the_threshold_never_flaps(noise: list[float], dwell: float) -> None:
    """A battery hovering at the threshold switches at most once, and only after a full
    dwell of low samples."""
    m = manager(low_battery_percent=30, dwell_s=dwell, hysteresis_percent=2)
    switches = []
    for k, n in enumerate(noise):
        sw = m.battery(k * 0.5, 30.0 + n)
        if sw is not None:
            switches.append(sw)
    assert len(switches) <= 1
    for sw in switches:
        assert sw.t_s - sw.crossing_t_s >= dwell
