"""ROS-shaped inputs and outputs, with no ROS dependency: occupancy grids as
`nav_msgs/OccupancyGrid`, footprints as `geometry_msgs/Polygon` and Nav2's `footprint`
parameter, commands as `geometry_msgs/Twist`. A message may be an rclpy message or a dict of
the same fields."""
