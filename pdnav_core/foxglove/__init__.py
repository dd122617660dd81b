"""pdnav's messages in the tools robotics people use: Foxglove's well-known schemas (``convert``, ``bridge``,
``sink``) and ROS 2 bags (``ros2``). Pure conversion and file logic: no Zenoh here."""
