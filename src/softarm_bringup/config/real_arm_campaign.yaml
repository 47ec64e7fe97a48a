# A data collection campaign on the REAL arm: valve board over Modbus, XINGYING
# over VRPN, real time. Copy it next to your arm's description (docs/real-arm.md),
# name that description under `arm:`, edit the addresses, body names and limits, then
#   bringup real_arm_campaign.yaml            (here)
#   ros2 run softarm_bringup bringup real_arm_campaign.yaml   (Jazzy install)
# and enable the valves by hand when the wearer is ready (frame 0 waits for it):
#   softarm valves enable
#   (Jazzy) ros2 service call /softarm/enable std_srvs/srv/SetBool "{data: true}"
# On a fault (vent, e-stop, board error, stale mocap) the collector pauses, says why and
# waits; `softarm valves enable` resumes it (docs/collection.md#faults).
# Ctrl-C stops the collector, then the bridge vents, then the recorder closes the bag.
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
      name: campaign
      # The campaign's topics only (not /rosout, /parameter_events, /diagnostics), and
      # the collector's report (frames done, redone, faults).
      # bodies/arm_base: the forearm posture the model will know (docs/tasks.md#posture).
      topics: [pressure_command, valve_state, tip_pose, bodies/arm_base, campaign_report]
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
      reliable: true             # a campaign wants every pose in the bag
      stamp_source: server       # XINGYING's capture time: a stall keeps the spacing
      publish_world_poses: true  # bodies/arm_base: the campaign's posture, into the bag
  - package: softarm_ik
    executable: collector
    ends_run: true
    parameters:
      period_s: 3.0
      n_frames: 13000            # about 10.8 h at one frame every 3 s
      start_frame: 0             # resume an interrupted campaign here, and add
      # redo_frames: [...]       # the report's redo_frames (its "resume" line)
      seed: 0
      max_pressure_kpa: 250.0
      min_subscribers: 2         # the bridge and the recorder
      recorder: recorder         # frame 0 waits until it records every campaign topic
      wait_for_data: true        # ... and the valves are enabled and poses arrive
      on_fault: pause            # or stop: end the campaign (exit 2) at the first fault
      auto_enable: false         # a person enables the valves, never the collector
      max_pause_s: 0.0           # wait for the operator as long as it takes
      settle_s: 1.5              # valves must follow from 1.5 s after a command ...
      tolerance_kpa: 15.0        # ... within 15 kPa of the command ...
      max_pose_age_s: 1.0        # ... and the end pose be at most 1 s old
