"""SampleAssembler: unwrapping of sequence and clock, gaps, duplicates, reboots."""
import math

import numpy as np
from hypothesis import given, strategies as st

from drivers.stream import SampleAssembler
from rigcore.events import SeqJump
from rigcore.riginfo import RigInfo
from wire import Samples

RIG = RigInfo(accel_lsb_m_s2=0.5, encoder_cpr=8)
WRAP = 2**32


def msg(first_seq, t_us, boot=0):
    """Rows whose readings are a function of their sequence number (and of the rig's boot), as a
    repeated frame repeats them."""
    t_us = np.asarray(t_us, dtype=np.int64)
    n = len(t_us)
    row = (first_seq + np.arange(n))[:, None] * 3 + np.arange(3)
    acc = row % 1000 - 4 + 1000 * boot
    return Samples.build(first_seq % WRAP, t_us % WRAP, acc, row % 8, np.zeros((n, 3)))


def test_scaling_of_a_batch():
    batch, anomalies = SampleAssembler(RIG).push(msg(0, [10, 20]))
    assert anomalies == []
    np.testing.assert_array_equal(batch.accel_m_s2, [[-2.0, -1.5, -1.0], [-0.5, 0.0, 0.5]])
    np.testing.assert_allclose(batch.angle_rad, np.array([[0, 1, 2], [3, 4, 5]]) * 2 * math.pi / 8)
    np.testing.assert_array_equal(batch.t_s, [10e-6, 20e-6])


@given(st.integers(0, WRAP - 1), st.integers(0, WRAP - 1), st.lists(st.integers(1, 5), min_size=1, max_size=20))
def test_sequence_and_clock_unwrap_across_2_pow_32(seq0, t0, sizes):
    """Any start of both counters, any batch sizes: seq and time increase by exactly one row each row."""
    asm = SampleAssembler(RIG)
    seqs, times = [], []
    k = 0
    for n in sizes:
        b, anomalies = asm.push(msg(seq0 + k, t0 + 1000 * np.arange(k, k + n)))
        assert anomalies == []
        seqs.append(b.seq)
        times.append(b.t_s)
        k += n
    np.testing.assert_array_equal(np.concatenate(seqs), seq0 + np.arange(k))
    np.testing.assert_allclose(np.concatenate(times), (t0 + 1000 * np.arange(k)) * 1e-6, rtol=0, atol=1e-9)


def test_gap_counts_the_lost_rows_and_time_keeps_running():
    asm = SampleAssembler(RIG)
    asm.push(msg(2**32 - 2, [0, 250]))
    b, (gap,) = asm.push(msg(5, [250 * 7, 250 * 8]))  # seq 2**32 .. 2**32 + 4 lost
    assert (gap.kind, gap.rows) == ("gap", 5)
    np.testing.assert_array_equal(b.seq, [2**32 + 5, 2**32 + 6])
    np.testing.assert_allclose(b.t_s, [250 * 7e-6, 250 * 8e-6])


def test_gap_longer_than_a_clock_wrap_is_resolved_by_the_host_clock():
    asm = SampleAssembler(RIG)
    asm.push(msg(0, [100]), host_time_s=1000.0)
    gap_us = 3 * WRAP + 5000  # 3.6 hours
    b, _ = asm.push(msg(10, [100 + gap_us]), host_time_s=1000.0 + gap_us * 1e-6 + 0.3)
    assert b.t_s[0] == (100 + gap_us) / 1e6


def test_new_segment_jump_is_not_a_gap():
    asm = SampleAssembler(RIG)
    asm.push(msg(0, [0, 1]))
    asm.new_segment()
    b, anomalies = asm.push(msg(500, [1000, 1001]))
    assert anomalies == [] and b.seq[0] == 500


def test_repeated_rows_are_dropped_partial_overlap_kept():
    asm = SampleAssembler(RIG)
    asm.push(msg(0, [0, 1, 2, 3]))
    b, anomalies = asm.push(msg(0, [0, 1, 2, 3]))
    assert b is None and [(a.kind, a.rows) for a in anomalies] == [("duplicate", 4)]
    b, anomalies = asm.push(msg(2, [2, 3, 4, 5]))
    assert [(a.kind, a.rows) for a in anomalies] == [("duplicate", 2)]
    np.testing.assert_array_equal(b.seq, [4, 5])
    np.testing.assert_allclose(b.t_s, [4e-6, 5e-6])


def test_sequence_back_to_unseen_rows_is_a_reboot():
    asm = SampleAssembler(RIG)
    asm.push(msg(1000, 5000 + np.arange(4)))
    b, (a,) = asm.push(msg(0, [7, 8]))
    assert a.kind == "reboot"
    np.testing.assert_array_equal(b.seq, [0, 1])
    np.testing.assert_allclose(b.t_s, [7e-6, 8e-6])
    b, anomalies = asm.push(msg(2, [9]))  # and continues normally from there
    assert anomalies == [] and b.seq[0] == 2


def test_sequence_forward_with_clock_back_is_a_reboot():
    asm = SampleAssembler(RIG)
    asm.push(msg(10, [10_000_000, 10_000_250]))
    b, (a,) = asm.push(msg(50, [300, 550]))
    assert a.kind == "reboot" and b.seq[0] == 50 and b.t_s[0] == 300 / 1e6
    assert a.jump == SeqJump(11, 10_000_250 / 1e6, 50, 300 / 1e6)  # from the last of seq 10, 11


def test_same_seq_different_time_is_a_reboot_not_a_duplicate():
    asm = SampleAssembler(RIG)
    asm.push(msg(0, [1000, 1250, 1500]))
    b, (a,) = asm.push(msg(1, [40, 290]))
    assert a.kind == "reboot" and list(b.seq) == [1, 2]


def test_reboot_on_the_same_sample_grid_is_a_reboot_not_a_duplicate():
    """A rig that reboots restarts sequence and clock together: on a fixed sample grid the
    rows after the reboot carry the sequence numbers and times of the first rows of the last
    boot. Only the readings tell them apart."""
    asm = SampleAssembler(RIG)
    asm.push(msg(0, 250 * np.arange(40)))
    b, anomalies = asm.push(msg(0, 250 * np.arange(10), boot=1))
    assert [a.kind for a in anomalies] == ["reboot"]
    np.testing.assert_array_equal(b.seq, np.arange(10))
    np.testing.assert_array_equal(b.accel_m_s2, msg(0, 250 * np.arange(10), boot=1).accel_counts * RIG.accel_lsb_m_s2)
    b, anomalies = asm.push(msg(5, 250 * np.arange(5, 15), boot=1))  # a repeat after it is still a repeat
    assert [(a.kind, a.rows) for a in anomalies] == [("duplicate", 5)] and list(b.seq) == list(range(10, 15))
