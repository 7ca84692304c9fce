"""The locked bus: a local certificate authority, one certificate per role, and the Zenoh
configs of a router that speaks only TLS with mutual certificates and enforces an access-control
list by role (ARCHITECTURE.md, "Security"; docs/reliability.md explains the threat model).

`prepare(directory, ns, ...)` makes, once, in `directory`:

* ``ca.pem`` / ``ca.key``: a self-signed CA (ECDSA P-256, 10 years);
* ``<role>.pem`` / ``<role>.key`` for the router and every role of `ROLES`, signed by the CA,
  the certificate's common name being the role (that is what the router's ACL matches);
  the router's also names the hosts clients reach it by (subject alternative names);
* ``router.json5`` and ``<role>.json5``: Zenoh configs (strict JSON, valid JSON5).

Later runs reuse what is there: a key or certificate is made again only when it is missing,
unreadable, not signed by the CA in the directory, expiring within 30 days, or (the router's) does
not name a host asked for. Private keys are written mode 0600.

The ACL (`acl_config`) denies by default; per role it allows:

* every role: subscribe to ``<ns>/**`` and the ROS 2 view ``0/**``, receive puts, query them
  except the planner's ``planner/clear``, see and query liveliness tokens, declare its own
  ``<ns>/alive/<role>``;
* the puts, queryables and replies of `ROLES` (the sim alone ``clock``, ``sim/**``, ``odom``,
  ...; the controller alone ``cmd_vel``; the navigator alone ``nav/status``, ``path``,
  ``controller/behavior``; a user only ``goal``, ``goal/cancel``, ``initialpose``, and as a
  ROS 2 tool RViz2's ``/goal_pose`` and ``/initialpose``).

The router also drops a put, query or reply over its key's byte cap (`size_filters`, Zenoh's
``low_pass_filter``), the caps every service checks itself (common/limits.py).

The table is the target architecture's, and main's since the planner and the controller became
servers: no role but the navigator puts nav/status, path or controller/behavior.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common import limits

CA_NAME = "navstack-ca"
ROUTER_ROLE = "router"
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
VALID_DAYS_CA = 3650
VALID_DAYS_LEAF = 825
RENEW_BEFORE_DAYS = 30
ROS_DOMAIN = "0"
"""rmw_zenoh's default domain (ROS_DOMAIN_ID 0): the first chunk of every ROS key."""


@dataclass(frozen=True)
class Role:
    """What one role may do on the bus, beyond reading: keys relative to ``<ns>/`` unless they
    begin with ``/`` (then absolute, the slash removed: ROS 2 keys and liveliness)."""

    puts: tuple[str, ...] = ()
    queryables: tuple[str, ...] = ()
    queries: tuple[str, ...] = ()
    """Queries beyond the reading everyone has (``planner/clear``)."""
    tokens: tuple[str, ...] = ()
    """Liveliness tokens beyond its own ``alive/<role>``."""
    doc: str = ""


ROLES: dict[str, Role] = {
    "sim": Role(puts=("clock", "sim/**", "odom", "scan", "landmarks", "wheels", "map",
                      "landmark_map"),
                queryables=("map", "landmark_map"),
                doc="the world: time, sensors, ground truth, the static map"),
    "localization": Role(puts=("pose",), doc="the EKF: pose"),
    "planner": Role(puts=("costmap",), queryables=("planner/plan", "planner/clear", "costmap"),
                    doc="the planner server: costmap (also as a queryable), planner/plan and "
                        "planner/clear answers"),
    "controller": Role(puts=("cmd_vel", "controller/state", "controller/zones"),
                       doc="the path follower: cmd_vel, its FollowState, the collision "
                           "monitor's zones"),
    "navigator": Role(puts=("nav/status", "path", "controller/behavior"),
                      queryables=("navigator/tree",), queries=("planner/clear",),
                      doc="goal owner: nav/status, path, behaviors; clears the costmap; "
                          "answers navigator/tree (for navstack status)"),
    "mapping": Role(puts=("map", "mapping/correction"), queryables=("map",),
                    doc="SLAM: the map it builds"),
    "viz": Role(doc="reads everything, puts nothing"),
    "ros2": Role(puts=("goal", "initialpose", f"/{ROS_DOMAIN}/**"),
                 queryables=(f"/{ROS_DOMAIN}/**",), tokens=("/@ros2_lv/**", f"/{ROS_DOMAIN}/**"),
                 doc="the ROS 2 view: its ROS keys (and zenoh-ext's cache queryables and "
                     "detection tokens under them), and goal/initialpose from ROS tools"),
    "user": Role(puts=("goal", "goal/cancel", "initialpose", f"/{ROS_DOMAIN}/goal_pose/**",
                       f"/{ROS_DOMAIN}/initialpose/**"),
                 tokens=("/@ros2_lv/**", f"/{ROS_DOMAIN}/**"),
                 doc="a person or tool: goals, cancels, initial poses (also as a ROS 2 tool: "
                     "/goal_pose, /initialpose and its graph tokens); reads the rest"),
}

# --------------------------------------------------------------------------------------------
# Certificates
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Pki:
    """Where the files of one secure directory are."""

    directory: Path

    @property
    def ca_cert(self) -> Path:
        return self.directory / "ca.pem"

    @property
    def ca_key(self) -> Path:
        return self.directory / "ca.key"

    def cert(self, role: str) -> Path:
        return self.directory / f"{role}.pem"

    def key(self, role: str) -> Path:
        return self.directory / f"{role}.key"

    def config(self, role: str) -> Path:
        return self.directory / f"{role}.json5"


def _now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(path, 0o600)


def _read_key(path: Path) -> ec.EllipticCurvePrivateKey | None:
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except (OSError, ValueError, TypeError):
        return None
    return key if isinstance(key, ec.EllipticCurvePrivateKey) else None


def _read_cert(path: Path) -> x509.Certificate | None:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except (OSError, ValueError):
        return None


def _matches(cert: x509.Certificate, key: ec.EllipticCurvePrivateKey) -> bool:
    """Whether `cert` certifies `key`'s public half."""
    fmt = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    return cert.public_key().public_bytes(*fmt) == key.public_key().public_bytes(*fmt)


def _fresh(cert: x509.Certificate) -> bool:
    return cert.not_valid_after_utc - _now() > dt.timedelta(days=RENEW_BEFORE_DAYS)


def _ensure_ca(pki: Pki) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey, bool]:
    """The CA in the directory, made when missing or unusable; (cert, key, made_now)."""
    key, cert = _read_key(pki.ca_key), _read_cert(pki.ca_cert)
    if key is not None and cert is not None and _fresh(cert) and _matches(cert, key):
        return cert, key, False
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, CA_NAME)])
    now = _now()
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=VALID_DAYS_CA))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                         crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    _write_key(pki.ca_key, key)
    pki.ca_cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert, key, True


def _san(hosts: Iterable[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return names


def _leaf_ok(cert: x509.Certificate | None, key: ec.EllipticCurvePrivateKey | None,
             ca: x509.Certificate, role: str, hosts: Sequence[str]) -> bool:
    if cert is None or key is None or not _fresh(cert):
        return False
    if not _matches(cert, key):
        return False
    if cert.issuer != ca.subject:
        return False
    try:
        cert.verify_directly_issued_by(ca)
    except Exception:
        return False
    cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not cn or cn[0].value != role:
        return False
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return False
    return all(n in list(san) for n in _san(hosts))


def _make_leaf(pki: Pki, role: str, hosts: Sequence[str], ca: x509.Certificate,
               ca_key: ec.EllipticCurvePrivateKey) -> None:
    key = ec.generate_private_key(ec.SECP256R1())
    now = _now()
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, role)]))
            .issuer_name(ca.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=VALID_DAYS_LEAF))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                         crl_sign=False, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(_san(hosts)), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    _write_key(pki.key(role), key)
    pki.cert(role).write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def ensure_certificates(directory: str | Path, roles: Iterable[str] = (),
                        router_hosts: Sequence[str] = DEFAULT_HOSTS) -> list[str]:
    """Make what is missing or unusable in `directory`: the CA, the router's certificate (naming
    `router_hosts`), one per role (`ROLES` when `roles` is empty). Returns what was made."""
    pki = Pki(Path(directory))
    pki.directory.mkdir(parents=True, exist_ok=True)
    os.chmod(pki.directory, 0o700)
    ca, ca_key, made_ca = _ensure_ca(pki)
    made = ["ca"] if made_ca else []
    wanted = [(ROUTER_ROLE, tuple(dict.fromkeys([*DEFAULT_HOSTS, *router_hosts])))]
    wanted += [(r, (r,)) for r in (list(roles) or list(ROLES))]
    for role, hosts in wanted:
        if made_ca or not _leaf_ok(_read_cert(pki.cert(role)), _read_key(pki.key(role)), ca,
                                   role, hosts):
            _make_leaf(pki, role, hosts, ca, ca_key)
            made.append(role)
    return made


# --------------------------------------------------------------------------------------------
# Zenoh configs
# --------------------------------------------------------------------------------------------


def _abs(ns: str, key: str) -> str:
    return key[1:] if key.startswith("/") else f"{ns}/{key}"


def acl_config(ns: str, roles: Iterable[str] = ()) -> dict[str, Any]:
    """The router's ``access_control`` section: deny by default, the rights of `ROLES`."""
    names = list(roles) or list(ROLES)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def rule(rid: str, messages: list[str], flows: list[str], keys: list[str],
             permission: str = "allow") -> str:
        rules.append({"id": rid, "messages": messages, "flows": flows, "permission": permission,
                      "key_exprs": keys})
        return rid

    # What every certified role may do: read everything of the namespace, and know who is alive.
    read = rule("read", ["declare_subscriber", "query"], ["ingress"],
                [f"{ns}/**", f"{ROS_DOMAIN}/**"])
    deliver = rule("deliver", ["put", "declare_subscriber", "declare_queryable", "query",
                               "reply", "liveliness_token", "declare_liveliness_subscriber",
                               "liveliness_query"], ["egress"],
                   [f"{ns}/**", f"{ROS_DOMAIN}/**", "@ros2_lv/**"])
    alive = rule("liveliness", ["declare_liveliness_subscriber", "liveliness_query"],
                 ["ingress"], [f"{ns}/alive/**", "@ros2_lv/**", f"{ROS_DOMAIN}/**"])
    clear = rule("no-clear", ["query"], ["ingress"], [f"{ns}/planner/clear"], "deny")
    for name in names:
        role = ROLES[name]
        subjects.append({"id": name, "cert_common_names": [name]})
        own = [read, deliver, alive]
        puts = role.puts
        if puts:
            own.append(rule(f"{name}-put", ["put"], ["ingress"], [_abs(ns, k) for k in puts]))
        if role.queryables:
            own.append(rule(f"{name}-serve", ["declare_queryable", "reply"], ["ingress"],
                            [_abs(ns, k) for k in role.queryables]))
        if role.queries:
            own.append(rule(f"{name}-query", ["query"], ["ingress"],
                            [_abs(ns, k) for k in role.queries]))
        own.append(rule(f"{name}-token", ["liveliness_token"], ["ingress"],
                        [f"{ns}/alive/{name}", *(_abs(ns, k) for k in role.tokens)]))
        if "planner/clear" not in role.queries:
            own.append(clear)
        policies.append({"id": name, "rules": own, "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _tls(pki: Pki, role: str, listen: bool) -> dict[str, Any]:
    tls: dict[str, Any] = {"root_ca_certificate": str(pki.ca_cert),
                           "connect_certificate": str(pki.cert(role)),
                           "connect_private_key": str(pki.key(role)),
                           "enable_mtls": True}
    if listen:
        tls["listen_certificate"] = str(pki.cert(role))
        tls["listen_private_key"] = str(pki.key(role))
    return tls


def size_filters(ns: str) -> list[dict[str, Any]]:
    """The router's ``low_pass_filter``: each key of the contract's byte cap (common/limits.py),
    so an over-size put, query or reply is dropped at the router, before any receiver pays for
    reassembling it (the services check the same caps themselves)."""
    by_cap: dict[int, list[str]] = {}
    for suffix, limit in limits.KEY_LIMITS.items():
        by_cap.setdefault(limit.max_bytes, []).append(f"{ns}/{suffix}")
    return [{"id": f"cap-{cap}", "messages": ["put", "query", "reply"], "key_exprs": keys,
             "size_limit": cap} for cap, keys in sorted(by_cap.items())]


def router_config(directory: str | Path, ns: str, listen: Sequence[str]) -> dict[str, Any]:
    """The router's Zenoh config: TLS only, mutual certificates, the ACL, the byte caps.
    `directory`: where the router will find the certificates (a container's mount point may
    differ from the host's)."""
    pki = Pki(Path(directory))
    return {"mode": "router",
            "listen": {"endpoints": list(listen)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {"link": {"protocols": ["tls"],
                                   "tls": _tls(pki, ROUTER_ROLE, listen=True)}},
            "access_control": acl_config(ns),
            "low_pass_filter": size_filters(ns)}


def client_config(directory: str | Path, role: str, connect: Sequence[str]) -> dict[str, Any]:
    """A service's (or user's) Zenoh config: client of the router over TLS, its certificate."""
    pki = Pki(Path(directory))
    return {"mode": "client",
            "connect": {"endpoints": list(connect)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {"link": {"protocols": ["tls"], "tls": _tls(pki, role, listen=False)}}}


def tls_endpoint(endpoint: str) -> str:
    """``tcp/HOST:PORT`` -> ``tls/HOST:PORT`` (a TLS endpoint is left as it is)."""
    proto, sep, rest = endpoint.partition("/")
    if not sep:
        raise ValueError(f"endpoint {endpoint!r}: expected PROTO/HOST:PORT")
    if proto not in ("tcp", "tls"):
        raise ValueError(f"endpoint {endpoint!r}: the secure bus speaks tls only")
    return f"tls/{rest}"


@dataclass(frozen=True)
class SecureSetup:
    """The files `prepare` wrote: the router's config and each role's."""

    directory: Path
    router: Path
    roles: dict[str, Path] = field(default_factory=dict)
    made: tuple[str, ...] = ()


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    path.write_text(json.dumps(obj, indent=2) + "\n")
    os.chmod(path, 0o600)


def prepare(directory: str | Path, ns: str, listen: str, connect: str | None = None,
            router_hosts: Sequence[str] = (), mount: str | None = None) -> SecureSetup:
    """Certificates (made once, reused) and the router's and every role's Zenoh config.

    `listen`: the router's endpoint; `connect`: the endpoint clients use (default `listen`);
    both ``tcp/`` or ``tls/``, written as ``tls/``. `router_hosts`: extra names the router's
    certificate must carry (the host of `connect` always is). `mount`: the path the configs
    name the certificates by, when the processes see `directory` elsewhere (``/secure`` in
    docker-compose.secure.yml); default `directory` itself.
    """
    d = Path(directory).resolve()
    listen_tls = tls_endpoint(listen)
    connect_tls = tls_endpoint(connect or listen)
    host = connect_tls.partition("/")[2].rsplit(":", 1)[0].strip("[]")
    hosts = tuple(dict.fromkeys([*router_hosts, host] if host not in ("0.0.0.0", "::") else
                                router_hosts))
    made = ensure_certificates(d, router_hosts=hosts)
    seen_as = Path(mount) if mount else d
    router = Pki(d).config(ROUTER_ROLE)
    _write_json(router, router_config(seen_as, ns, [listen_tls]))
    roles = {}
    for role in ROLES:
        p = Pki(d).config(role)
        _write_json(p, client_config(seen_as, role, [connect_tls]))
        roles[role] = p
    return SecureSetup(d, router, roles, tuple(made))
