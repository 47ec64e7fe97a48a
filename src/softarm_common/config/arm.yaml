# An arm description: one physical arm as you can measure it. softarm_common.arm
# reads it (ArmDescription); its fingerprint hashes every field below, and goes into
# every bag, dataset and model made on this arm. This file is the packaged arm, the
# one the simulator plays by default (softarm_sim/config/sim_arm.yaml).
#
# Every field is required; an unknown field is an error. Frames: softarm_base has z
# along the unbent arm, at the base of segment 1 (at the forearm). Channel order of
# every six-vector: [s1_a, s1_b, s1_c, s2_a, s2_b, s2_c]. Write one for your arm
# (docs/real-arm.md); `softarm_arm show FILE` prints its fingerprint.

name: softarm-default           # -, name or serial number of this arm (part of its identity)

# --- geometry -----------------------------------------------------------------------
segment_lengths_m: [0.15, 0.15] # m, length of each segment's central (fixed-length) wire:
                                # segment 1 (forearm), segment 2
actuator_offsets_m: [0.02, 0.02]  # m, distance of the actuators' axes from the central
                                # wire, per segment
actuator_angles_deg: [[0.0, 120.0, 240.0], [0.0, 120.0, 240.0]]  # deg, angle of
                                # actuators a, b, c about each segment's axis, from that
                                # segment base's +x axis (segment 1, segment 2)
tool_length_m: 0.0              # m, rigid tool from segment 2's end to the tracked tip,
                                # along the end's axis (0: the tip body is at the end)

# --- wiring and pressure limit ------------------------------------------------------------
board_channels: {s1_a: 0, s1_b: 1, s1_c: 2, s2_a: 3, s2_b: 4, s2_c: 5}  # -, valve-board
                                # channel (setpoint and measured register offset) each
                                # actuator is plumbed to; valve_bridge drives channel i
                                # of a command on board channel i, so bringup refuses any
                                # other wiring with a valve_bridge in the set
max_pressure_kpa: 250.0         # kPa, highest chamber pressure these actuators take;
                                # never above their 250 kPa rating

# --- mount ---------------------------------------------------------------------------------
gravity_direction: [0.0, -1.0, 0.0]  # -, direction of gravity in softarm_base (this mount:
                                # horizontal, gravity across the arm, towards base -y)
