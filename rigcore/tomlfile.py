"""Reading the project's TOML files (scenes, session files, calibrations) with one-line errors."""
from __future__ import annotations

import tomllib

from rigcore.errors import UserError


def read_toml(path, error: type[UserError], what: str) -> dict:
    """The parsed file; `error` (a UserError) naming the file if it cannot be read or parsed."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: invalid TOML: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise error(f"{path}: invalid TOML: arrays or tables nested too deeply") from None
