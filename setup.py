"""Packaging hook: a built package carries a copy of the checked-in ``generated/`` and of the
examples the commands name.

``generated/`` lives at the top of the repository (firmware projects use it from there);
the runtime of an installed package finds the paper's C at ``mkrobot/runtime/generated/``,
and ``examples/robots``, ``studies``, ``hand_derived``, ``sensors``, ``paths`` and ``identify`` at
``mkrobot/examples/`` (where ``examples/...`` on the command line resolves when the current
folder has no such file). Everything else is declared in ``pyproject.toml``.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

GENERATED = Path(__file__).resolve().parent / "generated"
EXAMPLES = Path(__file__).resolve().parent / "examples"
#: The example folders a package carries.
SHIPPED_EXAMPLES = ("robots", "studies", "hand_derived", "sensors", "paths", "identify")


class BuildPyWithGenerated(build_py):
    """``build_py`` that also copies ``generated/*`` into ``mkrobot/runtime/generated/`` and
    the shipped examples into ``mkrobot/examples/``."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install runs from the clone and uses its generated/
        target = Path(self.build_lib) / "mkrobot" / "runtime" / "generated"
        target.mkdir(parents=True, exist_ok=True)
        for source in sorted(GENERATED.iterdir()):
            if source.is_file():
                shutil.copyfile(source, target / source.name)
        for name in SHIPPED_EXAMPLES:
            shutil.copytree(EXAMPLES / name, Path(self.build_lib) / "mkrobot" / "examples" / name,
                            ignore=shutil.ignore_patterns("__pycache__"), dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildPyWithGenerated})
