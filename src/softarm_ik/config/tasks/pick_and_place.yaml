# Pick an object at one point and place it at another (softarm_base, metres).
# The points lie on the packaged simulated arm's workspace; for another arm, take
# points from its model's workspace (docs/tasks.md). A target outside the workspace
# is projected into it, with a warning in the log and the report.
name: pick_and_place
on_stop: release          # stopped early with the object gripped: release it, then vent
steps:
  - name: above_pick
    target: [0.0530, 0.0066, 0.2933]
    dwell: 2              # periods (3 s each) measured at the target
  - name: pick
    target: [0.0530, 0.0066, 0.2933]
    dwell: 1
    action: grip
  - name: carry
    target: [0.0150, 0.0120, 0.2987]
    dwell: 1
  - name: place
    target: [-0.0220, 0.0164, 0.2985]
    dwell: 2
    action: release
  - name: rest
    target: [0.0103, -0.0264, 0.2987]
    dwell: 1
