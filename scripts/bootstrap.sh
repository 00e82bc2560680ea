# Sourced by every script here: create .venv on first use and install the project into it (again
# whenever pyproject.toml changes). Leaves $PY pointing at the venv's python and $ROOT at the repo.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
if [[ ! -x $PY ]]; then
    echo "[bootstrap] creating $VENV" >&2
    python3 -m venv "$VENV"
fi
stamp="$VENV/.installed-$(sha1sum "$ROOT/pyproject.toml" | cut -c1-12)"
if [[ ! -e $stamp ]]; then
    echo "[bootstrap] installing the project into $VENV" >&2
    "$PY" -m pip install -q --disable-pip-version-check -e "$ROOT[test]"
    rm -f "$VENV"/.installed-*
    touch "$stamp"
fi
export PATH="$VENV/bin:$PATH"
export MPLBACKEND=Agg
