# An arm description for a second simulated arm, unlike the packaged one: a longer
# forearm segment, a shorter distal one, actuators further from the wire and a short
# tool. It exists to test that methods carry over to an arm they were not tuned on
# (softarm_sim/config/sim_arm_long.yaml simulates it, with stronger hysteresis).
# Fields as in softarm_common/config/arm.yaml.

name: softarm-long-sim          # -, name of this arm (part of its identity)

segment_lengths_m: [0.19, 0.12] # m, segment 1 (forearm), segment 2
actuator_offsets_m: [0.022, 0.018]  # m, per segment
actuator_angles_deg: [[0.0, 120.0, 240.0], [60.0, 180.0, 300.0]]  # deg, per segment
tool_length_m: 0.02             # m, rigid tool from segment 2's end to the tracked tip

board_channels: {s1_a: 0, s1_b: 1, s1_c: 2, s2_a: 3, s2_b: 4, s2_c: 5}  # -, as packaged
max_pressure_kpa: 250.0         # kPa

gravity_direction: [0.0, -1.0, 0.0]  # -, horizontal mount, as packaged
