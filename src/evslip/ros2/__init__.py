"""ROS 2 adapter of the online runtime: the node ``evslip-ros2`` (:mod:`evslip.ros2.node`).

Importing this package needs no ROS.
"""
