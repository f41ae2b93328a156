"""gonio monitor under load: a simulated campaign's samples/s with 50 clients polling the page
against without them, in the same run.

    .venv/bin/python benchmarks/bench_monitor.py [--clients 50] [--poll-s 2] [--phase-s 2] [--phases 6]
                                                 [--resolution 28] [--speed 0] [--process]

The campaign runs in this process's main thread (a simulated bench, as fast as possible by
default: the runner is CPU-bound, the case most sensitive to the monitor); the monitor
serves it from a thread of the same process (``start_in_thread``; ``--process``: from a
process of its own, ``start_in_process``), as ``gonio run --monitor`` would. The clients
are threads of another process (like browsers elsewhere): each keeps a connection open and,
every ``--poll-s`` (0: as fast as it can), fetches ``/api/state`` and, like the page, each
image whose URL has changed. Clients are switched on and off in alternating phases of
``--phase-s`` seconds (off, on, off, on, ...); samples/s in each phase comes from the
runner's progress callback. The result is the ratio of the median samples/s with clients
to that without (target >= 0.9), and the requests served. No figure here is a test.
"""

from __future__ import annotations

import argparse
import http.client
import json
import multiprocessing as mp
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "acquisition"))


class _Stop(Exception):
    """Raised from the progress callback once every phase has run."""


def _client(port: int, poll_s: float, active, finished, counts, latencies, index: int) -> None:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    seen: dict[str, str] = {}
    n, lat = 0, []

    def fetch(path: str) -> bytes:
        nonlocal conn
        for _ in range(2):
            try:
                conn.request("GET", path)
                r = conn.getresponse()
                body = r.read()
                if r.status != 200:
                    raise RuntimeError(f"{path}: HTTP {r.status}")
                return body
            except (http.client.HTTPException, OSError):
                conn.close()
                conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        raise RuntimeError(f"{path}: no answer")

    while not finished.is_set():
        if not active.wait(0.05):
            continue
        t0 = time.perf_counter()
        state = json.loads(fetch("/api/state"))
        n += 1
        for name, url in (state.get("images") or {}).items():
            if seen.get(name) != url and not url.startswith("data:"):
                fetch(url)
                n += 1
                seen[name] = url
        lat.append(time.perf_counter() - t0)
        if poll_s:
            finished.wait(poll_s)
    conn.close()
    counts[index] = n
    latencies[index] = statistics.median(lat) if lat else 0.0


def clients_process(port: int, clients: int, poll_s: float, active, finished, out) -> None:
    counts, latencies = [0] * clients, [0.0] * clients
    threads = [threading.Thread(target=_client, args=(port, poll_s, active, finished, counts, latencies, i),
                                daemon=True)
               for i in range(clients)]
    for t in threads:
        t.start()
        time.sleep(0.01)  # not all in the same millisecond: browsers do not start in step either
    for t in threads:
        t.join()
    out.put({"requests": sum(counts), "median_poll_s": statistics.median(latencies)})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--poll-s", type=float, default=2.0, help="seconds between a client's polls (the page: 2)")
    ap.add_argument("--phase-s", type=float, default=2.0)
    ap.add_argument("--phases", type=int, default=6, help="phases with clients (as many without, interleaved)")
    ap.add_argument("--resolution", type=int, default=28, help="the campaign's grid resolution (enough samples)")
    ap.add_argument("--speed", type=float, default=0.0, help="simulated time speed (0: as fast as possible)")
    ap.add_argument("--process", action="store_true",
                    help="the monitor in a process of its own (start_in_process) instead of a thread of the runner's")
    args = ap.parse_args(argv)

    from campaign_examples import CAMPAIGN

    from acquisition.campaign import load_campaign
    from acquisition.monitor.server import start_in_process, start_in_thread
    from drivers.rig import load_rig
    from simulator.clock import VirtualClock

    try:
        from acquisition.run.staged import run_campaign
    except ImportError:  # before the rename
        from acquisition.session import run_campaign

    ctx = mp.get_context("spawn")
    active, finished, out = ctx.Event(), ctx.Event(), ctx.Queue()
    with tempfile.TemporaryDirectory(prefix="bench-monitor-") as tmp:
        tmp = Path(tmp)
        (tmp / "campaign.toml").write_text(CAMPAIGN.replace("resolution = 4", f"resolution = {args.resolution}"))
        folder = tmp / "run"
        folder.mkdir()
        url, stop = (start_in_process if args.process else start_in_thread)(folder, port=0)
        port = int(url.rsplit(":", 1)[1].split("/")[0])
        proc = ctx.Process(target=clients_process, args=(port, args.clients, args.poll_s, active, finished, out))
        proc.start()

        stamps: list[tuple[float, int, float, float]] = []  # wall, done, process CPU, the runner thread's CPU
        schedule = {"t0": None}
        total_phases = 2 * args.phases

        def progress(done, total, eta_s):
            now = time.perf_counter()
            stamps.append((now, done, time.process_time(), time.thread_time()))
            if schedule["t0"] is None:
                schedule["t0"] = now
            k = int((now - schedule["t0"]) / args.phase_s)
            if k >= total_phases:
                raise _Stop()
            if k % 2 == 1:
                active.set()
            else:
                active.clear()

        campaign, rig = load_campaign(tmp / "campaign.toml"), load_rig(ROOT / "tests" / "data" / "sim_rig.toml")
        try:
            run_campaign(campaign, rig, folder, simulate=True, progress=progress, clock=VirtualClock(speed=args.speed))
            print("the campaign ended before every phase had run: raise --resolution", file=sys.stderr)
        except _Stop:
            pass
        except Exception as exc:  # the runner wraps nothing in _Stop: it re-raises it as it is
            if not isinstance(exc.__cause__, _Stop):
                raise
        finished.set()
        active.set()
        served = out.get(timeout=60)
        proc.join(60)
        stop()

    t0 = schedule["t0"]
    rates = {"without": [], "with": []}
    others = {"without": [], "with": []}  # CPU of the process's other threads (the monitor) per wall second
    for k in range(total_phases):
        lo, hi = t0 + k * args.phase_s, t0 + (k + 1) * args.phase_s
        inside = [s for s in stamps if lo <= s[0] < hi]
        if len(inside) >= 2:
            which = "with" if k % 2 else "without"
            rates[which].append(len(inside) / args.phase_s)
            (w0, _, p0, r0), (w1, _, p1, r1) = inside[0], inside[-1]
            others[which].append(((p1 - p0) - (r1 - r0)) / (w1 - w0))
    without, with_ = statistics.median(rates["without"]), statistics.median(rates["with"])
    ratio = with_ / without
    print(f"monitor in {'a process of its own' if args.process else 'a thread of the runner'}; "
          f"campaign R = {args.resolution}, simulated speed {args.speed or 'as fast as possible'}; "
          f"{args.clients} clients polling every {args.poll_s:g} s in {args.phases} phases of {args.phase_s:g} s "
          f"(interleaved with as many without)")
    print(f"  samples/s without clients: {without:8.1f}   (phases: {', '.join(f'{r:.1f}' for r in rates['without'])})")
    print(f"  samples/s with clients:    {with_:8.1f}   (phases: {', '.join(f'{r:.1f}' for r in rates['with'])})")
    print(f"  ratio with / without:      {ratio:8.3f}   (target >= 0.9: {'met' if ratio >= 0.9 else 'NOT met'})")
    print(f"  CPU of the monitor's threads in the runner's process: "
          f"{max(0.0, 100 * statistics.median(others['with'])):.1f} % of a core with clients, "
          f"{max(0.0, 100 * statistics.median(others['without'])):.1f} % without")
    print(f"  requests served: {served['requests']}, a client's poll (state + changed images): "
          f"median {1000 * served['median_poll_s']:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
