# Trajectory tracking on the simulated arm through the real-hardware path: the
# fake hardware serves a Modbus TCP valve board and a VRPN mocap server on
# 127.0.0.1; valve_bridge and mocap_node talk to them exactly as to the real
# board and XINGYING. The clock runs free at real_time_factor (no lock-step: real
# devices do not wait), so a 3-s period takes 0.3 s of wall time here.
namespace: /softarm
# The simulated arm (a simulator file, or a packaged name: sim_arm is
# softarm_sim/config/sim_arm.yaml); fake_hardware's seed picks the instance.
arm: sim_arm
nodes:
  - package: softarm_bag
    executable: recorder
    ready: "recording into"
    parameters:
      use_sim_time: true
      output_dir: bags
      name: tracking_devices
      exclude: ["/clock"]
      discovery_period_s: 0.2   # find new topics fast: lock-step runs are short
  - package: softarm_sim
    executable: fake_hardware
    ready: "fake hardware ("
    parameters:
      interface: devices
      real_time_factor: 10.0
      modbus_port: 15020
      vrpn_port: 13883
      pose_rate_hz: 10.0          # sim time: 100 Hz of wall time at 10x
      seed: 0                   # which simulated arm (part of its identity)
  - package: softarm_driver
    executable: valve_bridge
    ready: "valve bridge to"
    parameters:
      accept_unstamped_commands: false  # our collector and controller stamp every command
      use_sim_time: true
      transport: tcp
      host: 127.0.0.1
      port: 15020
      start_enabled: true       # simulation only: on the real arm a person enables
      rate_hz: 50.0
      io_timeout_s: 0.5         # the fake board shares the CPU with the simulation;
                                # a real board answers in milliseconds (default 0.1)
  - package: softarm_mocap
    executable: mocap_node
    ready: "VRPN 127.0.0.1"
    parameters:
      use_sim_time: true
      host: 127.0.0.1
      port: 13883
      tip_body: arm_tip
      base_body: arm_base
      expected_rate_hz: 100.0     # wall time: 10 Hz of sim time at 10x
      publish_world_poses: true   # bodies/arm_base: ik_controller watches the posture
  - package: softarm_ik
    executable: ik_controller
    ends_run: true
    parameters:
      use_sim_time: true
      model: ""
      trajectory: circle
      closed_loop: false
      wait_for_recorder: true
