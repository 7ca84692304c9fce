"""The planner's search against the fastest Python-usable peers, on the Moving AI maps.

    python bench/bench_planner.py [--queries 200] [--scipy-queries 40] [--maps arena,...]

For each map of ../shared/data/movingai, `--queries` scenarios spread over every bucket; for each
algorithm and heuristic: median planning ms, nodes expanded and path cost, the share of queries
whose cost equals the scenario's optimum (relative 1e-5), and, in the same run on the same
queries (each query timed for ours and the peer back to back), the peer's median ms and the
ratio ours / peer (below 1: ours is faster).

Peers, all with the Moving AI move rule (8-connected, sqrt(2) diagonals, no corner cutting):

* nano-astar (PyPI; a C++ A* with a 4-ary heap, nanobind, GIL released), same heuristics
  (our "diagonal" is its "octile"); its expanded count comes from ``return_history``, in a
  separate untimed call;
* SciPy ``scipy.sparse.csgraph.dijkstra`` on the same graph as a CSR matrix built once per map;
  it has no single-target early exit, so it solves single-source shortest paths to every cell
  (on `--scipy-queries` queries only); our Dijkstra is compared with it.

Ours is ``Planner.search_cells``: the compiled search plus the Python wrapper and the path
extraction, i.e. what a caller pays. Timings are wall clock (perf_counter), after a warm-up.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.planner import movingai  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import Planner  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "movingai"
SQRT2 = float(np.sqrt(2.0))
NANO_HEURISTIC = {"diagonal": "octile", "euclidean": "euclidean", "manhattan": "manhattan"}


def csr_graph(blocked: np.ndarray):
    """The Moving AI grid graph as a SciPy CSR matrix over all cells (row-major index)."""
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


def bench_map(name: str, n_queries: int, n_scipy: int) -> list[dict]:
    import nano_astar
    from scipy.sparse.csgraph import dijkstra as scipy_dijkstra

    blocked = movingai.load_map(DATA / f"{name}.map")
    scen = movingai.spread(movingai.load_scenarios(DATA / f"{name}.map.scen"), n_queries)
    planner = Planner(movingai.as_grid(blocked), PlannerConfig(inflation_radius_m=0.0,
                                                               shortcut=False))
    grid_u8 = np.ascontiguousarray(blocked.astype(np.uint8))
    graph = csr_graph(blocked)
    width = blocked.shape[1]
    # Warm-up: compiled code loaded, caches touched, for every contestant.
    s0 = scen[0]
    planner.search_cells((s0.start_y, s0.start_x), (s0.goal_y, s0.goal_x))
    nano_astar.astar(grid_u8, (s0.start_y, s0.start_x), (s0.goal_y, s0.goal_x))
    scipy_dijkstra(graph, indices=s0.start_y * width + s0.start_x)

    rows = []
    for heuristic in ("diagonal", "euclidean", "manhattan"):
        ours_ms, peer_ms, ours_exp, peer_exp, ours_cost, peer_cost = [], [], [], [], [], []
        ours_opt = peer_opt = 0
        for s in scen:
            start, goal = (s.start_y, s.start_x), (s.goal_y, s.goal_x)
            t = time.perf_counter()
            r = planner.search_cells(start, goal, "astar", heuristic)
            ours_ms.append((time.perf_counter() - t) * 1e3)
            t = time.perf_counter()
            _path, cost = nano_astar.astar(grid_u8, start, goal, heuristic=NANO_HEURISTIC[heuristic])
            peer_ms.append((time.perf_counter() - t) * 1e3)
            history = nano_astar.astar(grid_u8, start, goal, heuristic=NANO_HEURISTIC[heuristic],
                                       return_history=True)[2]
            ours_exp.append(r.expanded)
            peer_exp.append(len(history))
            ours_cost.append(r.cost_cells)
            peer_cost.append(cost)
            ours_opt += optimal(r.cost_cells, s.optimal_length)
            peer_opt += optimal(cost, s.optimal_length)
        rows.append(dict(map=name, planner="astar", heuristic=heuristic, n=len(scen),
                         ms=np.median(ours_ms), expanded=np.median(ours_exp),
                         cost=np.median(ours_cost), opt=ours_opt / len(scen),
                         peer="nano-astar", peer_ms=np.median(peer_ms),
                         peer_expanded=np.median(peer_exp), peer_opt=peer_opt / len(scen),
                         total_ratio=sum(ours_ms) / sum(peer_ms)))

    ours_ms, peer_ms, ours_exp, ours_cost = [], [], [], []
    ours_opt = peer_opt = 0
    scipy_set = set(range(0, len(scen), max(1, len(scen) // max(1, n_scipy))))
    ours_sub, ours_all = [], []
    for i, s in enumerate(scen):
        start, goal = (s.start_y, s.start_x), (s.goal_y, s.goal_x)
        t = time.perf_counter()
        r = planner.search_cells(start, goal, "dijkstra")
        dt = (time.perf_counter() - t) * 1e3
        ours_all.append(dt)
        ours_exp.append(r.expanded)
        ours_cost.append(r.cost_cells)
        ours_opt += optimal(r.cost_cells, s.optimal_length)
        if i in scipy_set:
            ours_sub.append(dt)
            t = time.perf_counter()
            dist = scipy_dijkstra(graph, indices=s.start_y * width + s.start_x)
            peer_ms.append((time.perf_counter() - t) * 1e3)
            peer_opt += optimal(float(dist[s.goal_y * width + s.goal_x]), s.optimal_length)
    rows.append(dict(map=name, planner="dijkstra", heuristic="none", n=len(scen),
                     ms=np.median(ours_all), expanded=np.median(ours_exp),
                     cost=np.median(ours_cost), opt=ours_opt / len(scen),
                     peer=f"scipy csgraph ({len(peer_ms)} q)", peer_ms=np.median(peer_ms),
                     peer_expanded=float("nan"), peer_opt=peer_opt / max(1, len(peer_ms)),
                     total_ratio=sum(ours_sub) / sum(peer_ms), sub_ms=np.median(ours_sub)))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--scipy-queries", type=int, default=40)
    ap.add_argument("--maps", default=",".join(movingai.MAPS))
    args = ap.parse_args()
    # nano-astar warns that Manhattan is inadmissible on 8-connected grids: measured on purpose.
    warnings.filterwarnings("ignore", message="manhattan is inadmissible")
    if not DATA.exists():
        print(f"Moving AI data absent ({DATA}): nothing to measure")
        return 0
    try:
        import nano_astar  # noqa: F401
        import scipy  # noqa: F401
    except ImportError as exc:
        print(f"peers missing ({exc}): pip install -e '.[bench]'")
        return 1
    head = (f"{'map':<15} {'planner':<8} {'heuristic':<9} {'n':>4} {'ms':>8} {'expanded':>9} "
            f"{'cost':>8} {'opt%':>5} | {'peer':<21} {'peer ms':>8} {'peer exp':>9} "
            f"{'opt%':>5} {'ratio':>6} {'tot.r':>6}")
    print(head)
    print("-" * len(head))
    for name in args.maps.split(","):
        for r in bench_map(name, args.queries, args.scipy_queries):
            base_ms = r.get("sub_ms", r["ms"])  # scipy ran on a subset: compare on it
            print(f"{r['map']:<15} {r['planner']:<8} {r['heuristic']:<9} {r['n']:>4} "
                  f"{r['ms']:>8.3f} {r['expanded']:>9.0f} {r['cost']:>8.2f} "
                  f"{100 * r['opt']:>5.1f} | {r['peer']:<21} {r['peer_ms']:>8.3f} "
                  f"{r['peer_expanded']:>9.0f} {100 * r['peer_opt']:>5.1f} "
                  f"{base_ms / r['peer_ms']:>6.2f} {r['total_ratio']:>6.2f}", flush=True)
    print("\nms, expanded, cost: medians over the queries; opt%: cost equal to the scenario's "
          "optimum (rel 1e-5);\nratio: median ms ours / peer on the same queries; tot.r: total "
          "time ours / peer. Dijkstra vs SciPy on the SciPy subset.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
