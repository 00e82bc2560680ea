"""Helpers for the browser tests: Debian's Chromium under Playwright (tools/chromium.py), skipped
only where apt-get cannot install it, and checks on screenshots."""
from __future__ import annotations

import io
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

import tools.chromium
from tools.chromium import ChromiumUnavailable, install_chromium


def ensure_chromium() -> Path:
    """`install_chromium` for a test: skipped (saying why) only where apt-get cannot be used."""
    try:
        return install_chromium()
    except ChromiumUnavailable as exc:
        pytest.skip(str(exc))
    except RuntimeError as exc:
        pytest.fail(str(exc))


@contextmanager
def chromium_browser(tmp_path: Path, executable: Path | None = None):
    """A headless Debian Chromium under Playwright, with a new profile folder."""
    with tools.chromium.chromium_browser(tmp_path / "chromium-profile", executable or ensure_chromium()) as context:
        yield context


def image(png: bytes) -> np.ndarray:
    """A screenshot as an (H, W, 3) float array in [0, 1]."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64) / 255.0


def drawn_fraction(img: np.ndarray) -> float:
    """Fraction of pixels that are not the page's plain background (near white)."""
    return float(np.mean(img.min(axis=2) < 0.9))


def colours(img: np.ndarray) -> int:
    """Distinct colours (quantised to 5 bits a channel): a blank or one-tone page has few."""
    q = (img * 31).astype(np.int32)
    return len(np.unique(q[..., 0] * 1024 + q[..., 1] * 32 + q[..., 2]))
