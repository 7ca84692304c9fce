"""`localization`: an EKF (filterpy) that fuses wheel odometry with range-bearing landmark
observations into the robot's pose with covariance on `<ns>/pose`.

`models` holds the motion and observation models and their Jacobians (the maths), `core` the
filter and its stamp handling (pure), `relocalize` the lost-estimate detection and the pose fix
from landmarks (pure), `node` the wiring to Zenoh keys. See docs/localization.md.
"""
