# Trajectory tracking on the REAL arm: valve board over Modbus, XINGYING
# over VRPN, real time. Copy it next to your arm's description (docs/real-arm.md),
# name that description under `arm:`, edit the addresses, body names and limits, then
#   bringup real_arm_tracking.yaml            (here)
#   ros2 run softarm_bringup bringup real_arm_tracking.yaml   (Jazzy install)
# and enable the valves by hand when the wearer is ready:
#   softarm valves enable
# Ctrl-C stops the controller, then the bridge vents, then the recorder closes the bag.
namespace: /softarm
# This arm's description (relative to this file): the recorder writes its record into
# the bag, the collector and the controller take its pressure limit, the controller
# refuses a model of another arm. Named once, here.
arm: my_arm.yaml
nodes:
  - package: softarm_bag
    executable: recorder
    ready: "recording into"
    parameters:
      output_dir: bags
      name: tracking
      # The run's topics only (not /rosout, /parameter_events, /diagnostics).
      topics: [pressure_command, valve_state, tip_pose, controller_state, mapped_path, target]
  - package: softarm_driver
    executable: valve_bridge
    ready: "valve bridge to"
    parameters:
      accept_unstamped_commands: false  # our collector and controller stamp every command
      transport: tcp             # or rtu, with serial_port and baudrate
      host: 127.0.0.1            # set to your valve board's address
      port: 502
      unit_id: 1
      max_pressure_kpa: 250.0    # lower it for a new wearer; never above 250
      slew_rate_kpa_per_s: 500.0
      command_timeout_s: 7.0     # no command for this long: vent
      start_enabled: false       # a person enables the valves
  - package: softarm_mocap
    executable: mocap_node
    ready: "VRPN"
    parameters:
      host: 127.0.0.1            # set to the XINGYING computer's address
      port: 3883
      tip_body: arm_tip          # rigid body names as XINGYING streams them
      base_body: arm_base
      position_scale: 0.001      # XINGYING VRPN in mm: confirm with `softarm mocap check`
      up_axis: z_up
      reliable: false            # sensor data: the newest pose matters, not every one
      publish_world_poses: true  # bodies/arm_base: ik_controller watches the posture
  - package: softarm_ik
    executable: ik_controller
    ends_run: true
    parameters:
      model: models/arm.npz      # trained on THIS arm's data (the arm is checked)
      trajectory: circle         # circle, u_shape, figure8, star, or a path file
      closed_loop: true          # uses tip_pose; falls back to open loop when stale
      max_pressure_kpa: 250.0
      wait_for_recorder: true
