"""The planner's searches against the fastest Python-usable peers: Moving AI maps and a
4-million-cell warehouse, every figure from one run.

    python bench/bench_planner.py [--queries 200] [--maps arena,...] [--scale-queries 20]
                                  [--no-scale] [--planners jps_packed,dijkstra,...]

**Moving AI maps** (../shared/data/movingai): `--queries` scenarios per map spread over every
bucket. **Warehouse** (bench/warehouse.py, seed 0): 100 m x 100 m at 0.05 m = 2000 x 2000 cells,
the planner's default inflation (0.155 m), `--scale-queries` seeded start/goal pairs at least
70 m apart; its intake (occupancy grid -> C-space: obstacles, exact EDT, inflation,
components; and jps_plus's precomputation) is timed too.

For each algorithm: median planning ms, nodes expanded (jump points for the jps family) and
path cost, the share of queries whose cost equals the optimum (relative 1e-5: the scenario's
optimum on Moving AI, our Dijkstra's on the warehouse, where A* runs with the octile heuristic
only), and, timed back to back with ours on
every query, the peer's median ms and the ratio ours / peer (below 1: ours is faster).

Peers, all on the same graph (8-connected, sqrt(2) diagonals, no corner cutting):

* **nano-astar** (PyPI; a C++ A* with a 4-ary heap, nanobind, GIL released), called as
  ``nano_astar.astar(grid_u8, start, goal, heuristic=...)`` on the blocked grid (the C-space on
  the warehouse) with our heuristic (our "diagonal" is its "octile"; jps and jps_plus are compared
  with its octile A*); its expanded count comes from ``return_history=True`` in a separate,
  untimed call.
* **SciPy** ``scipy.sparse.csgraph.dijkstra`` on the grid as a CSR matrix built once per map
  (untimed), called as ``dijkstra(graph, indices=start, min_only=True,
  return_predecessors=True, limit=C)`` with C the goal's optimal cost (times 1 + 1e-9): it
  stops once every node closer than the goal is settled, the early exit our Dijkstra has when
  the goal leaves the open list, so the ratio compares the searches and not the exit.

jps_packed shares jps_plus's tables (built at intake, untimed here as for jps_plus).

Ours is ``Planner.search_cells``: the compiled search plus the Python wrapper and the full cell
path, i.e. what a caller pays. jps_plus includes its dead-end pruning and jump table, built before
the timed queries (as at map intake). Timings are wall clock (perf_counter; ``--clock cpu``:
the calling thread's CPU time, thread_time, in which ours and the peers all run) after a warm-up,
on a shared machine: compare ratios from the same run, not absolute ms across runs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.warehouse import far_pairs, warehouse  # noqa: E402
from services.planner import movingai, registry  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import Planner, warm_up  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "movingai"
SQRT2 = float(np.sqrt(2.0))
NANO_HEURISTIC = {"diagonal": "octile", "euclidean": "euclidean", "manhattan": "manhattan"}
ALGORITHMS = (("astar", "diagonal"), ("astar", "euclidean"), ("astar", "manhattan"),
              ("jps", "diagonal"), ("jps_plus", "diagonal"), ("jps_packed", "diagonal"),
              ("dijkstra", "none"))

CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
"""How a query is timed: wall clock, or the CPU time of the calling thread (every search here,
ours and the peers', runs in it), which leaves out the time the thread waits descheduled while
other jobs hold the shared cores."""
CLOCK = "wall"

Query = tuple[tuple[int, int], tuple[int, int], float]
"""(start, goal, optimal cost)."""


def csr_graph(blocked: np.ndarray):
    """The grid graph as a SciPy CSR matrix over all cells (row-major index)."""
    from scipy.sparse import csr_matrix

    h, w = blocked.shape
    free = ~blocked
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)):
        r0, r1 = max(0, -dr), h - max(0, dr)
        c0, c1 = max(0, -dc), w - max(0, dc)
        ok = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        if dr and dc:  # no corner cutting: both side cells free
            ok &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
        src = idx[r0:r1, c0:c1][ok]
        dst = idx[r0 + dr:r1 + dr, c0 + dc:c1 + dc][ok]
        rows.append(src)
        cols.append(dst)
        vals.append(np.full(src.size, SQRT2 if dr and dc else 1.0))
    return csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(h * w, h * w))


def optimal(cost: float, truth: float) -> bool:
    return abs(cost - truth) <= 1e-5 * max(1.0, truth)


def bench_queries(name: str, planner: Planner, blocked: np.ndarray, queries: list[Query],
                  algorithms=ALGORITHMS) -> list[dict]:
    import nano_astar
    from scipy.sparse.csgraph import dijkstra as scipy_dijkstra

    grid_u8 = np.ascontiguousarray(blocked.astype(np.uint8))
    graph = csr_graph(blocked)
    width = blocked.shape[1]
    s0, g0, _ = queries[0]
    for planner_name, heuristic in algorithms:  # warm-up: compiled code, tables, caches
        planner.search_cells(s0, g0, planner_name, heuristic)
    nano_astar.astar(grid_u8, s0, g0)
    scipy_dijkstra(graph, indices=s0[0] * width + s0[1], min_only=True, limit=1.0)

    clock = CLOCKS[CLOCK]
    rows = []
    for planner_name, heuristic in algorithms:
        ours_ms, peer_ms, exp, touched, costs, peer_exp = [], [], [], [], [], []
        ours_opt = peer_opt = 0
        for start, goal, truth in queries:
            t = clock()
            r = planner.search_cells(start, goal, planner_name, heuristic)
            ours_ms.append((clock() - t) * 1e3)
            if planner_name == "dijkstra":
                limit = r.cost_cells * (1.0 + 1e-9) + 1e-9  # the goal's cost: SciPy's exit
                t = clock()
                dist, _pred, _src = scipy_dijkstra(graph, indices=start[0] * width + start[1],
                                                   min_only=True, return_predecessors=True,
                                                   limit=limit)
                peer_ms.append((clock() - t) * 1e3)
                peer_cost = float(dist[goal[0] * width + goal[1]])
            else:
                nano_h = NANO_HEURISTIC[heuristic]
                t = clock()
                _path, peer_cost = nano_astar.astar(grid_u8, start, goal, heuristic=nano_h)
                peer_ms.append((clock() - t) * 1e3)
                if planner_name == "astar":
                    history = nano_astar.astar(grid_u8, start, goal, heuristic=nano_h,
                                               return_history=True)[2]
                    peer_exp.append(len(history))
            exp.append(r.expanded)
            touched.append(r.touched)
            costs.append(r.cost_cells)
            ours_opt += optimal(r.cost_cells, truth)
            peer_opt += optimal(peer_cost, truth)
        n = len(queries)
        peer = "scipy dijkstra" if planner_name == "dijkstra" else "nano-astar"
        rows.append(dict(map=name, planner=planner_name, heuristic=heuristic, n=n,
                         ms=float(np.median(ours_ms)), expanded=float(np.median(exp)),
                         touched=float(np.median(touched)), cost=float(np.median(costs)),
                         opt=ours_opt / n, peer=peer, peer_ms=float(np.median(peer_ms)),
                         peer_expanded=float(np.median(peer_exp)) if peer_exp else float("nan"),
                         peer_opt=peer_opt / n,
                         ratio=float(np.median(ours_ms)) / float(np.median(peer_ms)),
                         total_ratio=sum(ours_ms) / sum(peer_ms)))
    return rows


def movingai_queries(name: str, n_queries: int) -> tuple[np.ndarray, list[Query]]:
    blocked = movingai.load_map(DATA / f"{name}.map")
    scen = movingai.spread(movingai.load_scenarios(DATA / f"{name}.map.scen"), n_queries)
    return blocked, [((s.start_y, s.start_x), (s.goal_y, s.goal_x), s.optimal_length)
                     for s in scen]


def bench_warehouse(n_queries: int, algorithms=ALGORITHMS) -> tuple[list[dict], dict]:
    grid = warehouse(0)
    intake: dict[str, float] = {}
    for label, cfg in (("cspace", PlannerConfig(shortcut=False)),
                       ("cspace + jps_plus", PlannerConfig(shortcut=False, algorithm="jps_plus")),
                       ("cspace + jps_packed",
                        PlannerConfig(shortcut=False, algorithm="jps_packed"))):
        times = []
        for _ in range(5):
            t = time.perf_counter()
            planner = Planner(grid, cfg)
            times.append((time.perf_counter() - t) * 1e3)
            del planner
        intake[label] = float(np.median(times))
    planner = Planner(grid, PlannerConfig(shortcut=False, algorithm="jps_packed"))
    h, w = planner.blocked.shape
    labels = planner.cspace.labels.reshape(h + 2, w + 2)[1:-1, 1:-1]
    pairs = far_pairs(planner.blocked, labels, n_queries, min_cells=int(70 / 0.05))
    # the optimum of each query: our Dijkstra's cost (checked against SciPy's in the table)
    queries = [(a, b, planner.search_cells(a, b, "dijkstra").cost_cells) for a, b in pairs]
    intake["cells"] = float(h * w)
    intake["pruned"] = float(registry.get("jps_plus").planner.tables(planner.space)
                             .pruned_cells)
    algorithms = [a for a in algorithms if a[0] != "astar" or a[1] == "diagonal"]
    return bench_queries("warehouse", planner, planner.blocked, queries, algorithms), intake


def print_rows(rows: list[dict]) -> None:
    for r in rows:
        print(f"{r['map']:<15} {r['planner']:<8} {r['heuristic']:<9} {r['n']:>4} "
              f"{r['ms']:>8.3f} {r['expanded']:>9.0f} {r['touched']:>8.0f} {r['cost']:>8.2f} "
              f"{100 * r['opt']:>5.1f} | {r['peer']:<14} {r['peer_ms']:>8.3f} "
              f"{r['peer_expanded']:>9.0f} {100 * r['peer_opt']:>5.1f} "
              f"{r['ratio']:>6.3f} {r['total_ratio']:>6.3f}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--maps", default=",".join(movingai.MAPS))
    ap.add_argument("--scale-queries", type=int, default=20)
    ap.add_argument("--no-scale", action="store_true", help="skip the warehouse")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                    help="time queries by the wall clock or by the thread's CPU time")
    ap.add_argument("--planners", default="",
                    help="only these rows (planner names, comma-separated; default: all)")
    args = ap.parse_args()
    global CLOCK
    CLOCK = args.clock
    algorithms = tuple(a for a in ALGORITHMS
                       if not args.planners or a[0] in args.planners.split(","))
    # nano-astar warns that Manhattan is inadmissible on 8-connected grids: measured on purpose.
    warnings.filterwarnings("ignore", message="manhattan is inadmissible")
    try:
        import nano_astar  # noqa: F401
        import scipy  # noqa: F401
    except ImportError as exc:
        print(f"peers missing ({exc}): pip install -e '.[bench]'")
        return 1
    warm_up()
    print(f"queries timed by: {args.clock} ({CLOCKS[args.clock].__name__})")
    print("load average at start (1, 5, 15 min): %.2f %.2f %.2f" % os.getloadavg())
    head = (f"{'map':<15} {'planner':<8} {'heuristic':<9} {'n':>4} {'ms':>8} {'expanded':>9} "
            f"{'touched':>8} {'cost':>8} {'opt%':>5} | {'peer':<14} {'peer ms':>8} "
            f"{'peer exp':>9} {'opt%':>5} {'ratio':>6} {'tot.r':>6}")
    print(head)
    print("-" * len(head))
    if DATA.exists():
        for name in [m for m in args.maps.split(",") if m]:  # --maps "": the warehouse only
            blocked, queries = movingai_queries(name, args.queries)
            planner = Planner(movingai.as_grid(blocked),
                              PlannerConfig(inflation_radius_m=0.0, shortcut=False))
            print_rows(bench_queries(name, planner, blocked, queries, algorithms))
    else:
        print(f"Moving AI data absent ({DATA}): Moving AI maps skipped")
    if not args.no_scale:
        rows, intake = bench_warehouse(args.scale_queries, algorithms)
        print_rows(rows)
        print(f"\nwarehouse intake ({intake['cells']:.0f} cells, median of 5): C-space "
              f"{intake['cspace']:.0f} ms; with jps_plus's precomputation (dead-end pruning, "
              f"{intake['pruned']:.0f} cells pruned, and jump table) "
              f"{intake['cspace + jps_plus']:.0f} ms; with jps_packed's nodes on top "
              f"{intake['cspace + jps_packed']:.0f} ms")
    print("\nload average at end (1, 5, 15 min): %.2f %.2f %.2f" % os.getloadavg())
    print("\nms, expanded, touched, cost: medians over the queries (expanded: jump points for "
          "the jps family; touched: jump points generated);\nopt%: cost equal to the optimum "
          "(rel 1e-5); ratio: median ms ours / peer on the same queries; tot.r: total time "
          "ours / peer.\nPeers: nano-astar with the same heuristic (octile for the jps "
          "family); SciPy csgraph.dijkstra(indices=start, min_only=True, "
          "return_predecessors=True, limit=goal cost) for dijkstra.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
