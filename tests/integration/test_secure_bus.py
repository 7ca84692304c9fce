"""The locked bus (issue 15, item 4) with a real router: TLS with mutual certificates on
127.0.0.1, the access-control list by role (launch/secure.py), and the whole stack driving a
goal through it (`navstack up --secure DIR`).

The router is the Python one (a zenoh session in router mode, as the launcher opens it): these
tests are also the evidence that it enforces TLS, mTLS and ``access_control``.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from common import messages as m
from common.keys import Keys
from common.session import open_router, open_session
from launch import secure
from tests.support import ServiceProcess, free_port, wait_until

pytestmark = pytest.mark.integration

NS = "sectest"
KEYS = Keys(NS)


class Bus:
    def __init__(self, directory: Path) -> None:
        self.port = free_port()
        self.listen = f"tls/127.0.0.1:{self.port}"
        self.setup = secure.prepare(directory, NS, self.listen)
        self.router = open_router([self.listen], str(self.setup.router))
        self.sessions: list[zenoh.Session] = []

    def session(self, role: str) -> zenoh.Session:
        s = open_session(config_file=str(self.setup.roles[role]))
        self.sessions.append(s)
        return s

    def close(self) -> None:
        for s in self.sessions:
            s.close()
        self.router.close()


@pytest.fixture(scope="module")
def bus(tmp_path_factory) -> Iterator[Bus]:
    b = Bus(tmp_path_factory.mktemp("secure"))
    try:
        yield b
    finally:
        b.close()


class Seen:
    """Every (key, payload) a subscription receives."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.items: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def has(self, key: str, payload: bytes) -> bool:
        with self._lock:
            return (key, payload) in self.items


def _open_fails(conf: zenoh.Config) -> bool:
    try:
        s = zenoh.open(conf)
    except zenoh.ZError:
        return True
    s.close()
    return False


def _conf(endpoint: str, **tls: str | bool) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    for k, v in tls.items():
        conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    return conf


def test_certificates_are_made_once_and_reused(bus, tmp_path):
    assert bus.setup.made[0] == "ca" and "router" in bus.setup.made
    assert set(secure.ROLES) <= set(bus.setup.made)
    again = secure.prepare(bus.setup.directory, NS, bus.listen)
    assert again.made == ()  # everything reused
    assert (bus.setup.directory / "ca.key").stat().st_mode & 0o077 == 0
    # a certificate signed by another CA is replaced, the rest kept
    other = secure.prepare(tmp_path / "other", NS, bus.listen)
    (bus.setup.directory / "user.pem").write_bytes((other.directory / "user.pem").read_bytes())
    (bus.setup.directory / "user.key").write_bytes((other.directory / "user.key").read_bytes())
    assert secure.prepare(bus.setup.directory, NS, bus.listen).made == ("user",)


def test_a_session_without_a_valid_certificate_connects_to_nothing(bus, tmp_path):
    ca = str(bus.setup.directory / "ca.pem")
    assert _open_fails(_conf(f"tcp/127.0.0.1:{bus.port}"))  # no TLS at all
    assert _open_fails(_conf(bus.listen, root_ca_certificate=ca))  # TLS, no certificate
    assert _open_fails(_conf(bus.listen, root_ca_certificate=ca, enable_mtls=True))
    other = secure.prepare(tmp_path / "rogue", NS, bus.listen)  # a certificate of another CA
    assert _open_fails(_conf(bus.listen, root_ca_certificate=ca,
                             connect_certificate=str(other.directory / "user.pem"),
                             connect_private_key=str(other.directory / "user.key"),
                             enable_mtls=True))
    # ...while the user's own certificate connects
    assert not _open_fails(_conf(bus.listen, root_ca_certificate=ca,
                                 connect_certificate=str(bus.setup.directory / "user.pem"),
                                 connect_private_key=str(bus.setup.directory / "user.key"),
                                 enable_mtls=True))


def test_roles_put_only_their_keys(bus):
    viz, user = bus.session("viz"), bus.session("user")
    sim, controller, navigator = bus.session("sim"), bus.session("controller"), \
        bus.session("navigator")
    seen = Seen(viz, KEYS.all)  # viz reads everything
    ctl_seen = Seen(controller, KEYS.clock)  # the controller's own view of the clock
    time.sleep(0.5)
    forged = {KEYS.clock: m.encode(m.Clock(stamp=-100.0)),
              KEYS.cmd_vel: m.encode(m.Twist(stamp=0.0, v=0.22, w=0.0)),
              KEYS.nav_status: m.encode(m.NavStatus(stamp=0.0, goal_id="forged",
                                                    state="succeeded", reason="",
                                                    distance_remaining=0.0)),
              KEYS.path: b"forged path", KEYS.map: b"forged map"}
    # A first goal, once it is seen, shows the user's session knows the subscribers; a second
    # one, put after the forged messages on the same session, arrives after them if they arrive.
    before = m.encode(m.Goal(x=1.0, y=0.5, id="user-goal-before"))
    goal = m.encode(m.Goal(x=1.0, y=0.5, id="user-goal"))
    user.put(KEYS.goal, before)
    assert wait_until(lambda: seen.has(KEYS.goal, before), 5), seen.items
    for key, payload in forged.items():
        user.put(key, payload)
    user.put(KEYS.goal, goal)
    token = user.liveliness().declare_token(KEYS.alive("sim"))
    # the roles that own those keys
    sim.put(KEYS.clock, b"sim clock")
    controller.put(KEYS.cmd_vel, b"controller cmd_vel")
    navigator.put(KEYS.nav_status, b"navigator status")
    assert wait_until(lambda: seen.has(KEYS.goal, goal) and seen.has(KEYS.clock, b"sim clock")
                      and seen.has(KEYS.cmd_vel, b"controller cmd_vel")
                      and seen.has(KEYS.nav_status, b"navigator status")
                      and ctl_seen.has(KEYS.clock, b"sim clock"), 5), seen.items
    time.sleep(0.5)
    for key, payload in forged.items():
        assert not seen.has(key, payload), key
        assert not ctl_seen.has(key, payload), key
    alive = [str(r.ok.key_expr) for r in viz.liveliness().get(KEYS.alive_all, timeout=1)
             if r.ok is not None]
    assert KEYS.alive("sim") not in alive  # a user cannot pose as a service
    token.undeclare()


def test_the_router_drops_over_size_payloads(bus):
    from common import limits

    user, viz = bus.session("user"), bus.session("viz")
    seen = Seen(viz, KEYS.all)
    time.sleep(0.5)
    cap = limits.for_key(KEYS.goal).max_bytes
    over = b"{" + b" " * cap  # one byte over, payload only (no attachment)
    user.put(KEYS.goal, b"first", congestion_control=zenoh.CongestionControl.BLOCK)
    user.put(KEYS.goal, over, congestion_control=zenoh.CongestionControl.BLOCK)
    user.put(KEYS.goal, over[:cap], congestion_control=zenoh.CongestionControl.BLOCK)
    user.put(KEYS.goal, b"last", congestion_control=zenoh.CongestionControl.BLOCK)
    assert wait_until(lambda: seen.has(KEYS.goal, b"last"), 5)
    assert seen.has(KEYS.goal, over[:cap]) and not seen.has(KEYS.goal, over)


def test_only_the_owner_answers_queries(bus):
    user, sim, viz = bus.session("user"), bus.session("sim"), bus.session("viz")
    fake = user.declare_queryable(KEYS.landmark_map, lambda q: q.reply(KEYS.landmark_map,
                                                                        b"forged"))
    real = sim.declare_queryable(KEYS.landmark_map, lambda q: q.reply(KEYS.landmark_map,
                                                                       b"from the sim"))
    time.sleep(0.5)
    replies = [r.ok.payload.to_bytes() for r in viz.get(KEYS.landmark_map, timeout=2)
               if r.ok is not None]
    assert replies == [b"from the sim"]
    fake.undeclare()
    real.undeclare()
    # planner/clear changes the costmap: only the navigator may ask for it
    planner, navigator = bus.session("planner"), bus.session("navigator")
    clear = planner.declare_queryable(f"{NS}/planner/clear",
                                      lambda q: q.reply(f"{NS}/planner/clear", b"cleared"))
    time.sleep(0.5)

    def ask(s: zenoh.Session) -> list[bytes]:
        return [r.ok.payload.to_bytes() for r in s.get(f"{NS}/planner/clear", timeout=2)
                if r.ok is not None]

    assert ask(navigator) == [b"cleared"]
    assert ask(user) == [] and ask(viz) == []
    clear.undeclare()


def test_the_ros2_view_keeps_to_its_role(bus):
    ros2, user, viz = bus.session("ros2"), bus.session("user"), bus.session("viz")
    seen = Seen(viz, "0/**")
    time.sleep(0.5)
    scan = "0/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_x"
    goal_pose = "0/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_x"
    cmd_vel = "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_x"
    ros2.put(scan, b"ros2 scan")
    user.put(goal_pose, b"rviz goal")  # RViz2's 2D Goal Pose, from a user certificate
    user.put(scan, b"forged scan")
    user.put(cmd_vel, b"forged cmd_vel")
    assert wait_until(lambda: seen.has(scan, b"ros2 scan") and seen.has(goal_pose, b"rviz goal"),
                      5), seen.items
    time.sleep(0.5)
    assert not seen.has(scan, b"forged scan") and not seen.has(cmd_vel, b"forged cmd_vel")


def _profile_with_ros2(tmp: Path) -> Path:
    """The headless profile plus the ros2 service (as tests/integration/test_ros2_view.py)."""
    from tests.support import REPO

    text = (REPO / "launch" / "profiles" / "headless.toml").read_text()
    out = []
    for line in text.splitlines():
        if line.strip().startswith("services ="):
            line = line.rstrip().rstrip("]") + ', "ros2"]'
        out.append(line)
    out += ["", "[service.ros2]", 'module = "services.ros2"', "", "[ros2]", ""]
    path = tmp / "secure.toml"
    path.write_text("\n".join(out))
    return path


@pytest.mark.timeout(240)
def test_the_secure_stack_drives_a_goal(tmp_path):
    """The whole stack on the locked bus, the navigator included: a user session (the user's
    certificate) puts a goal, the navigator plans it with the planner and has the controller
    drive it, and the user reads its NavStatus, the navigator's tree and the ROS 2 view."""
    port = free_port()
    profile = str(_profile_with_ros2(tmp_path))
    launcher = ServiceProcess("launch", None, ["up", "--profile", profile, "--secure",
                                               str(tmp_path / "pki"), "--listen",
                                               f"tcp/127.0.0.1:{port}", "--rtf", "4", "--ns",
                                               NS, "--ready-timeout", "90"])
    sessions: list[zenoh.Session] = []
    try:
        assert launcher.wait_for_output("ready:", 90), launcher.text()[-4000:]
        assert f"tls/127.0.0.1:{port}" in launcher.text()
        ready = launcher.text().split("ready:", 1)[1].split("\n", 1)[0]
        assert "ros2" in ready and "navigator" in ready
        user = open_session(config_file=str(tmp_path / "pki" / "user.json5"))
        sessions += [user]
        ros_topics: set[str] = set()
        user.declare_subscriber(
            "0/**", lambda s: ros_topics.add("/".join(str(s.key_expr).split("/")[1:3])))
        statuses: list[m.NavStatus] = []
        user.declare_subscriber(KEYS.nav_status, lambda s: statuses.append(
            m.decode(m.NavStatus, s.payload.to_bytes())))
        time.sleep(1.0)  # the planner sees a first pose; the subscription reaches the router
        user.put(KEYS.goal, m.encode(m.Goal(x=-1.0, y=-0.5, id="secure")))

        def ended() -> m.NavStatus | None:
            return next((s for s in statuses if s.goal_id == "secure"
                         and s.state in m.TERMINAL_STATES), None)

        assert wait_until(lambda: ended() is not None, 90), (statuses[-3:],
                                                             launcher.text()[-3000:])
        end = ended()
        assert end is not None and end.state == m.NavState.SUCCEEDED, end
        assert [s.state for s in statuses if s.goal_id == "secure"][0] == m.NavState.ACCEPTED
        tree = [r.ok.payload.to_bytes() for r in user.get(f"{NS}/navigator/tree", timeout=2)
                if r.ok is not None]
        assert tree and json.loads(tree[0])["goal"] is None  # the navigator answers: idle
        # the ROS 2 view is served through the locked bus too (read with a user certificate;
        # ns sectest is the ROS namespace /sectest: keys 0/sectest/<topic>/...)
        assert {f"{NS}/{t}" for t in ("clock", "scan", "odom", "pose", "tf", "cmd_vel", "plan")
                } <= ros_topics, ros_topics
        assert "Traceback" not in launcher.text()
    finally:
        for s in sessions:
            s.close()
        assert launcher.stop(grace_s=30) == 0  # a clean stop (slow on a busy machine)
