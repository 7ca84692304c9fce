"""`ros2`: the ROS 2 view of navstack, in rmw_zenoh's own layout on the same Zenoh router.

ROS 2 tools running with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` against the stack's router see
the robot with no bridge and no DDS: ``ros2 node list`` / ``ros2 topic list`` (liveliness
tokens under ``@ros2_lv/``), ``ros2 topic echo /scan``, RViz2 (/map, /tf, /plan, /pose, and its
"2D Goal Pose" and "2D Pose Estimate" tools), rosbag2 and Foxglove (``--record-mcap``).

    python -m services.ros2 --connect tcp/127.0.0.1:7447 [--record-mcap run.mcap]

The pieces: `layout` (rmw_zenoh's keys, tokens, QoS strings, attachment, GID), `topics` (the
view's topics as data), `convert` (navstack <-> ROS messages, CDR through rosbags), `core` (the
view's state), `record` (the MCAP file), `node` (Zenoh, and the `SPEC`), `config` (the ``[ros2]`` table).
docs/ros2.md has the formats, the versions followed and the measurements.
"""
