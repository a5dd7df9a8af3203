"""Shared fixtures: the paper's model and its derived terms (built once per session), and
small tmpfs mounts (read-only, full) for the output-path tests."""
import os
import shutil
import subprocess

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (CI included): seeded, not flaky.
settings.register_profile("mkrobot", derandomize=True, deadline=None)
settings.load_profile("mkrobot")

from mkrobot.derivation.decoupling import derive
from mkrobot.model import MKModel
from mkrobot.params import RobotParams


@pytest.fixture(scope="session")
def model():
    return MKModel(RobotParams())


@pytest.fixture(scope="session")
def terms(model):
    return derive(model)


@pytest.fixture
def mount_tmpfs(tmp_path):
    """Mount small tmpfs filesystems (2 MiB: room for a generated folder) under ``tmp_path``;
    skip when mounting is not permitted.

    ``mount_tmpfs(name, files={...}, readonly=False, full=False)`` returns the mount point,
    holding ``files`` (relative path -> bytes), then remounted read-only, or filled until the
    filesystem refuses another byte.
    """
    mounted = []

    def mount(name, files=None, readonly=False, full=False, size="2m"):
        point = tmp_path / name
        point.mkdir()
        if shutil.which("mount") is None:
            pytest.skip("mount(8) not available")
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755",
                               "tmpfs", str(point)], capture_output=True, text=True)
        if proc.returncode != 0:
            pytest.skip(f"mounting a tmpfs is not permitted here: {proc.stderr.strip()}")
        mounted.append(point)
        for rel, data in (files or {}).items():
            (point / rel).parent.mkdir(parents=True, exist_ok=True)
            (point / rel).write_bytes(data)
        if full:
            fd = os.open(point / "filler", os.O_WRONLY | os.O_CREAT, 0o644)
            for chunk in (65536, 4096, 1):
                while True:
                    try:
                        if os.write(fd, b"\0" * chunk) < chunk:
                            break
                    except OSError:
                        break
            os.close(fd)
        if readonly:
            subprocess.run(["mount", "-o", "remount,ro", str(point)], check=True)
            assert os.statvfs(point).f_flag & os.ST_RDONLY
        return point

    yield mount
    for point in reversed(mounted):
        subprocess.run(["umount", "-l", str(point)], check=False)

