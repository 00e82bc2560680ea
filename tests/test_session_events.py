"""The driver's events are the session's: a scripted rig whose stream has a gap, a reboot, a
watchdog stop and a fault latched from before the link gives one event of each in the log, with
the details of docs/acquisition.md ("Events"), and the session ends as a rig fault (exit 1); a
latched fault alone is logged and the session completes (exit 0)."""
from __future__ import annotations

import math

import pytest

from daq.layout import LogReader
from daq.session import Session, StopRequest
from daq.session.display import StatusDisplay
from daq.session.options import SessionSettings
from drivers.testing import PtyPeer, ack, info_reply
from test_driver_serial import CLOSE, DT_US, RIG, rows
from wire import Fault, Hello, SetSpeed, StartStream, State, Status, StopStream

SPEEDS = (100.0, -50.0, 25.0)
"""The rates of the scripted rows (`rows`): the discs are at speed from the first row."""
LATCHED = Status(State.FAULT, Fault.WATCHDOG, (0.0, 0.0, 0.0), "host link closed")
WATCHDOG = Status(State.FAULT, Fault.WATCHDOG, (0.0, 0.0, 0.0), "watchdog: no host frame for 500 ms")


def _details(event: dict) -> dict:
    return {k: v for k, v in event.items() if k not in ("t_s", "host_time_s", "kind")}


def test_each_driver_event_is_logged_once_with_its_details(tmp_path):
    script = [
        (Hello(), [LATCHED, info_reply(RIG)]),
        (SetSpeed(SPEEDS), [ack()]),
        (StartStream(), [ack(),
                         rows(0, 10, 0),
                         rows(20, 10, 20 * DT_US),  # rows 10..19 lost
                         rows(0, 5, 40),            # counters restarted: a reboot
                         WATCHDOG]),
        *CLOSE,
    ]
    out = tmp_path / "run.h5"
    with PtyPeer(script) as peer:
        s = SessionSettings(link=peer.path, disc_rates_rad_s=SPEEDS, duration_s=10.0, output=out)
        outcome = Session(s, display=StatusDisplay(s.duration_s, "off"), stop=StopRequest()).run()
        peer.check()
    assert (outcome.status, outcome.exit_code) == ("rig_fault", 1)
    assert (outcome.samples, outcome.gaps, outcome.lost_rows) == (25, 1, 10)
    with LogReader(out) as log:
        events = log.events()
        assert log.complete and list(log.segments()) == [0] * 20 + [1] * 5
    kinds = [e["kind"] for e in events]
    for kind in ("gap", "reboot", "watchdog", "latched_fault"):
        assert kinds.count(kind) == 1, kinds
    assert "fault" not in kinds and "duplicate" not in kinds
    found = {e["kind"]: e for e in events}
    gap, reboot = found["gap"], found["reboot"]
    assert gap["t_s"] == pytest.approx(20 * DT_US / 1e6, abs=1e-12)
    assert _details(gap) == {"from_seq": 10, "missing": 10, "after_t_s": pytest.approx(9 * DT_US / 1e6, abs=1e-12),
                             "segment": 0}
    assert reboot["t_s"] == pytest.approx(40 / 1e6, abs=1e-12)
    assert _details(reboot) == {"segment": 1, "last_seq": 29, "first_seq": 0}
    assert _details(found["watchdog"]) == {"message": "WATCHDOG: watchdog: no host frame for 500 ms",
                                           "source": "driver"}
    assert _details(found["latched_fault"]) == {"message": "WATCHDOG: host link closed", "source": "driver"}
    assert math.isnan(found["watchdog"]["t_s"]) and math.isnan(found["latched_fault"]["t_s"])
    assert kinds.index("stream_start") < kinds.index("gap") < kinds.index("reboot")
    stop = events[-1]
    assert (stop["kind"], stop["outcome"], stop["exit_status"], stop["gaps"], stop["lost_rows"]) == \
        ("stop", "rig_fault", 1, 1, 10)


def test_a_fault_latched_from_before_the_link_is_logged_and_the_session_completes(tmp_path):
    script = [
        (Hello(), [LATCHED, info_reply(RIG)]),
        (SetSpeed(SPEEDS), [ack()]),
        (StartStream(), [ack(), rows(0, 40, 0)]),
        (StopStream(), [ack()]),
        *CLOSE,
    ]
    out = tmp_path / "run.h5"
    with PtyPeer(script) as peer:
        s = SessionSettings(link=peer.path, disc_rates_rad_s=SPEEDS, duration_s=5e-3, output=out)
        outcome = Session(s, display=StatusDisplay(s.duration_s, "off"), stop=StopRequest()).run()
        peer.check()
    assert (outcome.status, outcome.exit_code, outcome.samples, outcome.gaps) == ("completed", 0, 40, 0)
    with LogReader(out) as log:
        events = log.events()
    latched = [_details(e) for e in events if e["kind"] == "latched_fault"]
    assert latched == [{"message": "WATCHDOG: host link closed", "source": "driver"}]
    assert not {"watchdog", "fault", "gap", "reboot"} & {e["kind"] for e in events}
