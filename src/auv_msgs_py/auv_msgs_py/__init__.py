"""Shared vocabulary of auv-se3: SE(3) maths, NED/ENU frames, numpy<->ROS message conversions and the topic contract."""
