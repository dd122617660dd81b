"""pdnav's messages in Foxglove's well-known schemas: ``convert`` (one wire message -> one Foxglove message),
``bridge`` (samples -> topics and messages, the state between them), ``sink`` (SDK channels, the Foxglove recording
writer), ``decode`` (reading channels back with their own schemas). Pure conversion and file logic: no Zenoh here.
ROS 2 bags are ``pdnav_core.ros2_export``."""
