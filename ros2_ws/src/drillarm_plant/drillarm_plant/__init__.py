"""Electro-hydraulic drill-arm plant simulator (slew motor + worm gear, pitch cylinder +
linkage) and its ROS 2 node."""
