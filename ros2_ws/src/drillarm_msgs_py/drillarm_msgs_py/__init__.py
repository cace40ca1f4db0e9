"""drillarm graph contract: topic names (``topics``), QoS (``qos``), message types and the
field mapping (``types``), and message <-> value conversions (``conversions``).

``topics`` is pure Python; ``types``/``conversions`` import message classes only;
``qos`` imports rclpy. Node support: ``node_support``, ``realtime``, and the node timing
statistics ``timing`` (pure Python). Imports no other drillarm package.
"""
