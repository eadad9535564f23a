#!/usr/bin/env python3
"""Peer benchmark for socioform: "the hall" scenario run in JuPedSim.

Scenario (same as socioform's `sim-world bench`):
  * a 40 m x 20 m hall, walls on its boundary (x in [0,40], y in [0,20]);
  * one round obstacle of radius 0.5 m at (20, 10), modelled as a hole in the
    walkable polygon (regular 32-gon inscribed in the circle);
  * N agents at seeded random positions, uniform in [1,39]x[1,19], rejection
    sampled so centres are >= 0.5 m apart and >= 0.3 m clear of the obstacle's
    surface; each walks to its mirror point (40 - x, y);
  * dt = 0.05 s, a fixed number of iterations, one thread;
  * JuPedSim's Social Force model (jps.SocialForceModel with
    jps.SocialForceModelAgentParameters), default parameters except the agent
    radius: 0.2 m (socioform's body radius) instead of JuPedSim's 0.3 m. With
    0.3 m, agents spawned 0.5 m apart start overlapping by up to 0.1 m, and at
    dt = 0.05 s the resulting body forces throw agents through the walls
    within ~10 steps at N >= 100 ("Point ... is outside of accessible area").
    --radius 0.3 reproduces that.

Each agent gets its own journey made of a single waypoint stage at its mirror
point. A journey whose last stage is a waypoint never removes the agent (only
exit stages do), so all N agents stay in the simulation for every step; the
script checks this and fails loudly if any agent went missing.

Metric: agent_steps_per_s = (sum over iterations of agents present) / (wall
time of the iteration loop only), measured with time.perf_counter. The whole
timed loop is repeated `--runs` times, each on a fresh simulation built from
the same seed; the median and best are reported.

Output: one JSON line per size on stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import sys
import time

# One thread: JuPedSim's native core is single-threaded (it links no OpenMP);
# keep its numerical dependencies from starting worker pools as well.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HALL_W = 40.0
HALL_H = 20.0
OBST_CENTRE = (20.0, 10.0)
OBST_RADIUS = 0.5
OBST_VERTICES = 32  # default; --obstacle-vertices changes it (diagnostics)
MIN_SPACING = 0.5  # minimum distance between agent centres
OBST_CLEARANCE = 0.3  # minimum clearance of a centre from the obstacle surface
SPAWN_MARGIN = 1.0  # spawn in [1,39]x[1,19]
WAYPOINT_DISTANCE = 0.2  # distance at which a waypoint counts as reached
AGENT_RADIUS = 0.2  # socioform's body radius; JuPedSim's default is 0.3


def _import_jupedsim():
    try:
        import jupedsim  # noqa: F401
    except ImportError:
        sys.exit(
            "jupedsim_hall.py: cannot import jupedsim; run bench/peers/setup.sh "
            "and use the venv's python "
            "(${SOCIOFORM_PEERS_VENV:-$HOME/.cache/socioform/peers-venv}/bin/python)"
        )
    import jupedsim

    return jupedsim


def obstacle_polygon(vertices: int = OBST_VERTICES) -> list[tuple[float, float]]:
    """Regular polygon inscribed in the obstacle circle."""
    cx, cy = OBST_CENTRE
    return [
        (
            cx + OBST_RADIUS * math.cos(2.0 * math.pi * k / vertices),
            cy + OBST_RADIUS * math.sin(2.0 * math.pi * k / vertices),
        )
        for k in range(vertices)
    ]


def hall_geometry(vertices: int = OBST_VERTICES):
    import shapely

    outer = [(0.0, 0.0), (HALL_W, 0.0), (HALL_W, HALL_H), (0.0, HALL_H)]
    if vertices <= 0:  # diagnostics only: the hall without its obstacle
        return shapely.Polygon(outer)
    return shapely.Polygon(outer, holes=[obstacle_polygon(vertices)])


def clearance_from_obstacle(x: float, y: float) -> float:
    return math.hypot(x - OBST_CENTRE[0], y - OBST_CENTRE[1]) - OBST_RADIUS


def sample_positions(n: int, seed: int) -> list[tuple[float, float]]:
    """Uniform rejection sampling with a spatial hash for the spacing test."""
    rng = random.Random(seed)
    cell = MIN_SPACING
    grid: dict[tuple[int, int], list[tuple[float, float]]] = {}
    out: list[tuple[float, float]] = []
    attempts = 0
    max_attempts = 1000 * max(n, 1)
    while len(out) < n:
        attempts += 1
        if attempts > max_attempts:
            raise RuntimeError(f"could not place {n} agents after {attempts} attempts")
        x = rng.uniform(SPAWN_MARGIN, HALL_W - SPAWN_MARGIN)
        y = rng.uniform(SPAWN_MARGIN, HALL_H - SPAWN_MARGIN)
        if clearance_from_obstacle(x, y) < OBST_CLEARANCE:
            continue
        gx, gy = int(x // cell), int(y // cell)
        ok = True
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for px, py in grid.get((gx + dx, gy + dy), ()):
                    if (px - x) ** 2 + (py - y) ** 2 < MIN_SPACING**2:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if not ok:
            continue
        grid.setdefault((gx, gy), []).append((x, y))
        out.append((x, y))
    return out


def nudge_outward(x: float, y: float, clearance: float) -> tuple[float, float]:
    cx, cy = OBST_CENTRE
    d = math.hypot(x - cx, y - cy)
    if d < 1e-9:
        return (cx + OBST_RADIUS + clearance, cy)
    r = OBST_RADIUS + clearance
    return (cx + (x - cx) * r / d, cy + (y - cy) * r / d)


def build_simulation(jps, positions, dt: float, radius: float, vertices: int):
    sim = jps.Simulation(
        model=jps.SocialForceModel(), geometry=hall_geometry(vertices), dt=dt
    )
    nudged = 0
    for x, y in positions:
        target = (HALL_W - x, y)
        try:
            stage = sim.add_waypoint_stage(target, WAYPOINT_DISTANCE)
        except Exception:
            # The hall is mirror-symmetric about x = 20, so this should not
            # happen; kept as the scenario's documented fallback.
            target = nudge_outward(target[0], target[1], OBST_CLEARANCE + 0.05)
            stage = sim.add_waypoint_stage(target, WAYPOINT_DISTANCE)
            nudged += 1
        journey = sim.add_journey(jps.JourneyDescription([stage]))
        sim.add_agent(
            jps.SocialForceModelAgentParameters(
                position=(x, y), journey_id=journey, stage_id=stage, radius=radius
            )
        )
    return sim, nudged


def thread_count() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Threads:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return -1


def timed_run(
    jps, positions, steps: int, dt: float, radius: float, vertices: int
) -> tuple[float, int, float]:
    sim, _ = build_simulation(jps, positions, dt, radius, vertices)
    n = len(positions)
    agent_steps = 0
    c0 = time.process_time()
    t0 = time.perf_counter()
    for _ in range(steps):
        agent_steps += sim.agent_count()
        sim.iterate()
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - c0
    present = sim.agent_count()
    if present != n or agent_steps != n * steps:
        raise RuntimeError(
            f"agents left the simulation: {present}/{n} present at the end, "
            f"{agent_steps} agent-steps instead of {n * steps}"
        )
    return agent_steps / elapsed, thread_count(), cpu / elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="25,100,1000", help="comma-separated sizes")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument(
        "--radius", type=float, default=AGENT_RADIUS, help="agent radius (m)"
    )
    ap.add_argument(
        "--obstacle-vertices",
        type=int,
        default=OBST_VERTICES,
        help="vertices of the obstacle polygon; 0 drops the obstacle (diagnostics)",
    )
    args = ap.parse_args(argv)

    jps = _import_jupedsim()
    sizes = [int(s) for s in args.agents.split(",") if s.strip()]
    for n in sizes:
        positions = sample_positions(n, args.seed)
        rates = []
        threads, cpu_ratio = -1, 0.0
        for _ in range(args.runs):
            rate, threads, cpu_ratio = timed_run(
                jps, positions, args.steps, args.dt, args.radius, args.obstacle_vertices
            )
            rates.append(rate)
        line = {
            "peer": "jupedsim",
            "version": jps.__version__,
            "model": "SocialForceModel",
            "agents": n,
            "steps": args.steps,
            "dt": args.dt,
            "agent_steps_per_s": statistics.median(rates),
            "agent_steps_per_s_best": max(rates),
            "runs": args.runs,
            "agent_radius": args.radius,
            "obstacle_vertices": args.obstacle_vertices,
        }
        print(json.dumps(line), flush=True)
        if os.environ.get("SOCIOFORM_PEERS_VERBOSE"):
            print(
                f"jupedsim_hall.py: N={n} runs={[round(r) for r in rates]} "
                f"process threads={threads} cpu/wall={cpu_ratio:.2f}",
                file=sys.stderr,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
