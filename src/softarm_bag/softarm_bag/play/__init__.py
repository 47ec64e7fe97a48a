"""``softarm bag play``: the plan, the timing and the ROS side of playback."""
