"""The locked bus's access-control list (launch/secure.py) against ARCHITECTURE.md "Security",
and its certificates (made once, reused, each naming its role)."""

from __future__ import annotations

from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID

from launch import secure
from launch.profile import PROFILES_DIR, load_profile

NS = "tb3"
SOLE = {  # ARCHITECTURE.md: "the sim alone may put ...", and so on
    "sim": ["clock", "sim/truth", "sim/collision", "sim/actors", "odom", "scan", "landmarks",
            "wheels"],
    "controller": ["cmd_vel"],
    "navigator": ["nav/status", "path", "controller/behavior"],
}


def puts_allowed(acl: dict, role: str) -> list[str]:
    rules = {r["id"]: r for r in acl["rules"]}
    (policy,) = [p for p in acl["policies"] if p["subjects"] == [role]]
    keys = []
    for rid in policy["rules"]:
        r = rules[rid]
        if "put" in r["messages"] and "ingress" in r["flows"] and r["permission"] == "allow":
            keys += r["key_exprs"]
    return keys


def may_put(acl: dict, role: str, key: str) -> bool:
    """Whether `role` may put `key` (a key expression in the list, or under a `/**` in it)."""
    full = f"{NS}/{key}"
    return any(k == full or (k.endswith("/**") and full.startswith(k[:-2]))
               for k in puts_allowed(acl, role))


def test_the_owners_alone_put_their_keys():
    acl = secure.acl_config(NS)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    for owner, keys in SOLE.items():
        for key in keys:
            assert may_put(acl, owner, key), (owner, key)
            others = [r for r in secure.ROLES if r != owner and may_put(acl, r, key)]
            assert others == [], (key, others)


def test_a_user_puts_only_goal_cancel_and_initialpose():
    acl = secure.acl_config(NS)
    puts = puts_allowed(acl, "user")
    assert sorted(k for k in puts if k.startswith(f"{NS}/")) == sorted(
        f"{NS}/{k}" for k in ("goal", "goal/cancel", "initialpose"))
    # the same two inputs as a ROS 2 tool sends them (RViz2's 2D Goal Pose / Pose Estimate)
    assert sorted(k for k in puts if not k.startswith(f"{NS}/")) == [
        f"{secure.ROS_DOMAIN}/goal_pose/**", f"{secure.ROS_DOMAIN}/initialpose/**"]
    assert puts_allowed(acl, "viz") == []


def test_every_role_is_a_subject_of_its_own_certificate_name():
    acl = secure.acl_config(NS)
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == {
        r: [r] for r in secure.ROLES}
    assert len({r["id"] for r in acl["rules"]}) == len(acl["rules"])  # ids are unique


def test_every_service_of_every_profile_has_a_role():
    for path in sorted(PROFILES_DIR.glob("*.toml")):
        for entry in load_profile(str(path)).services:
            assert entry.name in secure.ROLES, (path.name, entry.name)


def test_certificates_name_their_role_and_are_reused(tmp_path: Path):
    made = secure.ensure_certificates(tmp_path, router_hosts=("robot.local",))
    assert made == ["ca", "router", *secure.ROLES]
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    for role in [secure.ROUTER_ROLE, *secure.ROLES]:
        cert = x509.load_pem_x509_certificate((tmp_path / f"{role}.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == role
        cert.verify_directly_issued_by(ca)
        assert (tmp_path / f"{role}.key").stat().st_mode & 0o777 == 0o600
    router = x509.load_pem_x509_certificate((tmp_path / "router.pem").read_bytes())
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"localhost", "robot.local"} <= set(names.get_values_for_type(x509.DNSName))
    assert secure.ensure_certificates(tmp_path, router_hosts=("robot.local",)) == []
    # a new host name for the router re-issues the router's certificate only
    assert secure.ensure_certificates(tmp_path, router_hosts=("other.lan",)) == ["router"]
    (tmp_path / "ca.key").unlink()  # a lost CA key: a new CA, everything re-issued
    assert secure.ensure_certificates(tmp_path)[:2] == ["ca", "router"]


def test_endpoints_become_tls():
    assert secure.tls_endpoint("tcp/127.0.0.1:7447") == "tls/127.0.0.1:7447"
    assert secure.tls_endpoint("tls/[::]:7447") == "tls/[::]:7447"
    with pytest.raises(ValueError, match="tls only"):
        secure.tls_endpoint("udp/127.0.0.1:7447")


def test_the_router_holds_every_key_to_its_byte_cap():
    from common import limits

    filters = secure.size_filters(NS)
    cap_of = {k: f["size_limit"] for f in filters for k in f["key_exprs"]}
    assert cap_of == {f"{NS}/{suffix}": lim.max_bytes for suffix, lim in limits.KEY_LIMITS.items()}
    assert all(set(f["messages"]) == {"put", "query", "reply"} for f in filters)
    assert secure.router_config("/x", NS, ["tls/127.0.0.1:7447"])["low_pass_filter"] == filters
