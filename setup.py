"""Packaging hook: a built package carries a copy of the checked-in ``generated/``.

``generated/`` lives at the top of the repository (firmware projects use it from there);
the runtime of an installed package finds the paper's C at ``mkrobot/runtime/generated/``.
Everything else is declared in ``pyproject.toml``.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

GENERATED = Path(__file__).resolve().parent / "generated"


class BuildPyWithGenerated(build_py):
    """``build_py`` that also copies ``generated/*`` into ``mkrobot/runtime/generated/``."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install runs from the clone and uses its generated/
        target = Path(self.build_lib) / "mkrobot" / "runtime" / "generated"
        target.mkdir(parents=True, exist_ok=True)
        for source in sorted(GENERATED.iterdir()):
            if source.is_file():
                shutil.copyfile(source, target / source.name)


setup(cmdclass={"build_py": BuildPyWithGenerated})
