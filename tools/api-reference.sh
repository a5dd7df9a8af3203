#!/usr/bin/env bash
# The API reference as HTML, generated from the docstrings by pdoc (numpy docstring style).
# Any pdoc warning (a module that does not import, an annotation it cannot parse, ...) is an
# error. Usage: tools/api-reference.sh OUT_DIR [MODULE ...]   (default modules: mkrobot codegen)
set -euo pipefail
out="${1:?usage: tools/api-reference.sh OUT_DIR [MODULE ...]}"
shift
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-$root/.venv/bin/python}"
[ "$#" -gt 0 ] || set -- mkrobot codegen
exec "$python" -W error::UserWarning -m pdoc --docformat numpy --output-directory "$out" "$@"
