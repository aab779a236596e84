"""District benchmark: the ``helsinki-district`` tile planned serially and on a local Ray, by size.

Run: ``.venv/bin/python benchmarks/bench_district.py [--sizes 50,100,200] [--serial-sizes 200]
[--report none]``. Each run is the real command in a fresh process (``archcapture plan SITE -o OUT
--no-resume``), on a site file that selects the N buildings nearest the tile's origin (a compact
sub-district; every other building of the tile stays an obstacle). Printed per run: wall time,
buildings per minute, the planning time summed over buildings and per building, peak memory
(the driver's RSS, the largest worker's, and the whole process tree's at once, sampled every
0.5 s from /proc), failures; then the speed-up of Ray over serial where both ran, and the load
average at the start and end (the machine has 2 cores, shared).

Per-building settings: ``--report none`` by default (the survey and flight plans, no report):
a district's first pass needs the plans, the per-building report's 3-D check doubles the time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missions.site import read_tile  # noqa: E402

TILE = ROOT / "examples" / "sites" / "helsinki-district" / "site.yaml"


def nearest_targets(n: int) -> list[str]:
    """The ``n`` buildings whose footprint centres are nearest the tile's origin."""
    geo = read_tile(TILE)
    assert geo is not None
    ranked = sorted(
        geo.buildings, key=lambda b: (math.hypot(b.footprint.centroid.x, b.footprint.centroid.y), b.id)
    )
    return [b.id for b in ranked[:n]]


def site_for(targets: list[str], folder: Path) -> Path:
    """The tile's site file with ``targets: {in: [...]}`` (paths made absolute)."""
    text = TILE.read_text(encoding="utf-8")
    for name in ("building.geojson", "obstacles.geojson"):
        text = text.replace(f": {name}", f": {TILE.parent / name}")
    site = folder / f"district-{len(targets)}.yaml"
    site.write_text(text + f"targets:\n  in: {json.dumps(targets)}\n", encoding="utf-8")
    return site


def _tree(pid: int) -> list[int]:
    """``pid`` and every descendant (Ray's GCS, raylet and workers are the driver's descendants)."""
    children: dict[int, list[int]] = {}
    for proc in Path("/proc").iterdir():
        entry = proc.name
        if not entry.isdigit():
            continue
        try:
            with (proc / "stat").open(encoding="utf-8") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def _rss_mb(pid: int) -> tuple[float, str]:
    try:
        with Path(f"/proc/{pid}/status").open(encoding="utf-8") as f:
            fields = dict(line.split(":", 1) for line in f if ":" in line)
        with Path(f"/proc/{pid}/cmdline").open("rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        return float(fields.get("VmRSS", "0 kB").split()[0]) / 1024.0, cmd
    except OSError:
        return 0.0, ""


class Memory(threading.Thread):
    """Samples the RSS of a process tree: the driver's, the largest worker's and the whole tree's peaks."""

    def __init__(self, pid: int) -> None:
        super().__init__(daemon=True)
        self.pid, self.stop = pid, threading.Event()
        self.driver = self.worker = self.total = 0.0

    def run(self) -> None:
        while not self.stop.is_set():
            total = 0.0
            for p in _tree(self.pid):
                rss, cmd = _rss_mb(p)
                total += rss
                if p == self.pid:
                    self.driver = max(self.driver, rss)
                elif "default_worker" in cmd or "ray::" in cmd:
                    self.worker = max(self.worker, rss)
            self.total = max(self.total, total)
            self.stop.wait(0.5)


def run_once(site: Path, out: Path, *, serial: bool, report: str) -> dict[str, object]:
    """One real ``archcapture plan`` of the district; its wall time, memory and district.json totals."""
    command = [sys.executable, "-m", "archcapture", "plan", str(site), "-o", str(out), "--report", report]
    command += ["--no-resume", "--no-progress"] + (["--serial"] if serial else [])
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    memory = Memory(proc.pid)
    memory.start()
    _, err = proc.communicate()
    wall = time.perf_counter() - t0
    memory.stop.set()
    memory.join()
    data = json.loads((out / "district.json").read_text(encoding="utf-8"))
    totals = data["totals"]
    finished = sorted(r["finished_s"] for r in data["buildings"].values() if "finished_s" in r)
    timeline = {str(k): finished[k - 1] for k in (50, 100, 200) if len(finished) >= k}
    return {
        "engine": totals["engine"],
        "n": totals["buildings"],
        "wall_s": round(wall, 1),
        "buildings_per_min": round(60.0 * totals["buildings"] / wall, 1),
        "plan_s_sum": totals["plan_s_sum"],
        "plan_s_per_building": totals["plan_s_per_building"],
        "failed": totals["failed"],
        "photos": totals["photos"],
        "flights": totals["flights"],
        "vehicle_days": totals["vehicle_days"],
        "rss_driver_mb": round(memory.driver),
        "rss_worker_max_mb": round(memory.worker),
        "rss_tree_peak_mb": round(memory.total),
        "finished_at": timeline,  # seconds (since the runner started) when the 50th, 100th, 200th was done
        "exit": proc.returncode,
        "stderr_tail": err.strip().splitlines()[-1:] if proc.returncode not in (0, 3) else [],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="50,100,200", help="district sizes planned on Ray")
    parser.add_argument("--serial-sizes", default="200", help="sizes also planned serially (the baseline)")
    parser.add_argument("--report", default="none", choices=("none", "fast", "full"))
    parser.add_argument("--keep", help="keep the outputs in this folder")
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s]
    serial_sizes = [int(s) for s in args.serial_sizes.split(",") if s]
    folder = Path(args.keep or tempfile.mkdtemp(prefix="bench-district-"))
    folder.mkdir(parents=True, exist_ok=True)
    print(f"load average at start: {os.getloadavg()[0]:.2f} (cpus: {os.cpu_count()})", flush=True)
    rows = []
    for n in sorted(set(sizes) | set(serial_sizes)):
        site = site_for(nearest_targets(n), folder)
        for serial in (True, False):
            if (serial and n not in serial_sizes) or (not serial and n not in sizes):
                continue
            row = run_once(
                site, folder / f"out-{n}-{'serial' if serial else 'ray'}", serial=serial, report=args.report
            )
            row["load_after"] = round(os.getloadavg()[0], 2)
            rows.append(row)
            print(json.dumps(row), flush=True)
    print()
    print(
        "| buildings | engine | wall s | buildings/min | plan s/building | failed "
        "| driver MB | worker MB | tree MB |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n']} | {r['engine']} | {r['wall_s']} | {r['buildings_per_min']} | "
            f"{r['plan_s_per_building']} | "
            f"{r['failed']} | {r['rss_driver_mb']} | {r['rss_worker_max_mb']} | {r['rss_tree_peak_mb']} |"
        )
    for n in serial_sizes:
        serial = next((r for r in rows if r["n"] >= n and "serial" in str(r["engine"]) and r["n"] == n), None)
        ray = next((r for r in rows if r["n"] == n and "ray" in str(r["engine"])), None)
        if serial and ray:
            print(
                f"speed-up at {n} buildings: "
                f"{float(serial['wall_s']) / float(ray['wall_s']):.2f}x (serial / Ray)"
            )
    for r in rows:
        print(f"{r['engine']}, {r['n']} buildings: the 50th / 100th / 200th done after {r['finished_at']} s")
    print(f"load average at end: {os.getloadavg()[0]:.2f}; outputs in {folder}")


if __name__ == "__main__":
    main()
