"""ros2: a ROS 2 mobile base in the simulator's place, over Zenoh (rmw_zenoh or
zenoh-bridge-ros2dds); no ROS installed here (docs/ros2.md)."""
