"""Provenance for every result file: command, commit, package versions, hardware; atomic writes.

Where results go by default: :func:`default_runs_root` (used by ``roser_lib.sweep`` and every
other writer of studies; helper W: this is the function's name). It is ``data/runs`` of the
project when the current directory is inside this project's source tree, else ``./runs`` of the
current directory, never a folder next to an installed (non-editable) package.
"""
from __future__ import annotations

import json
import os
import platform
import re
import stat
import subprocess
import sys
import tempfile
import threading
import time
from importlib import metadata
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent  # the source tree (site-packages when installed)
PROJECT_NAME = "roser_lib"
PACKAGES = ("torch", "numpy", "pandas", "gymnasium", "dm-control", "mujoco", "rliable", "scipy", "matplotlib", "seaborn")


def is_project_root(path: str | Path) -> bool:
    """True for a checkout of this project: a ``pyproject.toml`` naming the roser_lib project beside a
    ``roser_lib`` package folder (an installed copy in site-packages has no pyproject.toml)."""
    path = Path(path)
    try:
        text = (path / "pyproject.toml").read_text()
    except OSError:
        return False
    return (path / "roser_lib" / "__init__.py").exists() and re.search(
        rf'^name\s*=\s*"{PROJECT_NAME}"', text, re.MULTILINE) is not None


def project_root(start: str | Path | None = None) -> Path | None:
    """The nearest folder at or above ``start`` (default: the current directory) that is a
    checkout of this project, or None."""
    here = Path.cwd() if start is None else Path(start)
    for folder in (here.resolve(), *here.resolve().parents):
        if is_project_root(folder):
            return folder
    return None


def default_runs_root() -> Path:
    """Where studies go when no root is given: ``<project>/data/runs`` inside a checkout of this
    project (its chapters read them there), ``./runs`` anywhere else. Never next to the package:
    an installed copy would write into site-packages."""
    root = project_root()
    return root / "data" / "runs" if root is not None else Path.cwd() / "runs"


def git_commit() -> str:
    """The commit of the working tree, with ``-dirty`` when it has uncommitted changes; for an
    installed copy (no source checkout around the package) ``installed-<version>``."""
    if not is_project_root(REPO_ROOT):  # site-packages may sit inside some other git repository
        try:
            return f"installed-{metadata.version(PROJECT_NAME)}"
        except metadata.PackageNotFoundError:
            return "unknown"
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                               capture_output=True, text=True).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


# The code this process runs is what it imported, so a result names the commit of that moment: a
# long run's HEAD moves under it whenever someone commits while it trains (a 2-hour study cell
# once stamped a helper's later commit, -dirty, on a run that started on a clean one).
LOADED_COMMIT = git_commit()


def loaded_commit() -> str:
    """The commit (``-dirty`` included) of the working tree when ``roser_lib`` was imported: the
    code this process runs. Results record this, not :func:`git_commit` at write time."""
    return LOADED_COMMIT


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def cpu_model(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``), else ``platform.processor()``, else ``unknown``."""
    try:
        for line in Path(cpuinfo).read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip() or "unknown"
    except OSError:
        pass
    return platform.processor() or "unknown"


def hardware() -> dict[str, Any]:
    """Where a result was computed. ``cpu_model`` and ``torch_cpu_capability`` (the vector
    instruction set torch's CPU kernels dispatch to, e.g. ``AVX2``, ``AVX512``) are recorded because
    a seeded run is deterministic on one machine kind but not across them: kernels for different
    instruction sets round differently, and training amplifies the difference, so the same seed
    learns a different trajectory on another CPU."""
    info: dict[str, Any] = {"platform": platform.platform(), "machine": platform.machine(),
                            "cpu_count": os.cpu_count(), "processor": platform.processor() or "unknown",
                            "cpu_model": cpu_model()}
    try:
        import torch

        info["torch_threads"] = torch.get_num_threads()
        info["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except ImportError:  # provenance must work without torch (e.g. for data/paper files)
        pass
    return info


def manifest(command: str | None = None, **extra: Any) -> dict[str, Any]:
    return {
        "command": command if command is not None else " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "git_commit": loaded_commit(),
        "versions": package_versions(),
        "hardware": hardware(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **extra,
    }


_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    """The process umask (only readable by setting it; the lock keeps threads from racing)."""
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write via a temporary file in the same folder and ``os.replace``: a crash leaves the old file.

    The file gets the mode a plain ``open(path, "wb")`` would give it: an existing file keeps its
    mode, a new one gets 0666 minus the umask (``mkstemp`` alone would make every result 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
