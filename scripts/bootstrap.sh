# Sourced by every script here: create .venv on first use (with $PYTHON, default python3: 3.11
# or newer) and install the project into it (again whenever pyproject.toml changes). Leaves $PY
# pointing at the venv's python and $ROOT at the repo.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
if [[ ! -x $PY ]]; then
    BASE=${PYTHON:-python3}
    if ! "$BASE" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
        echo "[bootstrap] needs Python 3.11 or newer; $BASE is $("$BASE" --version 2>&1 || echo missing):" \
             "give another with PYTHON=python3.11" >&2
        exit 2
    fi
    echo "[bootstrap] creating $VENV with $BASE" >&2
    "$BASE" -m venv "$VENV"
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
