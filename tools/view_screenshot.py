"""The README's picture of the live page: `rig mock --realtime` streams a scene with body rotation,
`rig acquire --view` records it (kalman and demod live, spin reversals for the rate from the DC
level), and Debian's Chromium (Playwright; installed with apt-get where missing) takes a
screenshot of the page while the session runs. Writes docs/figures/view-page.png."""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import tomli_w

from .args import positive_float
from .chromium import ChromiumUnavailable, chromium_browser, install_chromium

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
STATUS_RE = re.compile(r"^rig acquire: recording .*samples (\d+)")
SCENE = {
    "description": "the live page's picture: a moving, rotating body, biased noisy sensors",
    "duration_s": 600.0,
    "seed": 11,
    "rig": {"sampling": 1000.0, "disc_rate_rad_s": 100.0, "spin_up_tau_s": 0.2, "start_from_rest": True,
            "max_rate_rad_s": 200.0},
    "disc": {a: {"ripple_fraction": 0.002, "initial_angle_rad": 0.3 * i} for i, a in enumerate("xyz")},
    "motion": {"kind": "sines", "accel_amp_m_s2": [0.5, 0.3, 0.2], "accel_freq_hz": [1.0, 2.0, 0.5],
               "omega_amp_rad_s": [0.2, 0.1, 0.3], "omega_freq_hz": [0.5, 1.5, 1.0]},
    "sensor": {a: {"bias_m_s2": b, "noise_var_m2_s4": 1e-4, "drift_m_s3": 1e-3}
               for a, b in zip("xyz", (0.05, -0.03, 0.02))},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/view_screenshot", description=__doc__)
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "figures" / "view-page.png")
    ap.add_argument("--seconds", type=positive_float, default=14.0, help="recorded seconds before the screenshot")
    args = ap.parse_args(argv)
    try:
        chromium = install_chromium()
    except (ChromiumUnavailable, RuntimeError) as exc:
        sys.exit(f"scripts/view_screenshot: {exc}")
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        scene = tmp / "scene.toml"
        scene.write_bytes(tomli_w.dumps(SCENE).encode())
        mock = subprocess.Popen([sys.executable, "-m", "daq.cli", "mock", "--scene", str(scene), "--pty", "--realtime"],
                                env=ENV, stdout=subprocess.PIPE, text=True)
        port = mock.stdout.readline().strip()
        acq = subprocess.Popen([sys.executable, "-m", "daq.cli", "acquire", "--port", port, "--speed", "100",
                                "--duration", "600", "--reversal-period", "4", "--method", "kalman", "--method",
                                "demod", "-o", str(tmp / "run.h5"), "--view", "--view-port", "0", "--progress"],
                               env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            url = acq.stdout.readline().strip()
            for line in acq.stderr:  # wait for the recording to be long enough
                m = STATUS_RE.match(line)
                if m and int(m[1]) >= args.seconds * 1000:
                    break
            threading.Thread(target=acq.stderr.read, daemon=True).start()  # its pipe must never fill
            with chromium_browser(tmp / "chromium-profile", chromium) as browser:
                page = browser.new_page()
                page.goto(url, timeout=120_000)
                page.get_by_text(re.compile(r"\d+ samples")).first.wait_for(timeout=120_000)
                page.locator("canvas").nth(3).wait_for(timeout=120_000)
                page.wait_for_timeout(3000)  # a few of the page's once-a-second updates, for the picture only
                args.output.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(args.output), full_page=True, timeout=120_000)
        finally:
            acq.send_signal(signal.SIGINT)
            acq.wait(timeout=60)
            mock.send_signal(signal.SIGTERM)
            mock.communicate(timeout=30)
    print(f"{args.output}: written")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
