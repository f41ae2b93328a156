"""A campaign folder: plan it, run it (or resume it), report on it, export it.

This is the scripted API the CLI is built on:

>>> from acquisition import load_campaign, load_rig, make_plan, run_campaign
>>> result = run_campaign(load_campaign("paint.toml"), load_rig("bench.toml"), "out/paint", simulate=True)

A folder holds one campaign: ``journal.sqlite`` (the samples), ``captures/`` (camera files),
``campaign.toml`` and ``rig.toml`` as run. Running again on the folder resumes; a folder of
a different (or changed) campaign is refused unless ``new_run=True``, which moves the old
journal and captures aside (nothing is deleted).
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from acquisition.campaign import Campaign
from acquisition.planner import Plan
from acquisition.run.journal import Journal, utc_now, write_file_atomically
from drivers.rig import RigConfig, dump_rig

log = logging.getLogger(__name__)


def software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gonio")
    except PackageNotFoundError:
        return "0+unknown"


@dataclass(frozen=True)
class RunResult:
    """What a call of :func:`run_campaign` did. ``hardware_s``: the hardware time of this
    session (its runs' spans, :func:`hardware_times`); ``campaign_hardware_s``: that of every
    session of the campaign so far (the same for a run that did not resume)."""

    folder: Path
    steps_taken: int
    samples_done: int
    samples_planned: int
    hardware_s: float
    campaign_hardware_s: float = 0.0


def runs_so_far(journal: Journal) -> int:
    """The journal's last run id (0: none yet): the runs after it are this session's
    (:func:`run_result`)."""
    return int(journal.conn.execute("SELECT coalesce(max(run_id), 0) FROM runs").fetchone()[0])


def hardware_times(journal: Journal, since_run: int = 0) -> tuple[float, float]:
    """(the runs after ``since_run``, all runs) hardware time [s]: each run's span, from its
    first step's start to its last step's end, summed over runs.

    A duration whatever the journal's clock: a real bench stamps epoch seconds, a simulated
    one its virtual clock (which a resume continues). The time between runs — the bench idle
    until a run is resumed — is not hardware time and is not counted."""
    spans = journal.conn.execute("SELECT run_id, max(t_end_s) - min(t_start_s) FROM samples GROUP BY run_id").fetchall()
    session = sum(span for run, span in spans if run > since_run)
    return float(session), float(sum(span for _, span in spans))


def run_result(folder: str | Path, journal: Journal, taken: int, done: int, planned: int, since_run: int) -> RunResult:
    """The :class:`RunResult` of a session whose runs came after run ``since_run``
    (:func:`runs_so_far` when the session started)."""
    session, total = hardware_times(journal, since_run)
    return RunResult(Path(folder), taken, done, planned, session, total)


def _reorder(plan: Plan, order: list[int]) -> Plan:
    """The plan in a journal's stored order (the same configurations, or a refusal)."""
    pos = {int(g): i for i, g in enumerate(plan.grid_index)}
    if sorted(pos) != sorted(order):
        raise ValueError("the rig now plans different configurations than the journal's run "
                         "(limits or geometry changed); use --new-run to move the old run aside")
    idx = np.array([pos[g] for g in order], dtype=np.int64)
    return replace(plan, phi_i=plan.phi_i[idx], theta_i=plan.theta_i[idx], phi_o=plan.phi_o[idx],
                   theta_o=plan.theta_o[idx], joints={k: v[idx] for k, v in plan.joints.items()},
                   grid_index=plan.grid_index[idx])


#: What a run keeps in its folder; its products/ describe it, so they go with it.
RUN_FILES = ("journal.sqlite", "journal.sqlite-wal", "journal.sqlite-shm", "captures", "campaign.toml", "rig.toml",
             "products", "calibrations")  # calibrations: the copies of those in force (run_campaign)

#: Where a real run moves the dry run it finds in its folder.
DRY_RUN = "dry-run"


def _move_aside(folder: Path, aside: Path | None = None) -> Path:
    """Move the run in ``folder`` into ``aside`` (default: a new ``previous-<UTC time>``)."""
    if aside is None:
        aside = folder / f"previous-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}"
    aside.mkdir()
    for name in RUN_FILES:
        if (folder / name).exists():
            shutil.move(str(folder / name), str(aside / name))
    log.info("moved the previous run to %s", aside)
    return aside


def check_sample(rig: RigConfig) -> None:
    """A bad ``[sample]`` is an error in the rig file, found before anything is written
    (``gonio run`` and ``gonio plan`` both check it: the rig is validated whole)."""
    if rig.sample is not None:
        from simulator.sample import sample_from_table

        sample_from_table(rig.sample, rig.path)


def rig_fingerprint(rig: RigConfig) -> str:
    """SHA-256 of the rig as run, without its serial ports (emulators get new ptys each time)."""
    import hashlib

    anonymous = rig.with_ports({key: "-" for key in rig.serial_ports()})
    return hashlib.sha256(dump_rig(anonymous).encode()).hexdigest()


def resumable_meta(folder: str | Path, campaign: Campaign, rig: RigConfig, simulate: bool,
                   new_run: bool) -> dict | None:
    """The meta of the folder's journal when :func:`open_folder` will resume it (same
    campaign, rig and mode, no ``new_run``); None when it will start afresh."""
    if new_run or not Journal.path_in(Path(folder)).exists():
        return None
    with Journal.open(Path(folder)) as j:
        meta = j.meta()
    return None if _mismatch(meta, campaign, rig, simulate) else meta


def _mismatch(meta: dict, campaign: Campaign, rig: RigConfig, simulate: bool) -> str | None:
    """Why the journal's run cannot be resumed by this one, or None."""
    if meta.get("campaign_fingerprint") != campaign.fingerprint:
        return f"holds campaign {meta.get('campaign_name')!r} from a different or changed campaign file"
    if meta.get("rig_fingerprint", rig_fingerprint(rig)) != rig_fingerprint(rig):
        return "was run on a different or changed rig (limits, offsets, geometry or devices)"
    if meta.get("simulated", str(simulate)) != str(simulate):
        return f"holds a {'simulated' if meta.get('simulated') == 'True' else 'real'} run"
    return None


def open_folder(folder: str | Path, campaign: Campaign, rig: RigConfig, plan: Plan, *, new_run: bool = False,
                simulate: bool = False) -> tuple[Journal, Plan]:
    """The folder's journal, created or checked against this campaign, rig and mode.

    A journal of a different or changed campaign, of another rig (limits, offsets, devices:
    anything but the ports), or a real run where a simulated one is asked for, is refused —
    resuming would mix incompatible samples — unless ``new_run``, which moves it aside. A
    real run that finds a dry run (simulated) in its folder moves it into ``DIR/dry-run/``
    (replacing an older dry run there) and starts afresh: a real run never mixes with
    simulated rows, and the README's "dry run first, then the real one, same folder" works.
    Nothing is written before the rig's ``[sample]`` has been validated.
    """
    folder = Path(folder)
    check_sample(rig)
    if Journal.path_in(folder).exists() and not (new_run and Journal.is_empty(folder)):  # an empty one: started anew
        with Journal.open(folder) as j:
            meta = j.meta()
        if meta.get("simulated") == "True" and not simulate:
            dry = folder / DRY_RUN
            if dry.exists():
                shutil.rmtree(dry)
            log.warning("%s held a dry run: moved to %s; the real run starts afresh", folder, _move_aside(folder, dry))
        else:
            mismatch = _mismatch(meta, campaign, rig, simulate)
            if mismatch and not new_run:
                raise ValueError(f"{folder}: {mismatch}; refusing to mix them "
                                 "(use --new-run to move the old run aside)")
            if mismatch or new_run:
                _move_aside(folder)
            else:
                journal = Journal.open(folder)
                return journal, _reorder(plan, json.loads(journal.meta()["plan_order"]))
    folder.mkdir(parents=True, exist_ok=True)
    if campaign.text:
        write_file_atomically(folder / "campaign.toml", campaign.text.encode())
    write_file_atomically(folder / "rig.toml", dump_rig(rig).encode())
    journal = Journal.create(folder, {
        "campaign_fingerprint": campaign.fingerprint,
        "campaign_name": campaign.name,
        "campaign_text": campaign.text,
        "rig_text": dump_rig(rig),
        "software_version": software_version(),
        "created_utc": utc_now(),
        "rig_fingerprint": rig_fingerprint(rig),
        "simulated": str(simulate),
        "plan_order": json.dumps([int(g) for g in plan.grid_index]),
        "plan_summary": json.dumps(plan.summary()),
    })
    return journal, plan


def recorded_white(folder: Path, campaign: Campaign, rig: RigConfig, simulate: bool):
    """The white calibration the rows of the resumable run in ``folder`` were measured
    against (its copy in ``DIR/calibrations``), or None (no such run, or no white)."""
    from calibration.files import calibrations_folder
    from calibration.flatfield import load_white

    if not Journal.path_in(folder).exists():
        return None
    with Journal.open(folder) as j:
        if _mismatch(j.meta(), campaign, rig, simulate):
            return None  # not resumed (refused, or a dry run moved aside)
        first = next(j.rows(), None)
    ids = [] if first is None else [i for i in first.calibration_ids if i.startswith("white-")]
    if not ids:
        return None
    path = calibrations_folder(folder) / f"{ids[0]}.toml"
    if not path.is_file():
        raise ValueError(f"{folder}: its rows were measured against white calibration {ids[0]}, whose copy "
                         f"{path} is gone; resume with --calibration for that file")
    return load_white(path)


def read_calibrations(paths) -> list:
    """(calibration file, its text) for each path, checked against its id."""
    from calibration.files import read_calibration

    out = []
    for path in paths:
        cal = read_calibration(path)
        out.append((cal, Path(path).read_text(encoding="utf-8")))
    return out


def white_calibration(in_force: list):
    """The white calibration among those in force (None: none); two are a contradiction."""
    whites = [cal for cal, _ in in_force if cal.kind == "white"]
    if len(whites) > 1:
        raise ValueError(f"--calibration: two white calibrations ({', '.join(str(c.path) for c in whites)}); give one")
    if not whites:
        return None
    from calibration.flatfield import load_white

    return load_white(whites[0].path)


def calibrations_in_force(folder: Path, in_force: list, white=None) -> list[str]:
    """Keep copies of the calibrations in force in the folder (:func:`_keep_calibrations`) and
    return the ids every row records: theirs, and the white calibration's when it is not among
    them (a resumed run's recorded white, kept already)."""
    _keep_calibrations(Path(folder), in_force)
    ids = [cal.id for cal, _ in in_force]
    if white is not None and white.id not in ids:
        ids.append(white.id)
    return ids


def _keep_calibrations(folder: Path, in_force: list) -> None:
    """Copies of the calibrations in force, as ``DIR/calibrations/<id>.toml``: ``gonio process``
    finds them there by the ids the journal records, however the originals are moved or renamed
    later (an id names its content, so a copy never goes stale)."""
    from calibration.files import calibrations_folder, write_text_atomically

    for cal, text in in_force:
        path = calibrations_folder(folder) / f"{cal.id}.toml"
        if not path.exists():
            write_text_atomically(path, text)


def folder_status(folder: str | Path) -> dict:
    """Campaign, progress, last sample, faults and estimated time left of a folder."""
    with Journal.open(Path(folder), read_only=True) as j:
        meta = j.meta()
        summary = json.loads(meta["plan_summary"])
        flown = sum(len(rec["configurations"]) for _, rec in j.segments())  # a fly scan's segments
        done = j.count("sample") + flown
        last = j.last("sample")
        hardware_s = hardware_times(j)[1]  # the runs' spans: not the nights between them
        runs = j.runs()
    planned = summary["to_measure"]
    left = None
    if done and hardware_s > 0:
        left = hardware_s / done * (planned - done)
    elif planned:
        left = summary["estimate_s"]["total_s"]
    return {"campaign": meta["campaign_name"], "done": done, "planned": planned,
            "last_sample": None if last is None else {"ordinal": last.ordinal, "phi_i_deg": last.phi_i,
                                                       "theta_i_deg": last.theta_i, "phi_o_deg": last.phi_o,
                                                       "theta_o_deg": last.theta_o, "readings": last.readings},
            "faults": [r for r in runs if r["status"] == "fault"],
            "runs": runs, "estimated_left_s": left}

