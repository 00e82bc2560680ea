"""One back-to-back suite run unchanged over every link kind in `wire.links.LINK_KINDS` (pty, TCP,
slcan over a pty, python-can virtual, each CAN kind with classic and with CAN FD row frames):
the host driver against the emulated rig in as-fast-as-possible mode, every received sample
checked against the Simulator's output for the same scene and seed. The kinds `rig mock`
offers run it as a real subprocess."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drivers import open_rig
from mock_support import host_stopped_discs, reference_rows, scene_table, served, wrapped_counts_error, write_scene
from rigcore.batch import SampleBatch
from wire import CanMapping
from wire.can_map import RATE_LSB_RAD_S
from wire.links import LINK_KINDS

ODR_HZ = 250.0
"""Low enough that 10 s of rows cross the classic CAN links (four frames a row) in seconds."""
RATES_RAD_S = (90.0, -70.0, 95.0)
"""Not the scene's initial rates, so the command matters; r w^2 stays inside the 8 g range."""
FIRST_S, SECOND_S = 4.0, 6.0
"""Two stream segments: the second must continue exactly where the first stopped."""


@pytest.fixture(scope="module")
def scene_path(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("b2b") / "scene.toml", scene_table(odr_hz=ODR_HZ))


@pytest.fixture(params=LINK_KINDS, ids=lambda kind: kind.name)
def link(request, scene_path, tmp_path):
    """(spec for open_rig, summary(), the link's INFO extra): the emulator on one link; summary()
    stops it and returns its final state and event log."""
    kind = request.param
    extra = kind.framing.info_extra() if isinstance(kind.framing, CanMapping) else {}
    with served(kind, scene_path, tmp_path, f"b2b-{request.node.name}") as (spec, summary):
        yield spec, summary, extra, _rate_tolerance(kind)


def _rate_tolerance(kind) -> float | None:
    """How close each row's disc rates come to the Simulator's: f32 on byte links, 0.01 rad/s
    steps in CAN FD rows; None for classic CAN, which holds each disc's rate for three rows."""
    if not isinstance(kind.framing, CanMapping):
        return 1e-4
    return 0.5 * RATE_LSB_RAD_S + 2e-5 if kind.framing.fd else None  # (and f32 rows on either side)


def _collect(rig, n_rows: int) -> list[SampleBatch]:
    got, n = [], 0
    for batch in rig.batches():
        got.append(batch)
        n += len(batch)
        if n >= n_rows:
            break
    return got


def test_identify_stream_every_sample_stop(link, scene_path):
    spec, summary, extra, rate_tolerance = link
    n1, n2 = int(FIRST_S * ODR_HZ), int(SECOND_S * ODR_HZ)
    with open_rig(spec) as rig:
        info = reference_rows(scene_path, 0)[1]
        assert rig.identify() == dataclasses.replace(info, extra={**info.extra, **extra})
        rig.set_disc_rates(RATES_RAD_S)
        rig.start_stream()
        first = _collect(rig, n1)
        rig.stop_stream()
        first += list(rig.batches())  # the rows sent before the rig acknowledged the stop
        rig.start_stream()
        second = _collect(rig, n2)
        rig.stop_stream()
        second += list(rig.batches())
        stats = rig.stats
    got = SampleBatch.concat(first + second)
    n = len(got)
    assert n >= n1 + n2
    assert stats.gaps == 0 and stats.duplicate_rows == 0 and stats.reboots == 0
    ref, ref_info = reference_rows(scene_path, n, RATES_RAD_S)

    np.testing.assert_array_equal(got.seq, np.arange(n))  # no row skipped or repeated across the stop
    assert np.max(np.abs(got.t_s - ref.t_s)) <= 0.5e-6
    lsb = ref_info.accel_lsb_m_s2
    assert np.max(np.abs(got.accel_m_s2 - ref.accel_m_s2)) <= 0.5 * lsb * (1 + 1e-9)
    assert np.max(wrapped_counts_error(got.angle_rad, ref.angle_rad, ref_info.encoder_cpr)) <= 0.5 + 1e-6
    assert np.ptp(ref.accel_m_s2[:, 2]) > 1e3 * lsb  # the rows really differ: the check has teeth
    if rate_tolerance is not None:
        assert np.max(np.abs(got.disc_rate_rad_s - ref.disc_rate_rad_s)) <= rate_tolerance
        assert np.ptp(ref.disc_rate_rad_s[:, 0]) > 100 * rate_tolerance  # spin-up: the rates change

    final = summary()
    assert host_stopped_discs(final), final["events"][-4:]
