# Hand an object to the other hand: grip it at a fixed point, then follow the hand's
# rigid body (bodies/hand, world frame, from mocap_node with publish_world_poses)
# for five periods and release it there. The target follows the hand projected into
# the workspace, at most task_node's max_step_m a period, ignoring moves below
# dead_band_m; while the hand is lost the target holds (WARN), and after
# body_wait_periods lost periods the task stops: the rule below, then vent.
name: handover
on_stop: keep             # stopped while holding: keep the grip (the hand may not be there)
steps:
  - name: pick
    target: [0.0530, 0.0066, 0.2933]
    dwell: 2
    action: grip
  - name: to_hand
    follow: hand
    offset: [0.0, 0.0, 0.0]   # m, softarm_base axes, added to the hand's position
    dwell: 5
    action: release
  - name: rest
    target: [0.0103, -0.0264, 0.2987]
    dwell: 1
