# A task (src/softarm_ik/config/tasks/, or your own file) on the simulated arm, in
# lock-step simulated time: task_node publishes ik_controller's target, calls the
# effector service and writes out/tasks/<task>-<time>.md. Give both the model:
#   bringup sim_task.yaml --set ik_controller.model=models/arm.npz \
#       --set task_node.model=models/arm.npz --set task_node.task=pick_and_place
# The effector service and the object's pose come from fake_hardware once it offers
# them (docs/tasks.md); until then a grip step stops the task ("effector service is
# not available"): the controller stops, the valves vent.
# Start order = this order; stop order = the reverse (the recorder stops last).
namespace: /softarm
arm: sim_arm
nodes:
  - package: softarm_bag
    executable: recorder
    ready: "recording into"
    parameters:
      use_sim_time: true
      output_dir: bags
      name: task
      exclude: ["/clock"]
      discovery_period_s: 0.2
  - package: softarm_sim
    executable: fake_hardware
    ready: "fake hardware ("
    parameters:
      interface: topics
      lockstep: true
      lockstep_period_s: 3.0
      pose_reliable: true
      seed: 0
  - package: softarm_ik
    executable: ik_controller
    ready: "following the target topic"
    parameters:
      use_sim_time: true
      model: ""
      trajectory: ""            # follow the target topic
      closed_loop: true
      pose_reliable: true
      exit_when_done: false     # the task node ends the run
  - package: softarm_ik
    executable: task_node
    ends_run: true
    parameters:
      use_sim_time: true
      model: ""                 # the controller's model (its workspace bounds targets)
      task: pick_and_place
      body_timeout_s: 4.5       # lock-step: a body pose comes once a period (3 s)
      tip_lost_periods: 3
