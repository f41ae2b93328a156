"""What the monitor page shows of a campaign folder: its journal read incrementally and
read-only, and the state computed from it (:class:`Monitor`).

Reading the journal never gets in the runner's way: SQLite in WAL mode lets a reader see
every committed row while the writer goes on; :class:`JournalCache` opens the journal
read-only (``file:...?mode=ro``), reads the rows it has not seen yet in one short
transaction and closes it. :class:`Monitor` computes one refresh at a time (at most every
``refresh_s``), shared by every client; the heavier products (f_r of the samples, drawings)
are recomputed only when the journal has changed, at most every ``heavy_s``. The server
that serves it is :mod:`acquisition.monitor.server`.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import sqlite3
import tempfile
import threading
import time
import tomllib
import zlib
from pathlib import Path
from typing import Any

from acquisition.monitor.drawing import png_rgb, svg_arms, svg_plot
from acquisition.run import folder_lock

log = logging.getLogger(__name__)

JOURNAL_NAME = "journal.sqlite"  # acquisition.run.journal.JOURNAL_NAME, without importing the journal's deps
#: How often the page polls the state [s].
POLL_S = 2.0
#: Row kinds that are references (see acquisition.run.runner).
REFERENCE_KINDS = ("dark", "white", "drift")
DETECTOR_UNITS = {"keithley6485": "A", "newport1830c": "W", "simulated": "A"}

# ------------------------------------------------------------------------------------------
# Reading the journal (read-only, incremental)
# ------------------------------------------------------------------------------------------

def connect_read_only(path: Path, timeout_s: float = 1.0) -> sqlite3.Connection:
    """A read-only connection to a journal: it never writes, so it never blocks the runner.

    In a folder nobody can write (an archive, a read-only mount) no run can be adding rows:
    it is read as every reading command reads it (:meth:`Journal._connect_read_only`: nothing
    created, a ``-wal`` a killed run left included). Where a run may be writing, ``mode=ro``
    follows it live (through the ``-wal`` and ``-shm``)."""
    path = Path(path).resolve()
    if not os.access(path.parent, os.W_OK):
        from acquisition.run.journal import Journal  # only here: the monitor's start-up stays light

        return Journal._connect_read_only(path, check_same_thread=False)
    return sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True, timeout=timeout_s, isolation_level=None,
                           check_same_thread=False)


def _mean_std(readings) -> tuple[float | None, float | None, int]:
    vals = [v for vals in readings for v in vals if isinstance(v, (int, float)) and math.isfinite(v)]
    if not vals:
        return None, None, 0
    m = sum(vals) / len(vals)
    s = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
    return m, s, len(vals)


class JournalCache:
    """The rows of a folder's journal, read incrementally and read-only."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.path = self.folder / JOURNAL_NAME
        self.reset()

    def reset(self) -> None:
        self.meta: dict[str, str] = {}
        self.runs: list[dict] = []
        self.rows: list[dict] = []
        # kept up as rows come in, so that a refresh costs what is new, not the whole journal
        self.samples: list[dict] = []
        self.by_kind: dict[str, list[dict]] = {}
        self.run_walls: dict[int, list] = {}  # run_id -> [configurations, first wall epoch, last wall epoch]
        #: run_id -> [first step's start, last step's end] on the journal's clock: the runs'
        #: spans, whose sum is the hardware time (acquisition.run.folder.hardware_times)
        self.run_spans: dict[int, list] = {}
        self.configurations_done = 0  # sample rows, and the configurations each segment row covers
        self.last_seq = -1
        self.identity: tuple | None = None

    def refresh(self) -> bool:
        """Read what is new; True when something changed. Raises FileNotFoundError / ValueError."""
        if not self.path.is_file():
            self.reset()
            raise FileNotFoundError(f"no campaign journal ({JOURNAL_NAME}) in {self.folder}")
        try:
            conn = connect_read_only(self.path)
        except sqlite3.Error as exc:
            raise ValueError(f"{self.path.name} cannot be opened: {exc}") from None
        try:
            conn.execute("BEGIN")  # one snapshot for meta, runs and rows; a reader never blocks WAL writers
            try:
                meta = dict(conn.execute("SELECT key, value FROM meta"))
                cur = conn.execute("SELECT run_id, started_utc, stopped_utc, status, message FROM runs ORDER BY run_id")
                runs = [dict(zip([d[0] for d in cur.description], r)) for r in cur]
                identity = (meta.get("created_utc"), meta.get("campaign_fingerprint"))
                top = conn.execute("SELECT max(seq) FROM samples").fetchone()[0]
                if identity != self.identity or (top if top is not None else -1) < self.last_seq:
                    self.reset()  # another journal in its place (--new-run): start over
                cur = conn.execute("SELECT seq, kind, ordinal, config_index, phi_i, theta_i, phi_o, theta_o, joints, "
                                   "readings, t_start_s, t_end_s, wall_utc, run_id, device_state FROM samples "
                                   "WHERE seq > ? ORDER BY seq", (self.last_seq,))
                new = cur.fetchall()
            finally:
                conn.execute("COMMIT")
        except sqlite3.DatabaseError as exc:
            raise ValueError(f"{self.path.name} is not a readable campaign journal ({exc})") from None
        finally:
            conn.close()
        changed = bool(new) or meta != self.meta or runs != self.runs
        self.meta, self.runs, self.identity = meta, runs, identity
        for (seq, kind, ordinal, config_index, phi_i, theta_i, phi_o, theta_o, joints, readings, t0, t1, wall,
             run_id, device_state) in new:
            try:
                readings = json.loads(readings)
                joints = json.loads(joints)
            except (TypeError, ValueError):
                readings, joints = [], {}
            try:
                state = json.loads(device_state or "{}") or {}
                failed = state.get("failed_attempts", [])
                fly = state.get("fly") if kind == "segment" else None
                covered = len(fly.get("configurations", [])) if isinstance(fly, dict) else 1
            except (TypeError, ValueError, AttributeError):
                failed, covered = [], 1
            mean, std, n = _mean_std(readings)
            row = {"seq": seq, "kind": kind, "ordinal": ordinal, "config_index": config_index,
                   "phi_i": phi_i, "theta_i": theta_i, "phi_o": phi_o, "theta_o": theta_o,
                   "joints": joints if isinstance(joints, dict) else {}, "mean": mean, "std": std,
                   "n": n, "camera": any(isinstance(v, str) for vals in readings for v in vals),
                   "t_start_s": t0, "t_end_s": t1, "wall_utc": wall, "run_id": run_id,
                   "failed_attempts": [str(f) for f in failed] if isinstance(failed, list) else []}
            self.rows.append(row)
            self.by_kind.setdefault(kind, []).append(row)
            span = self.run_spans.setdefault(run_id, [t0, t1])
            span[0], span[1] = min(span[0], t0), max(span[1], t1)
            if kind in ("sample", "segment"):  # a fly scan's segment row covers several configurations
                if kind == "sample":
                    self.samples.append(row)
                self.configurations_done += covered
                epoch = _parse_epoch(wall)
                if epoch is not None:
                    w = self.run_walls.setdefault(run_id, [0, epoch, epoch])
                    w[0], w[2] = w[0] + covered, epoch
            self.last_seq = seq
        return changed

    def backup_to(self, folder: Path) -> None:
        """A consistent copy of the journal into ``folder`` (SQLite's backup, read-only on ours)."""
        src = connect_read_only(self.path)
        dst = sqlite3.connect(Path(folder) / JOURNAL_NAME)
        try:
            src.backup(dst)
        finally:
            dst.close()
            src.close()


#: Drawings sent inside the state (small, and new with every row).
INLINE_IMAGES = ("arms.svg", "drift.svg")

FILL_COLORS = {0: (214, 39, 40), 1: (31, 119, 180), 2: (140, 200, 240), 3: (235, 235, 235)}  # CellState order


# ------------------------------------------------------------------------------------------
# The state the page shows
# ------------------------------------------------------------------------------------------

def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _parse_epoch(iso: str | None) -> float | None:
    from datetime import datetime

    try:
        return datetime.fromisoformat(iso).timestamp() if iso else None
    except (TypeError, ValueError):
        return None


class Monitor:
    """What the page shows of one campaign folder, recomputed from its journal on demand.

    ``refresh_s``: the journal is looked at most this often (every client shares the
    result); ``heavy_s``: f_r, the slices and the matrix fill at most this often, and at most
    ``heavy_share`` of one core's time while a campaign runs (their cost grows with the
    journal: a long campaign gets them less often, never a slower runner).
    """

    def __init__(self, folder: str | Path, *, refresh_s: float = 2.0, heavy_s: float = 4.0, heavy_share: float = 0.02):
        self.folder = Path(folder).resolve()
        self.refresh_s, self.heavy_s, self.heavy_share = refresh_s, heavy_s, heavy_share
        self._heavy_cost_s = 0.0
        self._parsed_for: tuple | None = ()
        self._parsed: tuple = ({}, {}, {})
        self.cache = JournalCache(self.folder)
        self._refreshing = threading.Lock()
        self._state_json = b""
        self._state: dict[str, Any] = {}
        self._images: dict[str, tuple[str, bytes]] = {}
        self._checked = -math.inf
        self._heavy_at = -math.inf
        self._heavy_key: tuple | None = None
        self._heavy: dict[str, Any] = {}
        self.version = 0

    # -- shared, throttled refresh -------------------------------------------------------------
    def state_json(self) -> bytes:
        self._maybe_refresh()
        return self._state_json

    def image(self, name: str) -> tuple[str, bytes] | None:
        self._maybe_refresh()
        return self._images.get(name)

    def _maybe_refresh(self) -> None:
        if time.monotonic() - self._checked < self.refresh_s and self._state_json:
            return
        if not self._refreshing.acquire(blocking=not self._state_json):
            return  # another thread is refreshing: serve what there is
        try:
            if time.monotonic() - self._checked < self.refresh_s and self._state_json:
                return
            self._refresh()
            self._checked = time.monotonic()
        finally:
            self._refreshing.release()

    def _refresh(self) -> None:
        try:
            self.cache.refresh()
            state = self._compute()
        except (FileNotFoundError, ValueError) as exc:
            state = {"error": str(exc), "folder": str(self.folder)}
            self._images = {}
        except Exception as exc:  # a page, not a crash: say what went wrong
            log.warning("monitor: could not read %s: %s", self.folder, exc)
            log.debug("monitor: the error", exc_info=True)
            state = {"error": f"could not read the campaign: {type(exc).__name__}: {exc}", "folder": str(self.folder)}
            self._images = {}
        state["server_time_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        state["poll_s"] = POLL_S
        self.version += 1
        state["version"] = self.version
        self._state = state
        self._state_json = json.dumps(state, allow_nan=False, default=str).encode()

    # -- the numbers ---------------------------------------------------------------------------
    def _compute(self) -> dict[str, Any]:
        c = self.cache
        meta, rows = c.meta, c.rows
        if self._parsed_for != c.identity:  # the journal's texts, parsed once per journal
            self._parsed = (_toml(meta.get("campaign_text", "")), _toml(meta.get("rig_text", "")),
                            _json(meta.get("plan_summary")) or {})
            self._parsed_for = c.identity
        campaign, rig, summary = self._parsed
        planned = int(summary.get("to_measure") or 0)
        estimate_total = (summary.get("estimate_s") or {}).get("total_s")
        samples = c.samples
        done = c.configurations_done
        # the runs' spans summed (acquisition.run.folder.hardware_times): the time between a run and
        # its resume is not hardware time
        hardware_s = sum(b - a for a, b in c.run_spans.values())
        hw_per = hardware_s / done if done and hardware_s > 0 else None
        est_per = estimate_total / planned if estimate_total and planned else None
        # wall-clock pace of the latest run (what the ETA is about); the hardware pace otherwise
        n_run, wall_first, wall_last = c.run_walls[max(c.run_walls)] if c.run_walls else (0, 0.0, 0.0)
        wall_per = (wall_last - wall_first) / (n_run - 1) if n_run >= 3 and wall_last - wall_first >= 5 else None
        # the journal says "running" until its run ends; only a live holder of the folder's
        # lock makes it true (a SIGKILLed run leaves "running" in the journal)
        running = bool(c.runs) and c.runs[-1]["status"] == "running" and folder_lock.running(self.folder) is not None
        left = max(planned - done, 0)
        per = wall_per if wall_per is not None else hw_per if hw_per is not None else est_per
        eta_s = per * left if per is not None else None
        detector = rig.get("detector", {}).get("driver", "")
        unit = DETECTOR_UNITS.get(detector, "")
        sample_name = (campaign.get("campaign", {}).get("sample") or
                       " ".join(f"{k} {v}" for k, v in (rig.get("sample") or {}).items()) or "-")
        # where the arms are: the last row's joints, and the last configuration measured at
        current = next((r for r in reversed(rows[-50:]) if r["theta_i"] is not None), samples[-1] if samples else None)
        last_row = rows[-1] if rows else None
        state: dict[str, Any] = {
            "folder": str(self.folder),
            "campaign": meta.get("campaign_name", "-"), "rig": rig.get("rig", {}).get("name", "-"),
            "kinematics": rig.get("rig", {}).get("kinematics", "two-arm"), "sample": str(sample_name),
            "simulated": meta.get("simulated") == "True", "created_utc": meta.get("created_utc"),
            "detector": detector, "unit": unit,
            "done": done, "planned": planned, "fraction": done / planned if planned else None,
            "running": running, "finished": planned > 0 and done >= planned,
            "eta_s": eta_s if left else 0.0, "eta_basis": "wall clock of this run" if wall_per is not None else
            "hardware time" if hw_per is not None else "planner's estimate",
            "samples_per_h_wall": 3600 / wall_per if wall_per else None,
            "samples_per_h_hardware": 3600 / hw_per if hw_per else None,
            "per_sample_s_hardware": hw_per, "per_sample_s_wall": wall_per, "per_sample_s_estimate": est_per,
            "estimate_total_s": estimate_total,
            "current": None if current is None else {k: current[k] for k in (
                "seq", "kind", "ordinal", "phi_i", "theta_i", "phi_o", "theta_o", "wall_utc")},
            "joints": last_row["joints"] if last_row else {},
            "last_readings": [{k: r[k] for k in ("seq", "kind", "ordinal", "phi_i", "theta_i", "phi_o", "theta_o",
                                                   "mean", "std", "n", "wall_utc", "t_start_s")}
                              for r in rows[-12:][::-1]],
            "references": [{k: r[k] for k in ("seq", "kind", "ordinal", "mean", "std", "wall_utc", "t_start_s")}
                           for r in sorted((r for k in REFERENCE_KINDS for r in c.by_kind.get(k, [])[-30:]),
                                           key=lambda r: r["seq"])[-30:][::-1]],
            "reference_counts": {k: len(c.by_kind.get(k, [])) for k in REFERENCE_KINDS},
            "runs": c.runs,
            "faults": [r for r in c.runs if r["status"] == "fault"],
            "retries": [{"seq": r["seq"], "kind": r["kind"], "ordinal": r["ordinal"], "failed": r["failed_attempts"]}
                        for r in c.rows if r["failed_attempts"]][-20:],
        }
        whites = [r for k in ("white", "drift") for r in c.by_kind.get(k, []) if r["mean"] is not None]
        if whites and whites[0]["mean"]:
            w0, t0 = whites[0]["mean"], whites[0]["t_start_s"]
            state["drift_percent"] = 100 * (whites[-1]["mean"] / w0 - 1)
            drift = [((r["t_start_s"] - t0) / 60, 100 * (r["mean"] / w0 - 1)) for r in whites]
        else:
            state["drift_percent"], drift = None, []
        images: dict[str, tuple[str, bytes]] = {}
        phi_i, theta_i, phi_o, theta_o = ([current[k] for k in ("phi_i", "theta_i", "phi_o", "theta_o")] if current
                                          else [None] * 4)
        images["arms.svg"] = ("image/svg+xml", svg_arms(phi_i, theta_i, phi_o, theta_o, state["joints"]).encode())
        images["drift.svg"] = ("image/svg+xml", svg_plot(
            [(f"{whites[0]['kind'] if whites else 'white'} readings", drift)], css_id="drift-svg",
            title="lamp drift: white readings relative to the first",
            xlabel="hardware time since the first white [min]", ylabel="drift [%]").encode())
        self._heavy_products(campaign, summary, samples, state, images)
        state["products"] = self._products()
        # the drawings that change with every row come inline (no request of their own: a poll is
        # one request); the others by a URL that changes with their content only
        state["images"] = {name: f"data:{ctype};base64,{base64.b64encode(data).decode()}" if name in INLINE_IMAGES
                           else f"/img/{name}?v={zlib.crc32(data):08x}" for name, (ctype, data) in images.items()}
        self._images = images
        return state

    def _heavy_products(self, campaign: dict, summary: dict, samples: list, state: dict, images: dict) -> None:
        """f_r (or raw readings), slices in the plane of incidence, matrix fill: recomputed only
        when the journal has changed, at most every ``heavy_s``."""
        key = (self.cache.identity, len(samples), len(self.cache.rows))
        wait_s = max(self.heavy_s, self._heavy_cost_s / self.heavy_share if self.heavy_share else 0.0)
        if key != self._heavy_key and (time.monotonic() - self._heavy_at >= wait_s or not self._heavy or
                                       state["finished"] or not state["running"]):
            self._heavy_key, self._heavy_at = key, time.monotonic()
            t0 = time.thread_time()
            try:
                self._heavy = self._compute_heavy(campaign, samples, state["unit"])
            except Exception as exc:
                log.warning("monitor: slices of %s: %s", self.folder, exc)
                log.debug("monitor: the error", exc_info=True)
                self._heavy = {"values_basis": f"none ({type(exc).__name__}: {exc})", "images": {}}
            self._heavy_cost_s = time.thread_time() - t0
        state["values_basis"] = self._heavy.get("values_basis")
        state["fill"] = self._heavy.get("fill")
        state["slices_count"] = self._heavy.get("slices_count", 0)
        images.update(self._heavy.get("images", {}))

    def _compute_heavy(self, campaign: dict, samples: list, unit: str) -> dict:
        import numpy as np

        out: dict[str, Any] = {"images": {}}
        values, basis, ylabel = None, "", ""
        if samples and not any(r["camera"] for r in samples):
            values, why = self._f_r(len(samples))
            if values is not None:
                basis, ylabel = ("f_r from acquisition.reduction.reduce.load_samples "
                                 "(dark-corrected, white-normalized)", "f_r [1/sr]")
            else:
                values = np.array([np.nan if r["mean"] is None else r["mean"] for r in samples])
                basis, ylabel = (f"raw readings (mean of repeats), not f_r: {why}",
                                 f"reading [{unit or 'detector units'}]")
        elif samples:
            basis = "camera captures: f_r after gonio process (not decoded live)"
        out["values_basis"] = basis
        grid = campaign.get("grid", {})
        R = grid.get("resolution")
        max_zenith = float(grid.get("max_zenith_deg", 90.0))
        tol = 180.0 / R if isinstance(R, int) and R > 0 else 5.0
        series: dict[float, list] = {}
        if values is not None:
            for r, v in zip(samples, values):
                if None in (r["phi_i"], r["theta_i"], r["phi_o"], r["theta_o"]) or not np.isfinite(v):
                    continue
                d = _wrap(r["phi_o"] - r["phi_i"])
                if r["theta_o"] < 1e-6:
                    x = 0.0
                elif abs(abs(d) - 180) <= tol:
                    x = r["theta_o"]  # forward: the specular side
                elif abs(d) <= tol:
                    x = -r["theta_o"]  # back towards the light
                else:
                    continue
                series.setdefault(round(r["theta_i"], 1), []).append((x, float(v)))
        lines = [(f"θi {ti:g}°", sorted(pts)) for ti, pts in sorted(series.items())]
        out["slices_count"] = sum(len(p) for _, p in lines)
        out["images"]["slices.svg"] = ("image/svg+xml", svg_plot(
            lines, css_id="slices-svg", title="slices in the plane of incidence (samples so far)",
            xlabel="θo [deg] (negative: back towards the light)", ylabel=ylabel or "value").encode())
        if isinstance(R, int) and R > 0 and samples:
            from processing.matrix import BRDFMatrix, CellState

            ok = [r for r in samples if None not in (r["phi_i"], r["theta_i"], r["phi_o"], r["theta_o"])]
            m = BRDFMatrix.from_samples(R, [r["phi_i"] for r in ok], [r["theta_i"] for r in ok],
                                        [r["phi_o"] for r in ok], [r["theta_o"] for r in ok], np.ones(len(ok)),
                                        isotropic=bool(campaign.get("symmetry", {}).get("isotropic")),
                                        reciprocal=bool(campaign.get("symmetry", {}).get("reciprocal")),
                                        max_zenith_deg=max_zenith)
            out["fill"] = {"measured": m.fraction(CellState.MEASURED), "symmetry": m.fraction(CellState.SYMMETRY),
                           "missing": m.fraction(CellState.MISSING), "empty": m.fraction(CellState.EMPTY),
                           "cells": int(m.state.size), "n": int(m.state.shape[0])}
            lut = np.zeros((256, 3), dtype=np.uint8)
            for s, rgb in FILL_COLORS.items():
                lut[int(s)] = rgb
            img = lut[m.state]
            scale = max(1, 384 // m.state.shape[0])
            img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
            out["images"]["fill.png"] = ("image/png", png_rgb(np.ascontiguousarray(img)))
        return out

    def _f_r(self, n_samples: int):
        """f_r of the samples so far from a consistent copy of the journal (load_samples opens
        a journal read-write, so it gets a copy, never the runner's file); (values, None) or
        (None, why not)."""
        import numpy as np

        if not any(r["kind"] in ("white", "drift") for r in self.cache.rows):
            return None, "no white reference yet"
        try:
            from acquisition.reduction.reduce import load_samples
        except ImportError as exc:
            return None, f"acquisition.reduction.reduce unavailable ({exc})"
        with tempfile.TemporaryDirectory(prefix="gonio-monitor-") as tmp:
            self.cache.backup_to(Path(tmp))
            try:
                white = self._white_calibration(Path(tmp)) if "drift" in self.cache.by_kind else None
                s = load_samples(tmp, white=white)
            except Exception as exc:  # e.g. the white calibration's copy is gone
                return None, f"load_samples: {exc}"
        f = np.where(s.brdf.valid, s.brdf.f_r, np.nan) if hasattr(s.brdf, "valid") else s.brdf.f_r
        f = np.asarray(f, dtype=float).reshape(-1)
        if f.size < n_samples:  # the copy is newer than our rows: align by position
            return None, "journal changed while reading"
        return f[:n_samples], None

    def _white_calibration(self, copy: Path):
        """The white calibration a ``white_mode = "calibration"`` run's rows name (its copy in
        ``DIR/calibrations``: the absolute scale of its drift rows), or None."""
        from acquisition.run.journal import Journal
        from calibration.flatfield import load_white

        with Journal.open(copy) as j:
            first = next(j.rows(), None)
        ids = [i for i in (first.calibration_ids if first is not None else []) if i.startswith("white-")]
        path = self.folder / "calibrations" / f"{ids[0]}.toml" if ids else None
        return load_white(path) if path is not None and path.is_file() else None

    def _products(self) -> dict | None:
        products = self.folder / "products"
        if not products.is_dir():
            return None
        out: dict[str, Any] = {"figures": [], "report": (products / "report.md").is_file()}
        figures = products / "figures"
        if figures.is_dir():
            out["figures"] = sorted(p.name for p in figures.glob("*.png") if _inside(p, self.folder))
        manifest = _json_file(products / "manifest.json")
        summary = manifest.get("summary", {}) if isinstance(manifest, dict) else {}
        fac = summary.get("factorization") or {}
        out["summary"] = {k: summary.get(k) for k in ("campaign", "samples", "resolution", "cells", "seconds")}
        out["factorization"] = {k: fac.get(k) for k in ("parametrization", "domain", "fit", "method", "terms",
                                                          "relative_error", "sample_error", "why")}
        out["candidates"] = [{k: c.get(k) for k in ("parametrization", "domain", "fit", "method", "terms",
                                                     "relative_error", "sample_error", "seconds", "note")}
                             for c in fac.get("candidates", []) if isinstance(c, dict)]
        return out


def _toml(text: str) -> dict:
    try:
        return tomllib.loads(text) if text else {}
    except tomllib.TOMLDecodeError:
        return {}


def _json(text: str | None):
    try:
        return json.loads(text) if text else None
    except ValueError:
        return None


def _json_file(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _inside(path: Path, folder: Path) -> bool:
    try:
        return path.resolve().is_relative_to(folder)
    except (OSError, RuntimeError):
        return False
