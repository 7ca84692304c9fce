"""A* and Dijkstra: two registered entries of the one compiled search in `search.py`.

A* (Hart, Nilsson & Raphael 1968) orders the open list by f = g + h with the request's
heuristic (manhattan, diagonal/octile, euclidean); Dijkstra (1959) is the same search with
h = 0 and expands every node cheaper than the goal. The kernel, the move rule (Moving AI's
octile rule, no corner cutting), the tie-breaking and the optimality arguments are in
`services.planner.search`; this file only names them for the registry
(`services.planner.registry`).
"""

from __future__ import annotations

from services.planner import search
from services.planner.registry import register

register("astar", description="A* with the request's heuristic (optimal with diagonal or "
                               "euclidean)")(search.astar_query)
register("dijkstra", informed=False,
         description="Dijkstra: A* with h = 0 (optimal, expands more)")(search.astar_query)
