"""`rig plot`: the picture of a simulated log with estimates against truth, the binning that
keeps long logs drawable, truth matched by sequence number (and only from the same scene and
seed), and the live plot drawn headless."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.image  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402

from acquire_support import rig_mock  # noqa: E402
from daq import plotting  # noqa: E402
from daq.cli import main  # noqa: E402
from daq.layout import LogReader, LogWriter  # noqa: E402
from mock_hw.model import Simulator, load_scene  # noqa: E402
from mock_support import scene_table, write_scene  # noqa: E402


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("plot")
    scene = write_scene(d / "scene.toml", scene_table(odr_hz=1000.0, duration_s=6.0))
    log = d / "sim.h5"
    assert main(["sim", str(scene), "-o", str(log), "--quiet"]) == 0
    return scene, log


def test_plot_of_a_simulated_log_with_estimates(sim_log, tmp_path, capsys):
    _, log = sim_log
    est, png = tmp_path / "sim.est.h5", tmp_path / "sim.png"
    assert main(["reprocess", str(log), "-o", str(est), "--method", "demod", "--quiet"]) == 0
    assert main(["plot", str(log), "-o", str(png), "--estimates", str(est)]) == 0
    out = capsys.readouterr().out
    for panel in ("accelerometers", "disc rates", "body specific force", "body rate"):
        assert panel in out
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 600 and img.shape[1] > 800
    assert img[..., :3].std() > 0.05  # something was drawn
    assert main(["plot", str(log), "-o", str(png)]) == 2  # exists: needs --overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main(["plot", str(log), "-o", str(tmp_path / "x.nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.nope" in err[0]


def test_legends_list_only_what_is_drawn_and_stay_off_the_data(sim_log, tmp_path):
    """Colour is the axis and line style the source (7 entries for truth and three methods, not
    12); the body-rate legend names no method that gives no rate; no legend covers a panel."""
    _, log = sim_log
    est = tmp_path / "est.h5"
    assert main(["reprocess", str(log), "-o", str(est), "--method", "demod", "--method", "kalman",
                 "--method", "quarter-turn", "--quiet"]) == 0
    fig, panels = plotting.draw_log(log, estimates_path=est)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    axes = dict(zip(panels, fig.axes))
    labels = {p: [t.get_text() for t in ax.get_legend().get_texts()] for p, ax in axes.items()}
    assert labels["body specific force (m/s^2)"] == ["X", "Y", "Z", "truth", "demod", "kalman", "quarter-turn"]
    assert labels["body rate (rad/s)"] == ["X", "Y", "Z", "truth"]  # none of the methods estimates the rate
    rate_lines = [ln for ln in axes["body rate (rad/s)"].get_lines() if np.isfinite(ln.get_ydata()).any()]
    assert len(rate_lines) == len(axes["body rate (rad/s)"].get_lines()) == 3  # truth only, nothing empty
    for ax in fig.axes:
        assert not ax.get_legend().get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))


def test_long_logs_draw_the_readings_as_min_max_envelopes(tmp_path):
    """Bins at about one per pixel column hold the readings' extremes: the envelope's edges are
    the readings' own minimum and maximum, and no line of bin means is drawn (it would alias)."""
    scene = write_scene(tmp_path / "scene.toml", scene_table(odr_hz=4000.0, duration_s=5.0))
    log = tmp_path / "long.h5"
    assert main(["sim", str(scene), "-o", str(log), "--quiet"]) == 0
    fig, _ = plotting.draw_log(log)
    with LogReader(log) as r:
        accel = r.column("samples/accel")
    lines = fig.axes[0].get_lines()
    assert len(lines) == 6 and len(lines[0].get_xdata()) <= plotting.MAX_POINTS  # lo and hi of each disc
    for i in range(3):
        assert np.min(lines[2 * i].get_ydata()) == accel[:, i].min()
        assert np.max(lines[2 * i + 1].get_ydata()) == accel[:, i].max()


def test_binning_gives_each_bins_min_max_and_mean():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(1003, 3))
    k = 10
    bins = [v[i:i + k] for i in range(0, len(v), k)]
    np.testing.assert_array_equal(plotting._binned(v, k, "min"), [b.min(axis=0) for b in bins])
    np.testing.assert_array_equal(plotting._binned(v, k, "max"), [b.max(axis=0) for b in bins])
    np.testing.assert_allclose(plotting._binned(v, k, "mean"), [b.mean(axis=0) for b in bins], rtol=1e-12)
    w = v[:, 0].copy()
    w[5:15] = np.nan  # one whole bin NaN, one half
    got = plotting._nan_binned_mean(w, k)
    assert np.isnan(got[1]) is np.False_ and np.isclose(got[0], np.mean(w[:5]))
    w[10:20] = np.nan
    assert np.isnan(plotting._nan_binned_mean(w, k)[1])
    assert plotting._bins(100, 1000) == 1 and plotting._bins(1001, 1000) == 2


def test_truth_from_a_simulated_log_is_matched_by_sequence_number(sim_log, tmp_path):
    scene, sim = sim_log
    block = Simulator(load_scene(scene)).next_block(3000)
    part = tmp_path / "part.h5"
    keep = np.r_[200:900, 1400:2500]  # rows of a recording with a gap
    with LogReader(sim) as s:
        rig = s.rig_info
    with LogWriter(part, source="acquire", attrs={"rig": rig.to_dict()}) as w:
        w.append(block.samples.slice(0, 0))
        for a, b in ((200, 900), (1400, 2500)):
            w.append(block.samples.slice(a, b))
    with LogReader(part) as log:
        t, accel, omega = plotting._truth(log, sim)
    np.testing.assert_array_equal(t, block.samples.t_s[keep])
    np.testing.assert_array_equal(accel, block.truth_accel_m_s2[keep])
    np.testing.assert_array_equal(omega, block.truth_omega_rad_s[keep])
    png = tmp_path / "part.png"
    assert main(["plot", str(part), "-o", str(png), "--truth", str(sim)]) == 0
    assert main(["plot", str(part), "-o", str(tmp_path / "p2.png"), "--truth", str(part)]) == 2


def test_truth_is_taken_only_from_the_scene_and_seed_the_emulator_ran(sim_log, tmp_path, capsys):
    """The emulator reports its scene's identity in INFO: a `rig acquire` log of `rig mock`
    takes its truth from `rig sim` of the same scene and seed, and refuses another seed's."""
    scene, sim = sim_log
    run = tmp_path / "run.h5"
    with rig_mock(scene, tmp_path, "pty") as mock:
        assert main(["acquire", "--port", mock.url, "--speed", "100", "--duration", "1", "-o", str(run),
                     "--quiet"]) == 0
        mock.stop()
    other = tmp_path / "other.h5"
    assert main(["sim", str(scene), "-o", str(other), "--seed", "12", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["plot", str(run), "-o", str(tmp_path / "run.png"), "--truth", str(sim)]) == 0
    assert "body specific force" in capsys.readouterr().out
    assert main(["plot", str(run), "-o", str(tmp_path / "other.png"), "--truth", str(other)]) == 2
    assert "another scene or seed" in capsys.readouterr().err
    assert not (tmp_path / "other.png").exists()


def test_live_plot_keeps_the_latest_window(sim_log):
    scene, _ = sim_log
    block = Simulator(load_scene(scene)).next_block(6000)
    plot = plotting.LivePlot(("demod",), window_s=2.0, max_points=500, refresh_interval_s=3600,
                             interactive=False)
    assert not plot.refresh()  # nothing to draw yet
    for a in range(0, 6000, 250):
        plot.batch(block.samples.slice(a, a + 250), {})
        assert plot.refresh() == (a == 0)  # the first draw; the next is not due for an hour
    assert plot.refresh(force=True)
    t, ax = plot.accel_lines[0].get_data()
    _, rz = plot.rate_lines[2].get_data()
    assert plot.draws == 2
    stride = 4  # 2 s of 1000 rows/s in about 500 points
    ref_t = block.samples.t_s[::stride]
    sel = ref_t >= ref_t[-1] - 2.0
    np.testing.assert_array_equal(t, ref_t[sel])
    np.testing.assert_array_equal(ax, block.samples.accel_m_s2[::stride, 0][sel])
    np.testing.assert_array_equal(rz, block.samples.disc_rate_rad_s[::stride, 2][sel])
    lo, hi = plot.axes[0].get_xlim()
    assert hi >= t[-1] and lo >= t[-1] - 2.0 - 1e-9
    plot.close()
