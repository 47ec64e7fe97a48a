# A second simulated arm (softarm_sim.config.SimulatorConfig reads it; keys as in
# sim_arm.yaml, which documents each): the arm of arm_long.yaml, with hysteresis half
# as wide again, more creep and a wider gain spread than the packaged sim_arm.yaml.
# Methods tuned on the packaged arm are checked on this one.

arm: arm_long.yaml

hysteresis_play_kpa: [30.0, 60.0, 120.0]  # kPa (packaged: 20, 40, 80)
hysteresis_weights: [0.3, 0.4, 0.3]      # 1
creep_fraction: 0.45            # 1 (packaged: 0.35)
creep_time_constant_s: 3.0      # s
gain_variation: 0.06            # 1 (packaged: 0.03)
