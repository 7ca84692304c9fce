"""Stack profiles: which services a stack runs and how the launcher starts each one.

A profile is a TOML file (``launch/profiles/<name>.toml`` or any path)::

    [stack]
    ns = "tb3"                                   # optional, default tb3
    services = ["sim", "localization", ...]     # start order

    [service.sim]
    module = "services.sim"                      # run as `python -m <module>`
    args = ["--seed", "3"]                       # optional extra arguments
    resume_pose = false                          # optional: on restart pass --initial-pose
                                                 #   from the last <ns>/pose the launcher saw

    [sim]                                        # the service's own config table, read by the
    world = "turtlebot3_world"                   #   service from the same file (--config)

The service's name (the key under ``[service.*]``) must be the name it declares its liveliness
token with, ``<ns>/alive/<name>``: that is how the launcher knows it is up.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.config import ConfigError, read_toml

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"
DEFAULT_PROFILE = "default"


@dataclass(frozen=True)
class ServiceEntry:
    name: str
    module: str
    args: tuple[str, ...] = ()
    resume_pose: bool = False


@dataclass(frozen=True)
class Profile:
    path: Path
    ns: str
    services: tuple[ServiceEntry, ...]

    def service(self, name: str) -> ServiceEntry | None:
        return next((s for s in self.services if s.name == name), None)


def profile_path(name_or_path: str) -> Path:
    """A profile by name (``launch/profiles/<name>.toml``) or by path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ConfigError(f"profile {name_or_path}: file not found")
        return p.resolve()
    candidate = PROFILES_DIR / f"{name_or_path}.toml"
    if not candidate.exists():
        known = ", ".join(sorted(q.stem for q in PROFILES_DIR.glob("*.toml")))
        raise ConfigError(f"profile {name_or_path!r}: no such profile (known: {known})")
    return candidate


def load_profile(name_or_path: str = DEFAULT_PROFILE) -> Profile:
    path = profile_path(name_or_path)
    data = read_toml(path)
    stack = data.get("stack")
    if not isinstance(stack, dict):
        raise ConfigError(f"{path}: missing [stack] table")
    names = stack.get("services")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"{path}: stack.services must be a non-empty list of service names")
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: stack.services lists a service twice")
    ns = stack.get("ns", "tb3")
    if not isinstance(ns, str):
        raise ConfigError(f"{path}: stack.ns must be a string")
    tables = data.get("service", {})
    entries = []
    for name in names:
        t = tables.get(name)
        if not isinstance(t, dict):
            raise ConfigError(f"{path}: stack.services names {name!r} but [service.{name}] "
                              "is missing")
        unknown = set(t) - {"module", "args", "resume_pose"}
        if unknown:
            raise ConfigError(f"{path}: service.{name}: unknown key(s) {', '.join(sorted(unknown))}")
        module = t.get("module")
        if not isinstance(module, str) or not module:
            raise ConfigError(f"{path}: service.{name}.module must be a module name")
        args = t.get("args", [])
        if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
            raise ConfigError(f"{path}: service.{name}.args must be a list of strings")
        resume = t.get("resume_pose", False)
        if not isinstance(resume, bool):
            raise ConfigError(f"{path}: service.{name}.resume_pose must be true or false")
        entries.append(ServiceEntry(name, module, tuple(args), resume))
    return Profile(path, ns, tuple(entries))
