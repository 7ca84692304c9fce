"""The navigator service: owns every goal from `put` to its end (issue 12).

`ledger.py` holds the goal ledger (pure: accept, preempt, cancel, waypoints, timeouts, exactly
one terminal status per goal), `tree.py` the behaviour tree that drives one leg of a goal
(py_trees: plan, follow, replan, recover), `core.py` the pure helpers (goal checks, legs, the
costmap check under a path, the monotonic sim clock, the state file), `node.py` wires them to
Zenoh. See docs/navigator.md.
"""
