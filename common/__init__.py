"""navstack's common library: messages, keys, Zenoh session set-up, the service runtime,
geometry and the occupancy grid."""
