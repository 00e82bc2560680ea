"""Frame faults through a whole session: the emulator corrupts, drops and repeats the frames it
sends (serial over a pty: `rig mock` and `rig acquire` subprocesses, COBS/CRC frames or rs-fec
ones; CAN on a python-can virtual channel, classic or CAN FD row frames, in process), `rig
acquire` records, and the log is checked against the Simulator's rows for the same scene and
seed and against the emulator's own count of what it broke.

- bit errors (1e-5 and 1e-3 per byte): no damaged row is stored (every stored row is the
  Simulator's), every row of a corrupted frame is missing, the decoder counted the rejects,
  the missing rows between the first and last stored one are `gap` events;
- dropped frames: the rows lost are exactly the rows of the dropped frames, as gap events;
- duplicated frames: every repeat is removed (by sequence number) and counted;
- a session that lost rows exits 3 and its last line counts them, with the decoder's evidence."""
from __future__ import annotations

import math

import numpy as np
import pytest

from daq.layout import LogReader
from fault_support import (  # noqa: F401 (fixtures)
    SERIAL_ODR_HZ,
    Outcome,
    can_scene,
    can_session,
    check_rows,
    decoder_counts,
    duplicate_rows,
    events,
    gap_rows,
    lost_and_said_so,
    max_gap_s,
    report,
    serial_scene,
    serial_session,
)
from mock_hw.faults import FaultConfig
from mock_support import scene_table, write_scene
from tools.link_table import corrupted_rows

pytestmark = pytest.mark.timeout(180)


def stored(log: LogReader) -> np.ndarray:
    seq = log.column("samples/seq", 0, log.n_samples)
    assert np.all(np.diff(seq) > 0)  # increasing: no row twice, none out of order
    return seq


def account(seq: np.ndarray, log: LogReader) -> tuple[int, int]:
    """(rows missing before the first stored row, rows missing between the first and the last)
    of a stream numbered from 0; the latter are all in gap events, one per jump."""
    inside = int(seq[-1] - seq[0] + 1 - len(seq))
    assert gap_rows(log) == inside
    assert len(events(log, "gap")) == int(np.count_nonzero(np.diff(seq) > 1))
    return int(seq[0]), inside


def completed(s) -> None:
    """The duration was recorded and the discs stopped: exit 0 where every row the rig sent was
    stored, else exit 3 with the loss line (more than the default --max-loss 0 was lost)."""
    assert s.summary["discs_stopped"]
    with LogReader(s.log) as log:
        stored_rows = log.n_samples
    if stored_rows < s.summary["rows_sent"]:
        lost_and_said_so(s)
    else:
        assert s.rc == 0, s.stderr


def completed_with_loss(s, *words: str) -> str:
    """The duration was recorded, the discs stopped, and the loss reported (exit 3, last line)."""
    assert s.summary["discs_stopped"]
    assert s.stdout.strip().splitlines()[0].endswith("completed: " + f"{float(words[0]):g} s recorded"), s.stdout
    return lost_and_said_so(s, *words[1:])


# --- bit errors ---------------------------------------------------------------------------------
SERIAL_BIT_ERRORS = [
    # (per byte, recorded seconds, rows per frame (batch ms), fault seed)
    (1e-5, 10.0, 10.0, 5),
    (1e-3, 3.0, 2.0, 5),
]
"""Fault seeds under which the rig's INFO reply survives the first time (which frames are hit
is reproducible per seed, docs/mock.md): the handshake is not what these cases measure."""


@pytest.mark.parametrize("ber, duration_s, batch_ms, seed", SERIAL_BIT_ERRORS)
def test_serial_bit_errors_reject_every_damaged_frame(serial_scene, tmp_path, ber, duration_s, batch_ms, seed):
    s = serial_session(serial_scene, tmp_path, ["--bit-error-rate", str(ber), "--fault-seed", str(seed),
                                                "--batch-ms", str(batch_ms)], ["--duration", str(duration_s)])
    verdict = completed_with_loss(s, duration_s, "gaps (the decoder dropped", "crc_errors")
    inj = s.summary["injected"]
    rows_per_frame = math.ceil(SERIAL_ODR_HZ * batch_ms / 1000)
    with LogReader(s.log) as log:
        n = check_rows(log, serial_scene)  # nothing damaged was stored
        seq = stored(log)
        lead, inside = account(seq, log)
        trail = s.summary["rows_sent"] - 1 - int(seq[-1])
        assert lead + inside + trail + n == s.summary["rows_sent"]
        lost = s.summary["rows_sent"] - n
        # every row of a corrupted frame is lost; an intact frame is lost only when a corrupted
        # neighbour's delimiter was hit (the two arrive as one damaged frame)
        assert (inj["sample_rows_corrupted"] <= lost
                <= inj["sample_rows_corrupted"] + rows_per_frame * inj["frames_corrupted"])
        rejects = decoder_counts(log)
        rejected = sum(rejects.values())
        assert inj["by_class"]["stream"]["frames_corrupted"] > 3 and rejected > 0
        assert set(rejects) <= {"crc_errors", "cobs_errors", "short_frames", "oversize_frames"}
        stop = events(log, "stop")[-1]
        assert stop["gaps"] == len(events(log, "gap")) and stop["lost_rows"] == inside
        assert f"LOSS: {inside} of {n + inside} rows lost" in verdict
        longest_gap_s = max_gap_s(log)
    report(Outcome(
        fault=f"bit errors {ber:g}/byte", link="serial (pty)", order=10 + int(ber > 1e-4),
        injected=f"{inj['frames_corrupted']} frames corrupted ({inj['bits_flipped']} bits flipped; "
                 f"{inj['by_class']['stream']['frames_corrupted']} of them SAMPLES)",
        detected=f"{rejected} frames rejected ({', '.join(f'{k} {v}' for k, v in sorted(rejects.items()))}); "
                 f"{stop['gaps']} gap events; 0 damaged rows stored; exit 3 (rows lost)",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=lost,
        recovery=f"next good frame (longest gap {longest_gap_s * 1e3:.1f} ms of device time)",
        extra={"wall_s": s.wall_s, "lost_before_first": lead, "lost_in_gaps": inside, "lost_after_last": trail}))


CAN_BIT_ERRORS = [(1e-5, 8.0, 1), (1e-3, 3.0, 1)]
"""(per byte, recorded seconds, fault seed): as for serial, seeds whose INFO survives."""


@pytest.mark.parametrize("ber, duration_s, seed", CAN_BIT_ERRORS)
def test_can_bit_errors_lose_exactly_the_rows_hit(can_scene, tmp_path, ber, duration_s, seed):
    """On CAN a frame with a flipped bit fails the bus CRC and is lost (docs/mock.md): the row it
    belonged to is incomplete, dropped by the decoder and recorded as a gap."""
    s = can_session(can_scene, tmp_path, FaultConfig(bit_error_rate=ber, seed=seed),
                    ["--duration", str(duration_s)], f"fault-ber-{ber:g}")
    completed_with_loss(s, duration_s, "gaps (the decoder dropped", "incomplete_rows")
    inj = s.summary["injected"]
    with LogReader(s.log) as log:
        n = check_rows(log, can_scene, can=True)
        seq = stored(log)
        lead, inside = account(seq, log)
        corrupted_rows = inj["by_class"]["stream"].get("frames_corrupted", 0)  # one row per frame hit
        assert corrupted_rows > 0
        # a row is lost when any of its four frames was hit (two hits may share a row)
        assert math.ceil(corrupted_rows / 4) <= lead + inside <= corrupted_rows
        counts = decoder_counts(log)
        assert counts.get("incomplete_rows", 0) >= inside
        stop = events(log, "stop")[-1]
        longest_gap_s = max_gap_s(log)
    report(Outcome(
        fault=f"bit errors {ber:g}/byte", link="CAN (virtual)", order=12 + int(ber > 1e-4),
        injected=f"{inj['frames_corrupted']} CAN frames corrupted, lost on the bus ({corrupted_rows} row frames)",
        detected=f"{counts.get('incomplete_rows', 0)} incomplete rows dropped; {stop['gaps']} gap events "
                 f"({inside} rows); 0 damaged rows stored; exit 3 (rows lost)",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery=f"next complete row (longest gap {longest_gap_s * 1e3:.1f} ms of device time)",
        extra={"wall_s": s.wall_s, "lost_before_first": lead, "lost_in_gaps": inside,
               "not_recorded_after_last": s.summary["rows_sent"] - 1 - int(seq[-1]),
               "note": "rows in flight after the STOP_STREAM acknowledgement are taken too"}))


NO_ESTIMATOR = ("--method", "none")
"""The link is what these sessions measure: no live estimate (at 4000 rows/s as fast as the
link goes, a live estimator would set the pace)."""


def test_serial_bit_errors_with_rs_fec_keep_nine_rows_in_ten(serial_scene, tmp_path):
    """The noisy line of the COBS/CRC case above (1e-3 per byte, here in 5 ms frames of 20 rows,
    of which about half are hit) with the rs-fec framing on both ends: one byte per 62 mended."""
    s = serial_session(serial_scene, tmp_path, ["--framing", "rs-fec", "--bit-error-rate", "1e-3", "--fault-seed", "5",
                                                "--batch-ms", "5"],
                       ["--framing", "rs-fec", "--duration", "3", *NO_ESTIMATOR])
    completed_with_loss(s, 3)
    inj = s.summary["injected"]
    with LogReader(s.log) as log:
        n = check_rows(log, serial_scene)  # nothing damaged was stored
        seq = stored(log)
        lead, inside = account(seq, log)
        counts = decoder_counts(log)
    sent = s.summary["rows_sent"]
    assert inj["by_class"]["stream"]["frames_corrupted"] > 0.3 * sent / 20  # the line is as noisy as above
    assert n >= 0.9 * sent
    assert set(counts) <= {"crc_errors", "bad_headers", "skipped_bytes", "short_frames"}
    report(Outcome(
        fault="bit errors 0.001/byte, rs-fec framing", link="serial (pty)", order=11,
        injected=f"{inj['frames_corrupted']} frames corrupted ({inj['bits_flipped']} bits flipped)",
        detected=f"{counts.get('crc_errors', 0)} frames beyond repair dropped; 0 damaged rows stored",
        samples_sent=sent, samples_stored=n, samples_lost=sent - n,
        recovery="next frame (Reed-Solomon mends one byte per 62)",
        extra={"wall_s": s.wall_s, "lost_before_first": lead, "lost_in_gaps": inside}))


def test_the_link_tables_count_of_corrupted_rows_sees_a_row_that_is_not_the_rigs(serial_scene, tmp_path):
    """scripts/link_table's `rows corrupted` is 0 for the rows the rig sent and counts nearly every
    row when compared with another seed's rows (an accel within half a count of the other seed's
    on all three discs is rare)."""
    s = serial_session(serial_scene, tmp_path, [], ["--duration", "1", *NO_ESTIMATOR])
    completed(s)
    other = write_scene(tmp_path / "other-seed.toml", scene_table(odr_hz=SERIAL_ODR_HZ, duration_s=600.0,
                                                                   start_from_rest=False, seed=12))
    with LogReader(s.log) as log:
        n = check_rows(log, serial_scene)
        assert corrupted_rows(log, serial_scene) == 0
        assert corrupted_rows(log, other) >= 0.99 * n > 0


def _fd_account(s, log) -> tuple[int, int, int]:
    """(rows lost before the first stored row, inside the stored span, after the last): a CAN FD
    frame holds whole rows, so a lost frame loses exactly its own."""
    seq = stored(log)
    lead, inside = account(seq, log)
    return lead, inside, s.summary["rows_sent"] - 1 - int(seq[-1])


@pytest.mark.parametrize("ber", [1e-5, 1e-3])
def test_can_fd_bit_errors_lose_exactly_the_rows_of_the_frames_hit(serial_scene, tmp_path, ber):
    """CAN FD at the rig's 4000 rows/s: a frame with a flipped bit fails the bus CRC and its two
    rows are lost; every other row is stored as sent."""
    s = can_session(serial_scene, tmp_path, FaultConfig(bit_error_rate=ber, seed=1), ["--duration", "3", *NO_ESTIMATOR],
                    f"fault-fd-ber-{ber:g}", fd=True)
    completed_with_loss(s, 3)
    inj = s.summary["injected"]
    with LogReader(s.log) as log:
        n = check_rows(log, serial_scene, can=True)
        lead, inside, trail = _fd_account(s, log)
    hit = inj["sample_rows_corrupted"]
    assert hit > 0 and inside <= hit <= lead + inside + trail
    assert s.summary["rows_sent"] - n == lead + inside + trail
    report(Outcome(
        fault=f"bit errors {ber:g}/byte", link="CAN FD (virtual)", order=14 + int(ber > 1e-4),
        injected=f"{inj['frames_corrupted']} CAN FD frames corrupted, lost on the bus ({hit} rows)",
        detected=f"{inside} rows in gap events; 0 damaged rows stored",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery="next frame", extra={"wall_s": s.wall_s, "lost_before_first": lead, "lost_in_gaps": inside}))


def test_can_fd_drops_are_gaps_and_duplicates_are_removed(serial_scene, tmp_path):
    s = can_session(serial_scene, tmp_path, FaultConfig(drop_rate=0.005, duplicate_rate=0.005, seed=3),
                    ["--duration", "3", *NO_ESTIMATOR], "fault-fd-dropdup", fd=True)
    completed_with_loss(s, 3)
    inj = s.summary["injected"]
    stream = inj["by_class"]["stream"]
    assert stream["frames_dropped"] > 3 and stream["frames_duplicated"] > 3
    with LogReader(s.log) as log:
        n = check_rows(log, serial_scene, can=True)
        lead, inside, trail = _fd_account(s, log)
        counts = decoder_counts(log)
    assert inside <= inj["sample_rows_dropped"] <= lead + inside + trail
    assert counts.get("duplicate_frames", 0) == stream["frames_duplicated"]  # every repeat seen and dropped
    assert "incomplete_rows" not in counts  # FD rows are whole in their frame
    report(Outcome(
        fault="dropped + duplicated frames (0.005 + 0.005/CAN FD frame)", link="CAN FD (virtual)", order=22,
        injected=f"{stream['frames_dropped']} frames dropped ({inj['sample_rows_dropped']} rows), "
                 f"{stream['frames_duplicated']} duplicated",
        detected=f"{inside} rows in gap events; {counts.get('duplicate_frames', 0)} repeated frames removed",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery="next frame", extra={"wall_s": s.wall_s}))


DROP_RATE, DUPLICATE_RATE = 0.01, 0.01


def test_serial_drops_are_gaps_and_duplicates_are_removed(serial_scene, tmp_path):
    s = serial_session(serial_scene, tmp_path, ["--drop-rate", str(DROP_RATE), "--duplicate-rate", str(DUPLICATE_RATE),
                                                "--fault-seed", "7", "--batch-ms", "10"], ["--duration", "10"])
    verdict = completed_with_loss(s, 10, "gaps")
    inj = s.summary["injected"]
    assert inj["by_class"]["stream"]["frames_dropped"] > 3 and inj["by_class"]["stream"]["frames_duplicated"] > 3
    with LogReader(s.log) as log:
        n = check_rows(log, serial_scene)
        seq = stored(log)
        lead, inside = account(seq, log)
        trail = s.summary["rows_sent"] - 1 - int(seq[-1])
        assert s.summary["rows_sent"] - n == lead + inside + trail == inj["sample_rows_dropped"]
        assert duplicate_rows(log) == inj["sample_rows_duplicated"]  # every repeat removed, counted
        assert decoder_counts(log) == {}  # nothing was damaged
        assert "decoder" not in verdict  # a dropped frame leaves no trace but the gap
        stop = events(log, "stop")[-1]
        longest_gap_s, removed = max_gap_s(log), duplicate_rows(log)
    report(Outcome(
        fault=f"dropped + duplicated frames ({DROP_RATE:g} + {DUPLICATE_RATE:g}/frame)", link="serial (pty)", order=20,
        injected=f"{inj['frames_dropped']} frames dropped ({inj['sample_rows_dropped']} rows), "
                 f"{inj['frames_duplicated']} duplicated ({inj['sample_rows_duplicated']} rows)",
        detected=f"{stop['gaps']} gap events ({inside} rows); {removed} repeated rows removed; exit 3 (rows lost)",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery=f"next frame (longest gap {longest_gap_s * 1e3:.1f} ms of device time)",
        extra={"wall_s": s.wall_s, "lost_before_first": lead, "lost_in_gaps": inside, "lost_after_last": trail}))


def test_can_drops_are_gaps_and_duplicates_are_removed(can_scene, tmp_path):
    s = can_session(can_scene, tmp_path,
                    FaultConfig(drop_rate=DROP_RATE / 4, duplicate_rate=DUPLICATE_RATE / 4, seed=3),
                    ["--duration", "3"], "fault-dropdup")
    completed_with_loss(s, 3, "gaps (the decoder dropped", "incomplete_rows")
    inj = s.summary["injected"]
    stream = inj["by_class"]["stream"]
    assert stream["frames_dropped"] > 3 and stream["frames_duplicated"] > 3
    with LogReader(s.log) as log:
        n = check_rows(log, can_scene, can=True)
        seq = stored(log)
        lead, inside = account(seq, log)
        assert math.ceil(stream["frames_dropped"] / 4) <= lead + inside <= stream["frames_dropped"]
        counts = decoder_counts(log)
        assert counts.get("duplicate_frames", 0) == stream["frames_duplicated"]  # every repeat seen and dropped
        stop = events(log, "stop")[-1]
        longest_gap_s = max_gap_s(log)
    report(Outcome(
        fault=f"dropped + duplicated frames ({DROP_RATE / 4:g} + {DUPLICATE_RATE / 4:g}/CAN frame)",
        link="CAN (virtual)",
        order=21,
        injected=f"{inj['frames_dropped']} CAN frames dropped ({stream['frames_dropped']} row frames), "
                 f"{inj['frames_duplicated']} duplicated ({stream['frames_duplicated']} row frames)",
        detected=f"{counts.get('incomplete_rows', 0)} incomplete rows dropped, "
                 f"{stop['gaps']} gap events ({inside} rows); "
                 f"{counts.get('duplicate_frames', 0)} repeated frames removed; exit 3 (rows lost)",
        samples_sent=s.summary["rows_sent"], samples_stored=n, samples_lost=s.summary["rows_sent"] - n,
        recovery=f"next complete row (longest gap {longest_gap_s * 1e3:.1f} ms of device time)",
        extra={"wall_s": s.wall_s, "lost_before_first": lead, "lost_in_gaps": inside}))
