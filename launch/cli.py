"""The `navstack` command: start a stack, look at it, send it goals.

    navstack up [--profile NAME] [--world NAME | --map FILE.yaml] [--rtf F] [--record-mcap F] ...
    navstack status                  which services are alive, the active goal and its tree node
    navstack echo KEY                decoded messages on KEY as JSON lines
    navstack goal X Y [--theta T] [--via X,Y[,THETA] ...] [--planner NAME] [--heuristic H]
                  [--wait] [--timeout S]
    navstack cancel [ID]             the goal ID, or the active goal
    navstack demo                    the whole stack, one goal, a summary
    navstack secure DIR              certificates and configs for a locked bus (compose)

KEY may be relative to the namespace (``pose``) or a full key expression (``tb3/pose``,
``tb3/**``). Every subcommand takes ``--connect``, ``--ns`` and ``--zenoh-config``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import uuid
from typing import Any

import zenoh

from common import messages as m
from common.config import ConfigError
from common.keys import DEFAULT_NS, Keys
from common.cli_args import add_common_arguments, join_pose_values, pose_triple
from common.client import Client
from common.runtime import setup_logging
from common.session import DEFAULT_ENDPOINT


class NoRouter(Exception):
    """No Zenoh router answered at the endpoint a client command was pointed at."""


def _client(args: argparse.Namespace) -> Client:
    try:
        return Client.open(args.ns, args.mode, args.connect, args.zenoh_config)
    except zenoh.ZError as exc:
        where = ", ".join(args.connect or [DEFAULT_ENDPOINT])
        reason = str(exc).split("  at ")[0]
        raise NoRouter(f"cannot reach a Zenoh router at {where} ({reason}); is `navstack up` "
                       "running there? (--connect ENDPOINT points elsewhere)") from None


def _full_key(keys: Keys, key: str) -> str:
    return key if key.startswith(keys.ns + "/") or key == keys.ns else f"{keys.ns}/{key}"


# -- up --------------------------------------------------------------------------------------


def cmd_up(args: argparse.Namespace) -> int:
    from launch.launcher import LaunchOptions, Launcher
    from launch.profile import load_profile

    try:
        profile = load_profile(args.profile)
    except ConfigError as exc:
        print(f"navstack up: {exc}", file=sys.stderr)
        return 2
    sim_args: list[str] = []
    for flag, value in (("--world", args.world), ("--map", args.map), ("--rtf", args.rtf),
                        ("--seed", args.seed)):
        if value is not None:
            sim_args += [flag, str(value)]
    if args.spawn is not None:
        sim_args.append("--spawn=" + ",".join(str(v) for v in args.spawn))  # one token: may start with -
    initial_pose = args.spawn
    if initial_pose is None:
        initial_pose = _spawn_of(profile, args)
    ros2_args: list[str] = []
    if args.record_mcap:
        if profile.service("ros2") is None or args.no_ros2:
            print(f"navstack up: --record-mcap needs the ros2 service, which profile "
                  f"{args.profile!r} does not run", file=sys.stderr)
            return 2
        ros2_args = ["--record-mcap", os.path.abspath(args.record_mcap)]
    endpoint = args.listen if not args.no_router else (args.connect or [DEFAULT_ENDPOINT])[0]
    zenoh_config: str | None = args.zenoh_config
    service_configs: dict[str, str] = {}
    if args.secure:
        if args.zenoh_config:
            print("navstack up: --secure writes each service's Zenoh config; do not give "
                  "--zenoh-config as well", file=sys.stderr)
            return 2
        try:
            endpoint, zenoh_config, service_configs = _secure_setup(args, profile, endpoint)
        except ValueError as exc:
            print(f"navstack up: --secure: {exc}", file=sys.stderr)
            return 2
    opts = LaunchOptions(endpoint=endpoint, start_router=not args.no_router,
                         zenoh_config=zenoh_config, service_configs=service_configs,
                         ns=args.ns_override,
                         service_args={"sim": sim_args,
                                       "viz": ["--save", args.record] if args.record else [],
                                       "ros2": ros2_args},
                         initial_pose=initial_pose,
                         ready_timeout_s=args.ready_timeout, max_restarts=args.max_restarts,
                         log_level=args.log_level, only=args.only,
                         skip=("ros2",) if args.no_ros2 else ())
    return Launcher(profile, opts).run()


def _secure_setup(args: argparse.Namespace, profile: Any, endpoint: str
                  ) -> tuple[str, str, dict[str, str]]:
    """`up --secure DIR`: certificates (made once), the router's and each service's config."""
    from launch import secure

    names = [e.name for e in profile.services if not args.only or e.name in args.only]
    unknown = [n for n in names if n not in secure.ROLES]
    if unknown:
        raise ValueError(f"no role for service(s) {', '.join(unknown)} (roles: "
                         f"{', '.join(secure.ROLES)}; see launch/secure.py)")
    ns = args.ns_override or profile.ns
    setup = secure.prepare(args.secure, ns, endpoint, router_hosts=args.secure_host or ())
    if setup.made:
        print(f"navstack up: made in {setup.directory}: {', '.join(setup.made)}", file=sys.stderr)
    print(f"navstack up: locked bus (TLS, mutual certificates, ACL) in {setup.directory}; "
          f"a user connects with --zenoh-config {setup.roles['user']}", file=sys.stderr)
    own = setup.router if not args.no_router else setup.roles["user"]
    return (secure.tls_endpoint(endpoint), str(own),
            {n: str(setup.roles[n]) for n in names})


def cmd_secure(args: argparse.Namespace) -> int:
    """`navstack secure DIR`: the locked bus's certificates and configs, without starting
    anything (for docker-compose.secure.yml, or a router elsewhere)."""
    from launch import secure

    try:
        setup = secure.prepare(args.directory, args.ns, args.listen, args.connect_to,
                               router_hosts=args.host or (), mount=args.mount)
    except ValueError as exc:
        print(f"navstack secure: {exc}", file=sys.stderr)
        return 2
    made = ", ".join(setup.made) or "nothing (every certificate reused)"
    print(f"{setup.directory}: made {made}; configs for the router and {', '.join(setup.roles)}")
    return 0


def _spawn_of(profile: Any, args: argparse.Namespace) -> tuple[float, float, float] | None:
    """Where the sim will spawn the robot, so localization starts there too."""
    if profile.service("sim") is None:
        return None
    try:
        from common.config import read_toml
        from services.sim.worlds import resolve_spawn
    except ImportError:
        return None
    table = read_toml(profile.path).get("sim", {})
    world = args.world or (None if args.map else table.get("world"))
    map_yaml = args.map or (None if args.world else table.get("map"))
    spawn = table.get("spawn")
    try:
        return resolve_spawn(world, map_yaml, tuple(spawn) if spawn else None)
    except Exception as exc:  # the sim will report the same problem with more context
        print(f"navstack up: cannot resolve the spawn pose: {exc}", file=sys.stderr)
        return None


# -- status / echo ---------------------------------------------------------------------------


def navigator_tree(session: zenoh.Session, keys: Keys, timeout_s: float) -> dict[str, Any] | None:
    """The navigator's answer on `<ns>/navigator/tree` (JSON), or None."""
    for reply in session.get(keys.navigator_tree, timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            info = json.loads(reply.ok.payload.to_bytes())
        except (UnicodeDecodeError, json.JSONDecodeError):
            continue
        if isinstance(info, dict):
            return info
    return None


def cmd_status(args: argparse.Namespace) -> int:
    from services.navigator.tree import ascii_tree

    keys = Keys(args.ns)
    with _client(args) as c:
        names = sorted(c.alive_services(args.timeout))
        info = navigator_tree(c.session, keys, args.timeout) if "navigator" in names else None
    if not names:
        print(f"no navstack service alive in namespace {keys.ns}")
        return 1
    for n in names:
        print(f"{n}: alive")
    if info is not None:
        goal = info.get("goal")
        if not goal:
            print("navigator: no active goal")
        else:
            legs = int(goal.get("legs", 1))
            print(f"navigator: goal {goal.get('id')} {goal.get('state')}"
                  + (f", waypoint {goal.get('waypoint')} of {legs - 1}" if legs > 1 else "")
                  + f", {float(goal.get('distance_remaining', 0.0)):.2f} m to go"
                  + (f" ({goal.get('reason')})" if goal.get("reason") else ""))
            print(f"navigator: running {info.get('running') or '-'}")
            if args.tree and info.get("tree"):
                for line in ascii_tree({"root": info["tree"]}):
                    print(f"  {line}")
    return 0


def _summarise(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _summarise(v) for k, v in obj.items()}
    if isinstance(obj, list) and obj and isinstance(obj[0], (list, float, int)) and len(obj) > 8:
        return f"<array of {len(obj)}>"
    return obj


def cmd_echo(args: argparse.Namespace) -> int:
    keys = Keys(args.ns)
    key = _full_key(keys, args.key)
    types = keys.message_types()
    count = [0]
    done = [False]

    def on_sample(sample: zenoh.Sample) -> None:
        if done[0]:
            return
        k = str(sample.key_expr)
        cls = types.get(k)
        payload = sample.payload.to_bytes()
        record: dict[str, Any] = {"key": k}
        if cls is None:
            record["bytes"] = len(payload)
        else:
            try:
                msg = m.to_dict(m.decode(cls, payload))
                record["type"] = cls.__name__
                record["msg"] = msg if args.arrays else _summarise(msg)
            except m.MessageError as exc:
                record["error"] = str(exc)
        print(json.dumps(record), flush=True)
        count[0] += 1
        if args.count and count[0] >= args.count:
            done[0] = True

    with _client(args) as c:
        sub = c.session.declare_subscriber(key, on_sample)
        deadline = time.monotonic() + args.timeout if args.timeout else None
        try:
            while not done[0] and (deadline is None or time.monotonic() < deadline):
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
        sub.undeclare()
    return 0 if count[0] or not args.count else 1


# -- goal / cancel ---------------------------------------------------------------------------


def _status_line(st: m.NavStatus) -> str:
    line = f"[{st.stamp:8.2f}] {st.goal_id}: {st.state}"
    if st.state == m.NavState.FOLLOWING:
        line += f" ({st.distance_remaining:.2f} m to go)"
    if st.waypoint:
        line += f" [waypoint {st.waypoint}]"
    if st.reason:
        line += f": {st.reason}"
    return line


def send_goal(client: Client, goal: m.Goal, wait: bool, timeout_s: float,
              out: Any = sys.stdout) -> tuple[int, list[m.NavStatus]]:
    """Put `goal`; with `wait`, follow its NavStatus to an end state. (exit code, statuses)."""
    statuses: list[m.NavStatus] = []

    def on_status(st: m.NavStatus) -> None:
        if (not statuses or (st.state, st.waypoint) != (statuses[-1].state, statuses[-1].waypoint)
                or st.state == m.NavState.FOLLOWING):
            print(_status_line(st), file=out, flush=True)
        statuses.append(st)

    def put() -> None:
        client.put(client.keys.goal, goal)
        print(f"goal {goal.id} sent: x={goal.x} y={goal.y}"
              + (f" theta={goal.theta}" if goal.theta is not None else "")
              + (f" via {len(goal.via)} waypoint(s)" if goal.via else ""), file=out, flush=True)

    if not wait:
        put()
        return 0, statuses
    end = client.wait_terminal(goal.id or "", timeout_s, on_status=on_status, send=put)
    if end is None:
        print(f"goal {goal.id}: no end state within {timeout_s:.0f} s", file=out, flush=True)
        return 3, statuses
    return (0 if end.state == m.NavState.SUCCEEDED else 1), statuses


def waypoint(text: str) -> tuple[float, ...]:
    """An argparse type: ``X,Y`` or ``X,Y,THETA`` (m, m, rad), finite numbers."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected X,Y or X,Y,THETA, got {text!r}")
    return values


def cmd_goal(args: argparse.Namespace) -> int:
    goal = m.Goal(x=args.x, y=args.y, theta=args.theta, id=args.id or f"cli-{uuid.uuid4().hex[:8]}",
                  via=list(args.via) if args.via else None, planner=args.planner,
                  heuristic=args.heuristic)
    with _client(args) as c:
        code, _ = send_goal(c, goal, args.wait, args.timeout)
    return code


def cmd_cancel(args: argparse.Namespace) -> int:
    keys = Keys(args.ns)
    goal_id = args.goal_id or args.id
    with _client(args) as c:
        c.put(keys.goal_cancel, m.Cancel(id=goal_id))
    print(f"cancel sent{' for ' + goal_id if goal_id else ' for the active goal'}")
    return 0


# -- parser ----------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="navstack", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_)
        add_common_arguments(p)
        return p

    up = add("up", "start a Zenoh router and every service of a stack profile")
    up.add_argument("--profile", default="default",
                    help="profile name (launch/profiles/NAME.toml) or TOML path (default: default)")
    up.add_argument("--listen", default=DEFAULT_ENDPOINT,
                    help="endpoint the router listens on (default: %(default)s)")
    up.add_argument("--no-router", action="store_true",
                    help="do not start a router; connect the services to --connect instead")
    up.add_argument("--world", help="world name (launch/worlds/NAME.toml) or TOML path")
    up.add_argument("--map", help="a ROS map_server YAML to simulate instead of a world")
    up.add_argument("--spawn", type=pose_triple, help="spawn pose X,Y,THETA (m, m, rad)")
    up.add_argument("--rtf", type=float, help="sim real-time factor (default 1.0)")
    up.add_argument("--seed", type=int, help="sim noise seed")
    up.add_argument("--record", metavar="FILE.rrd",
                    help="have the viz service save its rerun recording to FILE.rrd")
    up.add_argument("--record-mcap", metavar="FILE.mcap",
                    help="have the ros2 service record the ROS 2 view to a rosbag2-compatible "
                         "MCAP file (ros2 bag play, Foxglove)")
    up.add_argument("--no-ros2", action="store_true",
                    help="do not start the ros2 service (the ROS 2 view) of the profile")
    up.add_argument("--only", nargs="+", metavar="SERVICE", help="start only these services")
    up.add_argument("--ready-timeout", type=float, default=20.0,
                    help="seconds to wait for every service to come up (default: %(default)s)")
    up.add_argument("--max-restarts", type=int, default=5,
                    help="restarts per service before giving up (default: %(default)s)")
    up.add_argument("--secure", metavar="DIR",
                    help="lock the bus: TLS with mutual certificates and the access-control list "
                         "by role; the CA, certificates and configs are made in DIR once and "
                         "reused (docs/deploy.md)")
    up.add_argument("--secure-host", action="append", metavar="HOST",
                    help="with --secure: a further name or address the router's certificate "
                         "carries (repeatable; the --listen host is always there)")
    up.set_defaults(func=cmd_up)

    se = sub.add_parser("secure", help="make the locked bus's CA, certificates and Zenoh "
                        "configs in DIR (once; later runs reuse them)")
    se.add_argument("directory", metavar="DIR")
    se.add_argument("--ns", default=DEFAULT_NS, help="namespace the ACL is written for")
    se.add_argument("--listen", default="tls/[::]:7447",
                    help="the router's endpoint (default: %(default)s)")
    se.add_argument("--connect-to", metavar="ENDPOINT", default="tls/router:7447",
                    help="the endpoint the services connect to (default: %(default)s)")
    se.add_argument("--host", action="append", metavar="HOST",
                    help="a further name or address for the router's certificate (repeatable)")
    se.add_argument("--mount", metavar="PATH", default=None,
                    help="the path the processes see DIR at (compose: /secure)")
    se.set_defaults(func=cmd_secure, log_level="info")

    st = add("status", "list the services alive in the namespace (from liveliness tokens), the "
                       "active goal and the running node of the navigator's tree")
    st.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for replies")
    st.add_argument("--tree", action="store_true", help="print the navigator's whole tree")
    st.set_defaults(func=cmd_status)

    ec = add("echo", "print the messages on a key as JSON lines")
    ec.add_argument("key", help="key relative to the namespace (pose) or full (tb3/**)")
    ec.add_argument("--count", type=int, default=0, help="exit after N messages")
    ec.add_argument("--timeout", type=float, default=0.0, help="exit after S seconds")
    ec.add_argument("--arrays", action="store_true", help="print arrays in full")
    ec.set_defaults(func=cmd_echo)

    go = add("goal", "send a navigation goal")
    go.add_argument("x", type=float, help="goal x in the map frame (m)")
    go.add_argument("y", type=float, help="goal y in the map frame (m)")
    go.add_argument("--theta", type=float, default=None, help="goal heading (rad); default any")
    go.add_argument("--id", default=None, help="goal id (default: a fresh one)")
    go.add_argument("--via", type=waypoint, action="append", metavar="X,Y[,THETA]",
                    help="a waypoint visited before X Y, repeatable (in order)")
    go.add_argument("--planner", default=None, metavar="NAME",
                    help="a planner the planner service registers (astar, dijkstra, ...); "
                         "default: the profile's")
    go.add_argument("--heuristic", choices=m.HEURISTICS, default=None)
    go.add_argument("--wait", action="store_true", help="follow the goal's status to its end")
    go.add_argument("--timeout", type=float, default=300.0,
                    help="with --wait: give up after S seconds (default: %(default)s)")
    go.set_defaults(func=cmd_goal)

    ca = add("cancel", "cancel the active goal, or the goal ID")
    ca.add_argument("goal_id", nargs="?", default=None, metavar="ID",
                    help="the goal to cancel (default: the active one)")
    ca.add_argument("--id", default=None, help=argparse.SUPPRESS)
    ca.set_defaults(func=cmd_cancel)

    try:
        from launch import mapping_cli
    except ImportError:  # the mapping subcommands ship with services/mapping
        pass
    else:
        mapping_cli.register(add)

    try:
        from launch import demo
    except ImportError:
        pass
    else:
        dm = add("demo", "run the whole stack, send a goal, print a summary")
        demo.add_arguments(dm)
        dm.set_defaults(func=demo.cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    argv = join_pose_values(list(sys.argv[1:] if argv is None else argv))
    args = parser.parse_args(argv)
    if args.command == "up":
        # `--ns` on `up` overrides the profile's namespace only when given explicitly.
        explicit = any(a == "--ns" or a.startswith("--ns=") for a in argv)
        args.ns_override = args.ns if explicit else None
    setup_logging(args.log_level)
    try:
        code = args.func(args)
    except NoRouter as exc:
        print(f"navstack {args.command}: {exc}", file=sys.stderr)
        code = 1
    sys.exit(code)


if __name__ == "__main__":
    main()
