"""zenoh-ros2-sdk, the third-party ROS 2 client the ros2 tests talk to, set up offline.

The SDK loads ``.msg`` definitions from a messages directory (and would clone ROS git
repositories when one is missing); `message_dir` writes the Jazzy definitions rosbags ships
into a directory, one ``<pkg>/msg/<Type>.msg`` per type and dependency, so the SDK works offline
and computes every type hash itself, from the text, independently of rosbags' hashing.
"""

from __future__ import annotations

import os
from pathlib import Path

from rosbags.typesys import Stores, get_typestore

SEPARATOR = "=" * 80 + "\n"


def write_message_dir(root: Path, ros_types: list[str]) -> Path:
    """`root/<pkg>/msg/<Type>.msg` for every type in `ros_types` and everything they use."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    for ros_type in ros_types:
        text, _ = ts.generate_msgdef(ros_type, ros_version=2)
        sections = text.split(SEPARATOR)
        named = [(ros_type, sections[0])]
        for sec in sections[1:]:
            first, _, body = sec.partition("\n")
            pkg, name = first.removeprefix("MSG: ").strip().split("/")
            named.append((f"{pkg}/msg/{name}", body))
        for name, body in named:
            pkg, _msg, typ = name.split("/")
            path = root / pkg / "msg" / f"{typ}.msg"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(body)
    return root


def offline_sdk(root: Path, ros_types: list[str]):
    """Import the SDK with its registry on `root` (call before any other use of the SDK)."""
    os.environ.setdefault("ZENOH_CONFIG_OVERRIDE", "scouting/multicast/enabled=false")
    write_message_dir(root, ros_types)
    import zenoh_ros2_sdk as sdk

    sdk.get_registry(str(root))
    return sdk
