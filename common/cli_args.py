"""Command-line arguments every navstack process shares (services, the launcher, the CLI).

The Zenoh options and ``--log-level`` (`add_common_arguments`), and pose values ``X,Y,THETA``
(`pose_triple`), which `join_pose_values` keeps argparse from reading as options when they start
with a minus sign.
"""

from __future__ import annotations

import argparse
import math
import os
import re

from common.keys import DEFAULT_NS
from common.session import DEFAULT_ENDPOINT

POSE_OPTIONS = ("--spawn", "--initial-pose", "--via")
"""Options whose value is a pose X,Y,THETA or a point X,Y (see `pose_triple`,
`join_pose_values`)."""
_NUMBER_LIST = re.compile(r"^-?[0-9.]+(e-?[0-9]+)?(,-?[0-9.]+(e-?[0-9]+)?)+$")


def pose_triple(text: str) -> tuple[float, float, float]:
    """An argparse type: ``X,Y,THETA`` (m, m, rad), three finite numbers."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected X,Y,THETA (three finite numbers), got {text!r}")
    return values[0], values[1], values[2]


def join_pose_values(argv: list[str]) -> list[str]:
    """``--spawn -2,-0.5,0`` -> ``--spawn=-2,-0.5,0`` for the `POSE_OPTIONS`: argparse would read
    a value starting with '-' as an option and refuse it."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in POSE_OPTIONS and i + 1 < len(argv) and _NUMBER_LIST.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments every navstack process understands (services, launcher, CLI)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--ns", default=os.environ.get("NAVSTACK_NS", DEFAULT_NS),
                   help="robot namespace: the first chunk of every key (default: %(default)s)")
    g.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help=f"Zenoh endpoint to connect to, repeatable (default: {DEFAULT_ENDPOINT})")
    g.add_argument("--mode", choices=("client", "peer"), default=None,
                   help="Zenoh session mode (default: client)")
    g.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="Zenoh JSON5 config file, passed through untouched (or ZENOH_CONFIG)")
    parser.add_argument("--log-level", default=os.environ.get("NAVSTACK_LOG_LEVEL", "info"),
                        choices=("debug", "info", "warning", "error"),
                        help="log level (default: %(default)s)")
