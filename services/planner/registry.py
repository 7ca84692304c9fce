"""The planner's algorithms, by name: a small interface and a registry (a plugin per file).

As Nav2's ``nav2_core::GlobalPlanner``, every algorithm answers one question: the cell path
between two free cells of a configuration space. Everything else a plan needs (the C-space
built from the costmap, the connected-component check, snapping start and goal to free cells,
the time limit and cancel check between slices, world coordinates, shortcutting) sits in
`services.planner.core.Planner`, outside the search, so every algorithm reuses it.

Two ways to plug in, both through `register`:

**A kernel** with the signature of `services.planner.search.astar_query` (a compiled search
plugs in as it is)::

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

**A `Planner` object** (anything with ``search`` and ``finish``), for an algorithm that keeps
per-map precomputation (a jump table, a hierarchy): ``search(space, start, goal, heuristic,
budget, resume)`` gets the same arguments gathered in a `SearchSpace`, whose ``cache`` dict
lives as long as the map (key it by the algorithm's name), and ``finish(space)`` is called once
after each query however it ended (found, no path, time limit, stop).

Adding a planner (docs/planner.md, "Adding a planner"): one module in ``services/planner/``
that calls `register` at import, plus its tests. The registry imports every module of the
package (`common.plugins`), so nothing else changes; the profile's ``[planner] algorithm`` and a
PlanRequest's ``planner`` may then name it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np

from common.plugins import Registry, UnknownName


class SearchKernel(Protocol):
    """One slice of a resumable grid search (see the module docstring for every argument)."""

    def __call__(self, blocked: np.ndarray, penalty: np.ndarray, use_penalty: bool, w2: int,
                 start: int, goal: int, heuristic: int, conn8: bool, g: np.ndarray,
                 ints: np.ndarray, heap_k: np.ndarray, state: np.ndarray, budget: int,
                 resume: bool) -> tuple[int, np.ndarray]: ...


@dataclass
class SearchSpace:
    """What one map gives every search; built once per map by `core.Planner`."""

    blocked: np.ndarray
    """Padded, flattened C-space: 1 blocked, 0 free (uint8)."""
    penalty: np.ndarray
    """Padded, flattened clearance penalty p(v) >= 0 (float64)."""
    use_penalty: bool
    w2: int
    """Padded row width (grid width + 2)."""
    conn8: bool
    workspace: dict[str, np.ndarray]
    """`search.make_workspace` arrays: g, ints, heap_k, state."""
    cache: dict[str, Any] = field(default_factory=dict)
    """Per-map precomputation an algorithm keeps between queries, keyed by its name."""

    @property
    def n_cells(self) -> int:
        return int(self.blocked.size)


class Planner(Protocol):
    """The interface an algorithm implements (a kernel is wrapped into one by `register`)."""

    def search(self, space: SearchSpace, start: int, goal: int, heuristic: int, budget: int,
               resume: bool) -> tuple[int, np.ndarray]: ...

    def finish(self, space: SearchSpace) -> None: ...


@dataclass(frozen=True)
class KernelPlanner:
    """A `SearchKernel` as a `Planner` (no per-map state)."""

    kernel: SearchKernel

    def search(self, space: SearchSpace, start: int, goal: int, heuristic: int, budget: int,
               resume: bool) -> tuple[int, np.ndarray]:
        ws = space.workspace
        return self.kernel(space.blocked, space.penalty, space.use_penalty, space.w2, start,
                           goal, heuristic, space.conn8, ws["g"], ws["ints"], ws["heap_k"],
                           ws["state"], budget, resume)

    def finish(self, space: SearchSpace) -> None:
        pass


@dataclass(frozen=True)
class Algorithm:
    """A registered search and what it can honour."""

    name: str
    planner: Planner
    informed: bool = True
    """Whether it uses the request's heuristic (A*); False: h = 0 (Dijkstra), heuristic "none"."""
    uniform_costs_only: bool = False
    """It assumes every move costs its length: refuses ``cost_weight > 0`` (JPS)."""
    conn8_only: bool = False
    """It needs 8-connected moves: refuses ``connectivity = 4`` (JPS)."""
    max_cells: int | None = None
    """Largest padded grid it handles (None: any)."""
    description: str = ""

    def unsupported(self, cost_weight: float, connectivity: int,
                    n_cells: int | None = None) -> str | None:
        """Why this algorithm cannot run with these settings, or None when it can."""
        if self.uniform_costs_only and cost_weight > 0.0:
            return (f"planner {self.name!r} assumes uniform move costs and cannot honour "
                    f"cost_weight {cost_weight:g} > 0 (the clearance cost): choose another "
                    "planner or set planner.cost_weight = 0")
        if self.conn8_only and connectivity != 8:
            return (f"planner {self.name!r} needs planner.connectivity = 8 (got "
                    f"{connectivity}): choose another planner")
        if self.max_cells is not None and n_cells is not None and n_cells > self.max_cells:
            return (f"planner {self.name!r} handles grids of at most {self.max_cells} cells, "
                    f"this one has {n_cells}: choose another planner")
        return None


UnknownPlanner = UnknownName
"""Raised by `get` for a name no module registered; ``str(err)`` lists those that are."""

_REGISTRY: Registry[Algorithm] = Registry("planner", "services.planner")
K = TypeVar("K")


def register(name: str, *, informed: bool = True, uniform_costs_only: bool = False,
             conn8_only: bool = False, max_cells: int | None = None,
             description: str = "") -> Callable[[K], K]:
    """Register a kernel or a `Planner` under `name`; use as a decorator or call it::

        @register("greedy", description="...")
        @njit(cache=True, nogil=True)
        def greedy_query(blocked, penalty, ...): ...

        register("dijkstra", informed=False)(search.astar_query)
        register("jps+", uniform_costs_only=True, conn8_only=True)(JumpTablePlanner())

    A class is instantiated once (no arguments). Registering a different entry under a name
    already taken is an error (two modules claiming one planner).
    """
    def add(entry: K) -> K:
        obj: Any = entry() if isinstance(entry, type) else entry
        planner: Planner = obj if hasattr(obj, "search") else KernelPlanner(obj)
        _REGISTRY.add(name, Algorithm(name, planner, informed, uniform_costs_only, conn8_only,
                                      max_cells, description))
        return entry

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
