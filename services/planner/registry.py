"""The planner's algorithms, by name: a small interface and a registry (a plugin per file).

As Nav2's ``nav2_core::GlobalPlanner``, every algorithm answers one question: the cell path
between two free cells of a configuration space. Everything else a plan needs (the C-space
built from the costmap, the connected-component check, snapping start and goal to free cells,
the time limit and cancel check between slices, world coordinates, shortcutting) sits in
`services.planner.core.Planner`, outside the search, so every algorithm reuses it.

The interface is the resumable kernel of `services.planner.search` (`search.astar_query`), so a
compiled search plugs in as it is::

    status, cells = kernel(blocked, penalty, use_penalty, w2, start, goal, heuristic, conn8,
                           g, ints, heap_k, state, budget, resume)

* ``blocked`` (uint8) and ``penalty`` (float64): the C-space flattened, *padded with one
  blocked cell on every side*, node ``n = (row + 1) * w2 + col + 1``, ``w2 = width + 2``;
  ``use_penalty``: whether ``penalty`` is non-zero anywhere (a move into v costs
  ``step * (1 + penalty[v])``);
* ``start``, ``goal``: node indices (both free, in the same component);
* ``heuristic``: a `search.HEURISTIC_CODES` value (`search.H_ZERO` when the algorithm is not
  ``informed``); ``conn8``: 8-connected moves (no corner cutting) or 4;
* ``g``, ``ints``, ``heap_k``, ``state``: the workspace of `search.make_workspace` (reused
  between queries; the algorithm may use it as it likes, with ``state[S_EXPANDED]`` the nodes
  expanded so far and ``g[goal]`` the path cost in cells once found);
* ``budget``: expand at most this many nodes, then return ``RUNNING``; called again with
  ``resume=True`` it goes on where it stopped (the caller checks its clock in between);
* returns ``(status, cells)``: ``FOUND`` with ``cells`` [m, 2] (row, col) of the unpadded grid,
  start first and goal last, every step one legal move; ``EXHAUSTED`` (no path); ``RUNNING``.

Adding a planner (docs/planner.md, "Adding a planner"): one module in ``services/planner/``
that calls `register` at import, plus its tests. The registry imports every module of the package, so
nothing else changes (`common.plugins`); the profile's ``[planner] planner`` and a PlanRequest's ``planner`` may
then name it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

from common.plugins import Registry, UnknownName


class SearchKernel(Protocol):
    """One slice of a resumable grid search (see the module docstring for every argument)."""

    def __call__(self, blocked: np.ndarray, penalty: np.ndarray, use_penalty: bool, w2: int,
                 start: int, goal: int, heuristic: int, conn8: bool, g: np.ndarray,
                 ints: np.ndarray, heap_k: np.ndarray, state: np.ndarray, budget: int,
                 resume: bool) -> tuple[int, np.ndarray]: ...


Planner = SearchKernel
"""The interface an algorithm implements (the name the docs use)."""


@dataclass(frozen=True)
class Algorithm:
    """A registered search and what it can honour."""

    name: str
    kernel: SearchKernel
    informed: bool = True
    """Whether it uses the request's heuristic (A*); False: h = 0 (Dijkstra), heuristic "none"."""
    uniform_costs_only: bool = False
    """It assumes every move costs its length: refuses ``cost_weight > 0`` (JPS)."""
    conn8_only: bool = False
    """It needs 8-connected moves: refuses ``connectivity = 4`` (JPS)."""
    description: str = ""
    prepare: Callable[[np.ndarray, int], None] | None = None
    """Optional precomputation on a new C-space ``(blocked, w2)``, which it may keep while that
    array lives (JPS+'s tables); the planner calls it at map intake when this is the default
    algorithm, and the kernel must otherwise do it on first use."""

    def unsupported(self, cost_weight: float, connectivity: int) -> str | None:
        """Why this algorithm cannot run with these settings, or None when it can."""
        if self.uniform_costs_only and cost_weight > 0.0:
            return (f"planner {self.name!r} assumes uniform move costs and cannot honour "
                    f"cost_weight {cost_weight:g} > 0 (the clearance cost): choose another "
                    "planner or set planner.cost_weight = 0")
        if self.conn8_only and connectivity != 8:
            return (f"planner {self.name!r} needs planner.connectivity = 8 (got "
                    f"{connectivity}): choose another planner")
        return None


UnknownPlanner = UnknownName
"""Raised by `get` for a name no module registered; ``str(err)`` lists those that are."""

_REGISTRY: Registry[Algorithm] = Registry("planner", "services.planner")
K = TypeVar("K")


def register(name: str, *, informed: bool = True, uniform_costs_only: bool = False,
             conn8_only: bool = False, description: str = "",
             prepare: Callable[[np.ndarray, int], None] | None = None) -> Callable[[K], K]:
    """Register a search kernel under `name`; use as a decorator or call on a kernel::

        @register("greedy", description="...")
        @njit(cache=True, nogil=True)
        def greedy_query(blocked, penalty, ...): ...

        register("dijkstra", informed=False)(search.astar_query)

    Registering a name twice is an error (two modules claiming one planner).
    """
    def add(kernel: K) -> K:
        _REGISTRY.add(name, Algorithm(name, kernel, informed,  # type: ignore[arg-type]
                                      uniform_costs_only, conn8_only, description, prepare))
        return kernel

    return add


def unregister(name: str) -> None:
    """Remove `name` (for tests that register a throw-away algorithm)."""
    _REGISTRY.remove(name)


def names() -> tuple[str, ...]:
    """The registered planner names, sorted (importing every algorithm module first)."""
    return _REGISTRY.names()


def get(name: str) -> Algorithm:
    """The algorithm registered as `name`; `UnknownPlanner` (with the list) otherwise."""
    return _REGISTRY.get(name)


def algorithms() -> dict[str, Algorithm]:
    return _REGISTRY.entries()
