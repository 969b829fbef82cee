"""The app's 40 Hz loop under load (not a test: timings depend on the machine and its load).

    .venv/bin/python scripts/bench_app_loop.py [--scenario three-segment-mid-x] [--obstacles 2]
        [--seconds 30] [--browser]

Starts the app (its loop thread, playing at once) on a built-in scenario,
adds obstacles through the app's own Add button action until there are
``--obstacles`` (the second one moving across the body), optionally connects
one headless browser (Debian's chromium through playwright, ``--browser``),
lets it run ``--seconds`` of wall time and prints: the loop's iterations and
late ticks (an iteration that ended after its next deadline,
app.loop.LoopThread), the measured rate, and the cost of a tick: the
simulation step and the scene update (mean, 95th percentile, largest, ms),
and of a whole loop iteration, in wall time and in the loop thread's own CPU
time (what the iteration costs without the waits for a core that a loaded
machine adds).
"""

from __future__ import annotations

import argparse
import socket
import statistics
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.application import App  # noqa: E402
from continuum.params import ObstacleSpec  # noqa: E402
from continuum.scenarios import load_scenario  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--no-first-run", "--disable-sync", "--disable-dev-shm-usage",
    "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]  # fmt: skip
#: The obstacles added after the scenario's own: one crossing the upper body along +x.
EXTRA = ObstacleSpec(radius=0.006, position=(-0.07, -0.004, 0.08), velocity=(0.01, 0.0, 0.0))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ms(xs, p=None) -> float:
    """The mean (p None) or the p-quantile of durations in s, in ms."""
    if not xs:
        return 0.0
    if p is None:
        return 1000.0 * statistics.fmean(xs)
    s = sorted(xs)
    return 1000.0 * s[int(p * (len(s) - 1))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="three-segment-mid-x")
    ap.add_argument("--obstacles", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--browser", action="store_true", help="connect one headless chromium")
    args = ap.parse_args(argv)

    sc = load_scenario(args.scenario)
    out = Path(tempfile.mkdtemp(prefix="bench-app-loop-"))
    app = App(sc, port=free_port(), output_dir=out, seed=1, autostart=True)
    # keep every tick's times (the app keeps the last 200 for its read-out)
    app.step_times, app.scene_times = deque(), deque()
    iterations: list = []
    cpu: list = []
    body = app.loop.body

    def timed() -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        body()
        iterations.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)

    app.loop.body = timed
    step_cpu: list = []
    scene_cpu: list = []

    def cpu_timed(fn, into):
        def call(*a, **kw):
            c0 = time.thread_time()
            try:
                return fn(*a, **kw)
            finally:
                into.append(time.thread_time() - c0)

        return call

    app.sim.step = cpu_timed(app.sim.step, step_cpu)
    app.scene.update = cpu_timed(app.scene.update, scene_cpu)
    for _ in range(max(0, args.obstacles - len(sc.obstacles))):
        app.add_obstacle(EXTRA)
        app.iterate()  # applied on this thread before the loop starts
    app.start()
    pw = browser = None
    try:
        if args.browser:
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1100, "height": 700})
            page.set_default_timeout(120_000)
            page.goto(app.url)
            page.wait_for_selector("canvas", timeout=120_000)
        # measure from here: the first tick in this window
        app.step_times.clear()
        app.scene_times.clear()
        for xs in (iterations, cpu, step_cpu, scene_cpu):
            xs.clear()
        late0, ticks0, t0 = app.loop.late_ticks, app.ticks, time.monotonic()
        end = t0 + args.seconds
        while time.monotonic() < end:
            if browser is not None:
                page.wait_for_timeout(200)  # playwright delivers its events meanwhile
            else:
                time.sleep(0.2)
        span = time.monotonic() - t0
        late, ticks = app.loop.late_ticks - late0, app.ticks - ticks0
        steps, scenes, its, its_cpu = list(app.step_times), list(app.scene_times), list(iterations), list(cpu)
        steps_cpu, scenes_cpu = list(step_cpu), list(scene_cpu)
        segments = app.sim.scenario.robot.n_segments
        obstacles = len(app.sim.obstacle_info())
        error = app.error
    finally:
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        app.stop()
    print(
        f"scenario {args.scenario}: {segments} segments, {obstacles} obstacles, planner {sc.planner}, "
        f"{'one headless browser' if args.browser else 'no browser'}, {span:.1f} s"
    )
    share = 100 * late / max(ticks, 1)
    print(f"ticks {ticks} ({ticks / span:.1f}/s, target {1 / app.dt:.0f}), late ticks {late} ({share:.1f} %)")
    print("| part | mean (ms) | p95 (ms) | max (ms) |")
    print("|---|---|---|---|")
    rows = (
        ("simulation step", steps),
        ("scene update", scenes),
        ("whole iteration", its),
        ("simulation step, loop thread CPU", steps_cpu),
        ("scene update, loop thread CPU", scenes_cpu),
        ("whole iteration, loop thread CPU", its_cpu),
    )
    for name, xs in rows:
        print(f"| {name} | {ms(xs):.2f} | {ms(xs, 0.95):.2f} | {1000 * max(xs, default=0.0):.2f} |")
    try:
        load = " ".join(Path("/proc/loadavg").read_text().split()[:3])
        print(f"load average at the end: {load}")
    except OSError:
        pass
    if error:
        print(f"the app reported: {error}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
