"""The G1 itself, shared by every role: joint order, limits, gains, default pose; the MuJoCo plant and
the pinocchio model of the same URDF; foot geometry.

Import the submodules (`g1`, `plant`, `kinematics`, `feet`); importing this package does nothing.
"""
