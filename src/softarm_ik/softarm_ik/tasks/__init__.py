"""Tasks without ROS: task files, the step machine, following a tracked body."""
