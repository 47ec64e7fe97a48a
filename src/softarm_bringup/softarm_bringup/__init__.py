"""Starting softarm node sets: the supervisor, trajectory tracking through ROS, the demo."""
