"""The Simulator: chunk invariance, determinism, each error effect against its closed form, the
disc and encoder model, quarter-turn sampling, motion sources, and replay of the real record."""
from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mock_hw.model import Simulator, load_scene
from mock_hw.model.scene_loader import scene_from_dict
from mock_hw.model.sources import make_motion
from rigcore.errors import RigRefused

G = 9.80665
R = 0.005
W = 100.0
ODR = 4000.0
LOCAL = {0: (1, 2, 0), 1: (2, 0, 1), 2: (0, 1, 2)}  # (e1, e2, n) body indices of each disc's frame
SHARED_CSV = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_flights" / "px4_sample_auav_x21_250hz.csv"


def scene(text: str, duration_s: float = 1.0, sampling="4000.0", rig: str = "", motion: str = 'kind = "static"'):
    toml = f"""
duration_s = {duration_s}
seed = 4
[rig]
disc_rate_rad_s = {W}
radius_m = {R}
sampling = {sampling}
{rig}
[motion]
{motion}
{text}
"""
    return scene_from_dict(tomllib.loads(toml), "test.toml", Path("."))


def sensors(**keys) -> str:
    """The same keys in [sensor.x], [sensor.y], [sensor.z]."""
    body = "\n".join(f"{k} = {v}" for k, v in keys.items())
    return "".join(f"[sensor.{a}]\n{body}\n" for a in "xyz")


def run(sc, n=None):
    sim = Simulator(sc)
    return sim.next_block(n if n is not None else 10**7)


def level_reading(theta: np.ndarray, disc: int, radius=R, rate=W) -> np.ndarray:
    """Ideal reading of a level, resting rig: gravity (0, 0, g) in eqs 12-14 plus -r w^2."""
    gravity = np.array([0.0, 0.0, G])
    e1, e2, _ = LOCAL[disc]
    return gravity[e1] * np.cos(theta) + gravity[e2] * np.sin(theta) - radius * rate**2


def level_readings(block, radius=R, rate=W) -> np.ndarray:
    th = block.samples.angle_rad
    return np.stack([level_reading(th[:, d], d, radius, rate) for d in range(3)], axis=1)


ALL_ERRORS = sensors(bias_m_s2=0.1, drift_m_s3=0.01, bias_walk_m_s2_rts=0.02, noise_var_m2_s4=0.01,
                     scale_error=0.01, cross_tangential=0.02, cross_normal=-0.01, lsb_m_s2=1e-4,
                     full_scale_m_s2=70.0, jitter_s=2e-6, temp_coeff_m_s2_degc=0.001)
ALL_DISC = """
spin_up_tau_s = 0.3
start_from_rest = true
spin_reversal_period_s = 1.1
encoder_quantise = true
encoder_cpr = 4096
[disc.x]
ripple_fraction = 0.01
ripple_freq_hz = 7.0
[disc.y]
ripple_fraction = 0.02
[disc.z]
radius_m = 0.006
encoder_offset_rad = 0.1
centre_m = [0.01, 0.02, -0.01]
[temperature]
start_degc = 20.0
end_degc = 30.0
ramp_s = 2.0
"""


def concat(blocks):
    return {
        "t": np.concatenate([b.samples.t_s for b in blocks]),
        "seq": np.concatenate([b.samples.seq for b in blocks]),
        "accel": np.concatenate([b.samples.accel_m_s2 for b in blocks]),
        "angle": np.concatenate([b.samples.angle_rad for b in blocks]),
        "rate": np.concatenate([b.samples.disc_rate_rad_s for b in blocks]),
        "truth_a": np.concatenate([b.truth_accel_m_s2 for b in blocks]),
        "truth_w": np.concatenate([b.truth_omega_rad_s for b in blocks]),
        "fixed": np.concatenate([b.fixed_accel_m_s2 for b in blocks]),
    }


def run_chunked(sc, pattern):
    """Run to the end with chunk sizes from `pattern` (ints: next_block rows; floats: next_until step)."""
    sim, blocks, i = Simulator(sc), [], 0
    while not sim.done:
        step = pattern[i % len(pattern)]
        blocks.append(sim.next_block(step) if isinstance(step, int) else sim.next_until(sim.now_s + step))
        i += 1
    return concat(blocks)


@pytest.mark.parametrize("sampling", ["4000.0", '"quarter-turn"'])
def test_output_does_not_depend_on_chunking(sampling):
    sc = scene(ALL_ERRORS, duration_s=3.0, sampling=sampling, rig=ALL_DISC,
               motion='kind = "quadcopter"\nintensity = 1.0')
    whole = run_chunked(sc, [10**7])
    assert len(whole["t"]) > 100
    for pattern in ([1, 4095, 4097, 13], [0.0371, 0.5, 7, 0.001]):
        chunked = run_chunked(sc, pattern)
        for key in whole:
            assert np.array_equal(whole[key], chunked[key]), key
    assert np.array_equal(whole["seq"], np.arange(len(whole["t"])))


def test_same_scene_and_seed_give_identical_output_and_other_seeds_differ():
    sc = scene(ALL_ERRORS, rig=ALL_DISC, motion='kind = "quadcopter"')
    a, b = run_chunked(sc, [10**7]), run_chunked(sc, [10**7])
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    c = run_chunked(sc.with_overrides(seed=5), [10**7])
    assert not np.array_equal(a["accel"], c["accel"])
    assert not np.array_equal(a["truth_a"], c["truth_a"])  # the flight itself is drawn from the seed


def test_bias_drift_and_temperature_offsets_add_their_closed_forms():
    text = sensors(bias_m_s2=0.3, drift_m_s3=0.02, temp_coeff_m_s2_degc=0.004) + """
[temperature]
start_degc = 20.0
end_degc = 26.0
ramp_s = 0.6
"""
    b = run(scene(text))
    t = b.samples.t_s[:, None]
    temp = 20.0 + 6.0 * np.minimum(t / 0.6, 1.0)
    offset = 0.3 + 0.02 * t + 0.004 * (temp - 20.0)
    np.testing.assert_allclose(b.samples.accel_m_s2, level_readings(b) + offset, atol=1e-9)
    np.testing.assert_allclose(b.fixed_accel_m_s2, np.array([0.0, 0.0, G]) + offset, atol=1e-9)


def test_scale_error_and_cross_axis_sensitivity():
    att = 'kind = "static"\nroll_deg = 20.0\npitch_deg = -35.0'
    b = run(scene(sensors(scale_error=0.03, cross_tangential=0.05, cross_normal=-0.02), motion=att))
    roll, pitch = math.radians(20.0), math.radians(-35.0)
    gravity = G * np.array([-math.sin(pitch), math.sin(roll) * math.cos(pitch), math.cos(roll) * math.cos(pitch)])
    th = b.samples.angle_rad
    for d in range(3):
        e1, e2, n = LOCAL[d]
        radial = gravity[e1] * np.cos(th[:, d]) + gravity[e2] * np.sin(th[:, d]) - R * W**2
        tangential = -gravity[e1] * np.sin(th[:, d]) + gravity[e2] * np.cos(th[:, d])
        normal = gravity[n]
        expected = 1.03 * (radial + 0.05 * tangential - 0.02 * normal)
        np.testing.assert_allclose(b.samples.accel_m_s2[:, d], expected, atol=1e-9)
        # fixed twin along body axis d: cross terms act on the next two axes in cyclic order
        fixed = 1.03 * (gravity[d] + 0.05 * gravity[(d + 1) % 3] - 0.02 * gravity[(d + 2) % 3])
        np.testing.assert_allclose(b.fixed_accel_m_s2[:, d], fixed, atol=1e-9)


def test_white_noise_variance_and_independence():
    b = run(scene(sensors(noise_var_m2_s4=0.01), duration_s=10.0))
    noise = b.samples.accel_m_s2 - level_readings(b)
    fixed_noise = b.fixed_accel_m_s2 - np.array([0.0, 0.0, G])
    n = len(noise)
    for x in (noise, fixed_noise):
        assert np.all(np.abs(x.var(axis=0) / 0.01 - 1) < 5 * math.sqrt(2 / n))
        assert np.all(np.abs(x.mean(axis=0)) < 5 * 0.1 / math.sqrt(n))
    corr = np.corrcoef(np.hstack([noise, fixed_noise]).T)
    assert np.all(np.abs(corr[~np.eye(6, dtype=bool)]) < 5 / math.sqrt(n))
    # per-sample whiteness: lag-1 autocorrelation
    lag1 = np.sum(noise[1:] * noise[:-1], axis=0) / np.sum(noise * noise, axis=0)
    assert np.all(np.abs(lag1) < 5 / math.sqrt(n))


def test_noise_density_gives_sigma_density_times_sqrt_half_odr():
    density = 2.2e-4
    b = run(scene(sensors(noise_density_m_s2_rthz=density), duration_s=10.0))
    noise = b.samples.accel_m_s2 - level_readings(b)
    var = density**2 * ODR / 2
    assert np.all(np.abs(noise.var(axis=0) / var - 1) < 5 * math.sqrt(2 / len(noise)))


def test_bias_random_walk_increments_grow_with_time():
    sigma = 0.05
    b = run(scene(sensors(bias_walk_m_s2_rts=sigma), duration_s=10.0))
    walks = [b.samples.accel_m_s2 - level_readings(b), b.fixed_accel_m_s2 - np.array([0.0, 0.0, G])]
    for lag in (1, 200):
        inc = np.concatenate([w[lag::lag] - w[:-lag:lag] for w in walks]).ravel()
        expected = sigma**2 * lag / ODR
        assert abs(inc.var() / expected - 1) < 5 * math.sqrt(2 / inc.size), lag
    assert np.all(walks[0][0] == 0.0)  # the walk starts from the bias at t = 0


def test_quantisation_and_saturation():
    b = run(scene(sensors(lsb_m_s2=0.01, full_scale_m_s2=45.0)))
    ideal = level_readings(b)
    a = b.samples.accel_m_s2
    assert np.allclose(a / 0.01, np.round(a / 0.01), atol=1e-6)
    clipped = np.clip(ideal, -45.0, 45.0)
    assert np.all(np.abs(a - clipped) <= 0.005 + 1e-9)
    assert np.any(ideal < -45.0) and np.all(a >= -45.0 - 1e-9)


def test_sample_timing_jitter_reads_the_signal_at_a_shifted_instant():
    sigma_j = 2e-5
    b = run(scene(sensors(jitter_s=sigma_j), duration_s=2.0))
    th = b.samples.angle_rad
    for d in range(3):
        e1, e2, _ = LOCAL[d]
        # level: reading = g sin(theta) (discs X and Y) or 0 (disc Z) at theta(t + j) = theta + W j
        if d == 2:
            np.testing.assert_allclose(b.samples.accel_m_s2[:, d], -R * W**2, atol=1e-9)
            continue
        g_e1, g_e2 = (0.0, G) if d == 0 else (G, 0.0)
        err = b.samples.accel_m_s2[:, d] - level_reading(th[:, d], d)
        slope = W * (-g_e1 * np.sin(th[:, d]) + g_e2 * np.cos(th[:, d]))
        use = np.abs(slope) > 0.5 * W * G
        j = err[use] / slope[use]
        assert abs(j.std() / sigma_j - 1) < 0.05
        assert abs(j.mean()) < 5 * sigma_j / math.sqrt(use.sum())


def test_true_radius_and_encoder_offset_may_differ_from_nominal():
    rig = "encoder_offset_rad = 0.1\n[disc.z]\nradius_m = 0.007\nencoder_offset_rad = 0.4"
    sim = Simulator(scene("", rig=rig))
    b = sim.next_block(4000)
    info = sim.rig_info()
    assert info.radius_m == (R, R, R)
    assert info.extra["encoder_offset_rad"] == [0.1, 0.1, 0.1]
    th = b.samples.angle_rad
    # disc z: the firmware corrects by the nominal 0.1, the sensitive axis is really 0.4 from zero
    np.testing.assert_allclose(b.samples.accel_m_s2[:, 2], level_reading(th[:, 2] + 0.3, 2, radius=0.007), atol=1e-9)
    np.testing.assert_allclose(b.samples.accel_m_s2[:, 0], level_reading(th[:, 0], 0), atol=1e-9)


def test_encoder_quantisation_rounds_to_the_nearest_count():
    """The reported angle of a count is the centre of its interval (as the wire's angle_to_counts):
    within half a count of the true angle, and unbiased."""
    b = run(scene("", rig="encoder_quantise = true\nencoder_cpr = 1000"))
    count = 2 * np.pi / 1000
    true = np.mod(W * b.samples.t_s, 2 * np.pi)
    a = b.samples.angle_rad[:, 0]
    assert np.allclose(a / count, np.round(a / count), atol=1e-9)
    err = np.angle(np.exp(1j * (a - true)))
    assert np.all(np.abs(err) <= count / 2 + 1e-9)
    assert abs(err.mean()) < 0.05 * count  # floored counts would be -count / 2 on average
    assert np.all((b.samples.angle_rad >= 0) & (b.samples.angle_rad < 2 * np.pi))


def test_spin_up_from_rest_follows_first_order_closed_form():
    tau = 0.25
    b = run(scene("", rig=f"spin_up_tau_s = {tau}\nstart_from_rest = true"))
    t = b.samples.t_s
    rate = W * (1 - np.exp(-t / tau))
    angle = W * t - W * tau * (1 - np.exp(-t / tau))
    np.testing.assert_allclose(b.samples.disc_rate_rad_s, np.tile(rate[:, None], 3), atol=1e-9)
    wrapped = np.angle(np.exp(1j * (b.samples.angle_rad[:, 0] - angle)))
    assert np.all(np.abs(wrapped) < 1e-9)
    # the tangential sensitivity sees the spin acceleration r dw/dt
    b2 = run(scene(sensors(cross_tangential=1.0), motion='kind = "constant"\naccel_m_s2 = [0.0, 0.0, 0.0]',
                   rig=f"spin_up_tau_s = {tau}\nstart_from_rest = true"))
    expected = -R * rate**2 + R * W / tau * np.exp(-t / tau)
    np.testing.assert_allclose(b2.samples.accel_m_s2[:, 0], expected, atol=1e-9)


def test_spin_reversal_flips_the_target_every_period():
    b = run(scene("", duration_s=2.0, rig="spin_reversal_period_s = 0.3"))
    t = b.samples.t_s
    sign = np.where(np.floor(t / 0.3) % 2 == 0, 1.0, -1.0)
    np.testing.assert_array_equal(b.samples.disc_rate_rad_s, np.tile(W * sign[:, None], 3))
    # angle keeps going continuously: integral of the rate
    half = np.floor(t / 0.3)
    angle = np.where(half % 2 == 0, 0.3 * W * 0.0 + W * (t - 0.3 * half), W * 0.3 - W * (t - 0.3 * half))
    wrapped = np.angle(np.exp(1j * (b.samples.angle_rad[:, 0] - angle)))
    assert np.all(np.abs(wrapped) < 1e-9)


def test_speed_ripple_at_a_fixed_frequency_and_once_per_revolution():
    eps, f = 0.02, 3.0
    b = run(scene(f"[disc.x]\nripple_fraction = {eps}\nripple_freq_hz = {f}\n[disc.y]\nripple_fraction = {eps}\n"))
    t = b.samples.t_s
    np.testing.assert_allclose(b.samples.disc_rate_rad_s[:, 0], W * (1 + eps * np.sin(2 * np.pi * f * t)), atol=1e-9)
    angle = W * t + eps * W / (2 * np.pi * f) * (1 - np.cos(2 * np.pi * f * t))
    assert np.all(np.abs(np.angle(np.exp(1j * (b.samples.angle_rad[:, 0] - angle)))) < 1e-9)
    np.testing.assert_allclose(b.samples.disc_rate_rad_s[:, 1], W * (1 + eps * np.sin(W * t)), atol=1e-9)
    angle = W * t + eps * (1 - np.cos(W * t))
    assert np.all(np.abs(np.angle(np.exp(1j * (b.samples.angle_rad[:, 1] - angle)))) < 1e-9)


def test_ripple_during_spin_up_integrates_to_the_reported_rate():
    text = "[disc.x]\nripple_fraction = 0.05\nripple_freq_hz = 11.0\n[disc.y]\nripple_fraction = 0.05\n"
    b = run(scene(text, rig="spin_up_tau_s = 0.2\nstart_from_rest = true\nspin_reversal_period_s = 0.45"))
    theta = np.unwrap(b.samples.angle_rad, axis=0)
    dt = 1 / ODR
    central = (theta[2:] - theta[:-2]) / (2 * dt)
    rate = b.samples.disc_rate_rad_s[1:-1]
    t = b.samples.t_s[1:-1]
    ok = np.abs(t - np.round(t / 0.45) * 0.45) > 1.5 * dt  # the rate has a kink at each reversal
    np.testing.assert_allclose(central[ok], rate[ok], atol=2e-3)


def test_set_target_rates_spins_up_from_the_current_model_time():
    tau = 0.1
    sc = scene("", duration_s=2.0, rig=f"spin_up_tau_s = {tau}")
    sim = Simulator(sc)
    before = sim.next_until(1.0)
    sim.set_target_rates([50.0, -30.0, 0.0])
    after = sim.next_block(10**6)
    assert np.array_equal(before.samples.accel_m_s2, run(sc).samples.accel_m_s2[:len(before)])
    t = after.samples.t_s
    target = np.array([50.0, -30.0, 0.0])
    expected = target + (W - target) * np.exp(-(t[:, None] - 1.0) / tau)
    np.testing.assert_allclose(after.samples.disc_rate_rad_s, expected, atol=1e-9)
    with pytest.raises(RigRefused):
        sim.set_target_rates([1e4, 0.0, 0.0])


def test_done_and_unbounded_running():
    sc = scene("", duration_s=0.5)
    sim = Simulator(sc)
    assert sim.t_s == 0.0 and not sim.done
    assert len(sim.next_until(0.25)) == 1000
    assert sim.t_s == 0.25
    assert len(sim.next_block(5000)) == 1000 and sim.done
    assert len(sim.next_block(10)) == 0
    free = Simulator(sc, unbounded=True)
    free.next_until(0.5)
    assert not free.done and len(free.next_block(100)) == 100
    assert free.next_block(1).samples.t_s[0] == pytest.approx(0.5 + 100 / ODR)


def test_quarter_turn_samples_sit_at_multiples_of_half_pi():
    rig = """spin_up_tau_s = 0.3
start_from_rest = true
spin_reversal_period_s = 0.7
[disc.x]
ripple_fraction = 0.03
ripple_freq_hz = 5.0
[disc.y]
ripple_fraction = 0.03
ripple_freq_hz = 5.0
"""
    sim = Simulator(scene("", duration_s=3.0, sampling='"quarter-turn"', rig=rig))
    b = sim.next_block(10**6)
    assert sim.done and len(b) > 100
    t = b.samples.t_s
    assert np.all(np.diff(t) > 0) and t[-1] < 3.0
    # disc Y has the same spin as the reference disc X: its encoder angle shows where X was
    ang_y = b.samples.angle_rad[:, 1]
    k = np.round(ang_y / (np.pi / 2))
    assert np.all(np.abs(ang_y - k * np.pi / 2) < 1e-9)
    np.testing.assert_allclose(b.samples.angle_rad[:, 0], np.mod(k, 4) * np.pi / 2, atol=1e-9)
    # consecutive samples are one quarter apart in the direction of rotation, or the same
    # quarter crossed back after the disc turned round
    step = np.mod(np.diff(k), 4)
    rate = b.samples.disc_rate_rad_s[:, 0]
    turned = np.sign(rate[1:]) != np.sign(rate[:-1])
    assert set(np.unique(step)) <= {0.0, 1.0, 3.0}
    assert np.array_equal(step == 1, (rate[1:] > 0) & ~turned)
    assert np.array_equal(step == 3, (rate[1:] < 0) & ~turned)
    assert np.array_equal(step == 0, turned)


def test_quarter_turn_at_constant_rate_samples_every_quarter_period():
    b = run(scene("", duration_s=1.0, sampling='"quarter-turn"'))
    k = np.arange(len(b))
    np.testing.assert_allclose(b.samples.t_s, k * (np.pi / 2) / W, rtol=0, atol=1e-12)
    assert len(b) == math.floor(1.0 / (np.pi / 2 / W)) + 1
    assert Simulator(scene("", sampling='"quarter-turn"')).rig_info().odr_hz == 0.0


def test_quadcopter_rates_and_specific_force_follow_the_attitude():
    sc = scene("", duration_s=20.0, motion='kind = "quadcopter"')
    src = make_motion(sc.motion, sc.seed)
    t = np.linspace(0.5, 19.5, 400)
    h = 1e-5
    rot = [Rotation.from_euler("ZYX", src.attitude(tt)[::-1].T).as_matrix() for tt in (t - h, t, t + h)]
    rdot = (rot[2] - rot[0]) / (2 * h)
    skew = np.einsum("nji,njk->nik", rot[1], rdot)  # R^T dR/dt = [omega]x
    omega = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    state = src.at(t)
    np.testing.assert_allclose(state.omega.T, omega, atol=1e-6)
    alpha = (src.at(t + h).omega - src.at(t - h).omega) / (2 * h)
    np.testing.assert_allclose(state.alpha, alpha, atol=1e-5)
    # R f0 + g_world = a_world
    f_world = np.einsum("nij,nj->ni", rot[1], state.f0.T) - np.array([0.0, 0.0, G])
    np.testing.assert_allclose(f_world, src.world_accel(t).T, atol=1e-9)
    # the grid path gives the same motion as direct evaluation
    grid = src.on_grid(12345, 5000, ODR)
    direct = src.at((12345 + np.arange(5000)) / ODR)
    for a, d in zip((grid.f0, grid.omega, grid.alpha), (direct.f0, direct.omega, direct.alpha)):
        np.testing.assert_allclose(a, d, rtol=0, atol=1e-10)


def test_default_quadcopter_is_a_few_rad_s_with_acceleration_mostly_below_5_hz():
    b = run(scene("", duration_s=60.0, motion='kind = "quadcopter"'))
    w = b.truth_omega_rad_s
    assert np.abs(w).max() > 1.0 and np.abs(w).max() < 6.0
    a = b.truth_accel_m_s2 - b.truth_accel_m_s2.mean(axis=0)
    spec = np.abs(np.fft.rfft(a, axis=0)) ** 2
    f = np.fft.rfftfreq(len(a), 1 / ODR)
    assert np.all(spec[f < 5.0].sum(axis=0) / spec.sum(axis=0) > 0.99)


def test_rate_table_steps_and_gravity_magnitude():
    motion = 'kind = "rate-table"\nsteps_rad_s = [0.0, 1.0, -2.0]\naxes = "xz"\nstep_s = 1.0\ntransition_s = 0.1'
    b = run(scene("", duration_s=6.5, motion=motion))
    t, w = b.samples.t_s, b.truth_omega_rad_s
    for start, axis, rate in [(0, 0, 0.0), (1, 0, 1.0), (2, 0, -2.0), (3.1, 2, 0.0), (4.1, 2, 1.0), (5.1, 2, -2.0)]:
        sel = (t > start + 0.15) & (t < start + 0.9)
        expected = np.zeros(3)
        expected[axis] = rate
        np.testing.assert_allclose(w[sel], np.tile(expected, (sel.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(b.truth_accel_m_s2, axis=1), G, rtol=1e-12)
    # gravity turns with the body: about X at +1 rad/s from level, (0, g sin, g cos) of the angle turned
    sel = (t > 1.15) & (t < 1.9)
    turned = 1.0 * (t[sel] - 1.0) - 0.1 / 2
    np.testing.assert_allclose(b.truth_accel_m_s2[sel, 1], G * np.sin(turned), atol=1e-9)


@pytest.mark.skipif(not SHARED_CSV.is_file(), reason=f"shared flight record not present: {SHARED_CSV}")
def test_replay_of_the_real_record_matches_the_file_at_its_sample_times(tmp_path):
    rel = os.path.relpath(SHARED_CSV, tmp_path)
    (tmp_path / "replay.toml").write_text(f"""
duration_s = 68.8
[rig]
sampling = 4000.0
[motion]
kind = "replay"
file = "{rel}"
axes = "FRD"
""")
    sc = load_scene(tmp_path / "replay.toml")
    data = np.loadtxt(SHARED_CSV, delimiter=",", skiprows=1)
    t_file = data[:, 0] - data[0, 0]
    flu = np.array([1.0, -1.0, -1.0])
    state = make_motion(sc.motion, sc.seed).at(t_file)
    np.testing.assert_allclose(state.f0.T, data[:, 1:4] * flu, atol=1e-9)
    np.testing.assert_allclose(state.omega.T, data[:, 4:7] * flu, atol=1e-9)
    # through the simulator: rows whose timestamp is a file sample time
    b = Simulator(sc.with_overrides(duration_s=20.0)).next_block(10**6)
    idx = np.round(t_file * ODR)
    on_grid = (np.abs(t_file * ODR - idx) < 1e-6) & (t_file < 20.0)
    assert on_grid.sum() > 200
    rows = idx[on_grid].astype(int)
    np.testing.assert_allclose(b.truth_accel_m_s2[rows], data[on_grid, 1:4] * flu, atol=1e-6)
    np.testing.assert_allclose(b.truth_omega_rad_s[rows], data[on_grid, 4:7] * flu, atol=1e-6)
    with pytest.raises(Exception, match="covers"):
        sc.with_overrides(duration_s=100.0)


def test_quarter_turn_follows_a_rate_command():
    sim = Simulator(scene("", duration_s=2.0, sampling='"quarter-turn"'))
    before = sim.next_until(1.0)
    sim.set_target_rates([-40.0, 10.0, 0.0])
    after = sim.next_block(10**6)
    assert np.all(before.samples.t_s < 1.0) and np.all(after.samples.t_s >= 1.0)
    # from t = 1 the reference angle is 100 - 40 (t - 1): crossings of k pi/2 going down
    theta = W * 1.0 - 40.0 * (after.samples.t_s - 1.0)
    k = np.round(theta / (np.pi / 2))
    np.testing.assert_allclose(theta, k * np.pi / 2, atol=1e-9)
    np.testing.assert_array_equal(np.diff(k), -1.0)
    assert k[0] == math.floor(W / (np.pi / 2))
    np.testing.assert_allclose(after.samples.angle_rad[:, 0], np.mod(k, 4) * np.pi / 2, atol=1e-12)
    np.testing.assert_array_equal(after.samples.disc_rate_rad_s, np.tile([-40.0, 10.0, 0.0], (len(after), 1)))
