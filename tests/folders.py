"""Expensive test inputs built once per test run, shared by every module and every worker.

``make test`` runs the suite over several xdist workers, each a process with its own
session: a session-scoped fixture alone would still build a simulated campaign folder once
per worker. :func:`built_once` builds it once per *run*, under a lock in the temporary root
the workers share, and every caller gets the same pristine folder. Callers must not write
into it: take a copy (:func:`copy_of`) of what a test changes (products, a resumed journal).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tomllib
from importlib import resources
from pathlib import Path
from typing import Callable

DEFAULTS = resources.files("acquisition") / "defaults"


def shared_root(tmp_path_factory) -> Path:
    """The temporary directory every worker of this run sees (the base temp's parent under
    xdist, where each worker has its own base temp)."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "built-once"
    root.mkdir(parents=True, exist_ok=True)
    return root


def built_once(tmp_path_factory, key: str, build: Callable[[Path], None]) -> Path:
    """``root/key``, built by ``build(path)`` by whichever worker asks first; the others wait
    on the lock (an event, not a guess at how long building takes). A build that fails leaves
    no folder behind, so the next caller tries again and fails the same way."""
    root = shared_root(tmp_path_factory)
    target, done = root / key, root / f"{key}.done"
    with open(root / f"{key}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(target, ignore_errors=True)
            try:
                build(target)
            except BaseException:
                shutil.rmtree(target, ignore_errors=True)
                raise
            done.touch()
    return target


def copy_of(folder: Path, destination: Path) -> Path:
    """A copy of a shared folder that a test may change."""
    shutil.copytree(folder, destination)
    return destination


def demo_campaign_text(resolution: int | None = None) -> str:
    text = (DEFAULTS / "demo_campaign.toml").read_text()
    return text if resolution is None else text.replace("resolution = 8", f"resolution = {int(resolution)}")


def simulated_demo_folder(tmp_path_factory, resolution: int | None = None) -> Path:
    """The demo campaign (optionally at another grid resolution) run simulated on the demo
    rig: a complete, unprocessed campaign folder (no products/)."""

    def build(folder: Path) -> None:
        from acquisition.campaign import parse_campaign
        from acquisition.run.staged import run_campaign
        from drivers.rig import parse_rig

        rig = parse_rig(tomllib.loads((DEFAULTS / "demo_rig.toml").read_text()), "demo_rig.toml")
        text = demo_campaign_text(resolution)
        run_campaign(parse_campaign(tomllib.loads(text), "demo_campaign.toml", text), rig, folder, simulate=True)

    return built_once(tmp_path_factory, f"demo-R{resolution or 'default'}", build)
