# Trajectory tracking on the simulated arm, in lock-step simulated time.
# `softarm_track` and `make demo` start this set and set the model, trajectory,
# mode and bag name per run; `bringup` runs it as it is (give ik_controller.model).
# Start order = this order; stop order = the reverse (the recorder stops last).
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
      name: tracking
      exclude: ["/clock"]
      discovery_period_s: 0.2   # find new topics fast: lock-step runs are short
  - package: softarm_sim
    executable: fake_hardware
    ready: "fake hardware ("
    parameters:
      interface: topics
      lockstep: true
      lockstep_period_s: 3.0
      pose_reliable: true
      seed: 0                   # which simulated arm (part of its identity)
  - package: softarm_ik
    executable: ik_controller
    ends_run: true
    parameters:
      use_sim_time: true
      model: ""
      trajectory: circle
      closed_loop: false
      pose_reliable: true
      wait_for_recorder: true
