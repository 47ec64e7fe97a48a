# A data collection campaign on the simulated arm (paper II.B), in lock-step
# simulated time: each command moves the arm's clock on by one 3-s period, so
# 13,000 frames take minutes and the same seed gives the same bag on any machine.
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
      name: campaign
      exclude: ["/clock"]
      discovery_period_s: 0.2   # find new topics fast: lock-step runs are short
  - package: softarm_sim
    executable: fake_hardware
    ready: "fake hardware ("
    parameters:
      interface: topics
      lockstep: true
      lockstep_period_s: 3.0
      pose_reliable: true       # a campaign wants every pose in the bag
      seed: 0                   # which simulated arm (part of its identity)
  - package: softarm_ik
    executable: collector
    ends_run: true
    parameters:
      use_sim_time: true
      period_s: 3.0
      n_frames: 13000
      seed: 0
      min_subscribers: 2        # fake_hardware and the recorder
      wait_for_data: false      # lock-step: nothing moves before the first command
