# A task (src/softarm_ik/config/tasks/, or your own file) on the simulated arm, in
# lock-step simulated time: task_node publishes ik_controller's target, calls the
# effector service and writes out/tasks/<task>-<time>.md. Give both the model:
#   bringup sim_task.yaml --set ik_controller.model=models/arm.npz \
#       --set task_node.model=models/arm.npz --set task_node.task=pick_and_place
# fake_hardware stands in for the bridge's effector service; give it a suction cup
# and an object to pick (softarm_base, m), or a grip step is refused and the task stops:
#   --set fake_hardware.effector_kind=suction --set fake_hardware.object_present=true
#   --set fake_hardware.object_position_m=[0.053,0.0066,0.2933]
# (the demo's pick-and-place trials do this: softarm_bringup/trials.py).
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
      wait_for_recorder: true   # nothing moves before the recorder hears every topic
  - package: softarm_ik
    executable: task_node
    ends_run: true
    parameters:
      use_sim_time: true
      model: ""                 # the controller's model (its workspace bounds targets)
      task: pick_and_place
      body_timeout_s: 4.5       # lock-step: a body pose comes once a period (3 s)
      tip_lost_periods: 3
