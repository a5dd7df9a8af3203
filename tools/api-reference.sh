#!/usr/bin/env bash
# The API reference as HTML, generated from the docstrings by pdoc (numpy docstring style):
# by default every public module of mkrobot (each named: a package's __all__ hides its
# submodules from pdoc) and codegen. Any pdoc warning (a module that does not import,
# an annotation it cannot parse, ...) is an error. Paths of the machine that built it (the
# clone, the Python installation, the home folder: defaults such as DEFAULT_GENERATED) are
# written as <repository>, <python> and <home>.
# Usage: tools/api-reference.sh OUT_DIR [MODULE ...]
set -euo pipefail
out="${1:?usage: tools/api-reference.sh OUT_DIR [MODULE ...]}"
shift
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-$root/.venv/bin/python}"
if [ "$#" -eq 0 ]; then
  # pdoc walks a package's submodules unless its __all__ leaves them out: name those
  # shellcheck disable=SC2046
  set -- mkrobot $("$python" -c 'import importlib, pkgutil, mkrobot
names = [m.name for m in pkgutil.walk_packages(mkrobot.__path__, "mkrobot.")
         if not any(p.startswith("_") for p in m.name.split("."))]
def hidden(name):
    parent, leaf = name.rsplit(".", 1)
    return leaf not in getattr(importlib.import_module(parent), "__all__", [leaf])
print(" ".join(n for n in names if hidden(n)))') codegen
fi
"$python" -W error::UserWarning -m pdoc --docformat numpy --output-directory "$out" "$@"
"$python" - "$out" "$root" <<'EOF'
import os
import sys
from pathlib import Path

out, root = Path(sys.argv[1]), sys.argv[2]
places = sorted({(root, "<repository>"), (sys.prefix, "<python>"), (sys.base_prefix, "<python>"),
                 (os.path.expanduser("~"), "<home>")}, key=lambda p: -len(p[0]))
for page in [*out.rglob("*.html"), *out.rglob("*.js")]:
    text = page.read_text(encoding="utf-8")
    for path, name in places:
        if len(path) > 1:
            text = text.replace(path, name)
    page.write_text(text, encoding="utf-8")
EOF
