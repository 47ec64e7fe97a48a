# A task on the REAL arm: valve board over Modbus, XINGYING over VRPN, real time.
# Copy it next to your arm's description (docs/real-arm.md), edit addresses, bodies,
# limits, the model and the task, then `bringup real_arm_task.yaml`, and enable the
# valves by hand when the wearer is ready (`softarm valves enable`). The effector
# service (`effector`, std_srvs/SetBool) must be offered in /softarm.
# A fault or Ctrl-C stops the task: the effector rule (on_stop in the task file), then
# the controller stops, then the valves vent; then the set stops in reverse order.
namespace: /softarm
arm: my_arm.yaml
nodes:
  - package: softarm_bag
    executable: recorder
    ready: "recording into"
    parameters:
      output_dir: bags
      name: task
      topics: [pressure_command, valve_state, tip_pose, controller_state, target,
               effector_state, bodies/arm_base, bodies/hand, bodies/object]
  - package: softarm_driver
    executable: valve_bridge
    ready: "valve bridge to"
    parameters:
      accept_unstamped_commands: false
      transport: tcp
      host: 127.0.0.1            # set to your valve board's address
      port: 502
      unit_id: 1
      max_pressure_kpa: 250.0    # lower it for a new wearer; never above 250
      slew_rate_kpa_per_s: 500.0
      command_timeout_s: 7.0
      start_enabled: false       # a person enables the valves
  - package: softarm_mocap
    executable: mocap_node
    ready: "VRPN"
    parameters:
      host: 127.0.0.1            # set to the XINGYING computer's address
      port: 3883
      tip_body: arm_tip
      base_body: arm_base
      position_scale: 0.001
      up_axis: z_up
      reliable: false
      publish_world_poses: true  # bodies/<name> for the task node (hand, object, base)
  - package: softarm_ik
    executable: ik_controller
    ready: "following the target topic"
    parameters:
      model: models/arm.npz
      trajectory: ""             # follow the target topic
      closed_loop: true
      max_pressure_kpa: 250.0
      exit_when_done: false
      wait_for_recorder: true    # nothing moves before the recorder hears every topic
  - package: softarm_ik
    executable: task_node
    ends_run: true
    parameters:
      model: models/arm.npz      # the controller's model
      task: handover             # or pick_and_place, or your own file
      base_body: arm_base
      max_step_m: 0.01           # follow: at most 1 cm a period
      dead_band_m: 0.003
      body_timeout_s: 0.5
      body_wait_periods: 3
