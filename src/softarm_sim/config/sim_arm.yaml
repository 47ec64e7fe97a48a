# A simulator file: the simulated soft arm. softarm_sim.config.SimulatorConfig reads it;
# a SimulatedArm is this plus a seed (fake_hardware's `seed`, which draws the arm's
# actuator gains and its noise). The arm itself (geometry, wiring, pressure limit,
# mount) is the arm description named under `arm:`; this file adds the mechanics
# nobody can measure on a real arm. A simulated arm's fingerprint hashes the
# description, these mechanics (not the sensor, mocap-pose and numerics sections)
# and the seed.
#
# Every key but `arm` is optional (a missing key takes the default shown here); an
# unknown key is an error. Channel order of every six-vector:
# [s1_a, s1_b, s1_c, s2_a, s2_b, s2_c]; segment 1 is at the forearm.
#
# Model, per actuator channel:
#   command (kPa, clipped to [0, the arm's max_pressure_kpa])
#     -> valve: first-order lag to the chamber pressure (inflate / deflate time constants)
#     -> rate-independent hysteresis: a Prandtl-Ishlinskii sum of one-sided play
#        operators (dead bands), so loading needs more pressure than unloading
#     -> saturation: elongation = gain * extension_max_m * tanh(p_eff / saturation_kpa)
#     -> viscoelastic creep: a fraction creep_fraction of that elongation follows with
#        time constant creep_time_constant_s (fast steps lag: wider loops)
#   three actuator elongations -> constant curvature of a fixed-length segment
#   (the central SMA wire keeps the arc length; common-mode elongation does not bend it)
#   -> two segments composed, then the tool -> tip pose, plus gravity sag.

arm: ""                         # -, the arm description simulated: a path relative to
                                # this file ('' = softarm_common's packaged arm.yaml)

# --- valves -------------------------------------------------------------------------------
valve_tau_inflate_s: 0.15       # s, first-order time constant of the chamber pressure
                                # when it rises towards the command
valve_tau_deflate_s: 0.25       # s, the same when it falls (venting is slower)

# --- actuator: saturation, hysteresis, creep ---------------------------------------------
extension_max_m: 0.02           # m, elongation an actuator approaches at saturation
saturation_kpa: 150.0           # kPa, pressure scale of the tanh saturation curve
hysteresis_play_kpa: [20.0, 40.0, 80.0]  # kPa, dead-band width of each play operator
hysteresis_weights: [0.3, 0.4, 0.3]      # 1, weight of each play operator (sum 1)
creep_fraction: 0.35            # 1, share of the elongation that creeps (0 = none)
creep_time_constant_s: 3.0      # s, time constant of the creep (viscoelastic) element
gain_variation: 0.03            # 1, relative standard deviation of each actuator's gain
                                # between simulated arms (drawn from the arm's seed)

# --- gravity sag (towards the description's gravity_direction) ------------------------
sag_compliance_per_m2: 1.2      # 1/m^2, sag curvature of a segment per metre of lever arm
                                # (horizontal distance from the segment's base to the tip)
sag_stiffening_kpa: 150.0       # kPa, mean segment pressure that halves its sag
                                # (pressurised actuators are stiffer)

# --- sensors ---------------------------------------------------------------------------
pressure_noise_kpa: 0.5         # kPa, standard deviation of the pressure-sensor noise
mocap_noise_m: 0.0003           # m, standard deviation of mocap position noise per axis
mocap_orientation_noise_rad: 0.002  # rad, standard deviation of mocap orientation noise
mocap_dropout_probability: 0.01 # 1, probability that one mocap sample is lost

# --- where the arm sits in the mocap world (Z-up, metres; for the VRPN server) -------
base_in_world_position_m: [0.4, 0.0, 1.0]  # m, softarm_base origin in the world frame
base_in_world_orientation_xyzw: [0.5, 0.5, 0.5, 0.5]  # 1, unit quaternion (x, y, z, w)
                                # of softarm_base in world (default: world z is up = base +y,
                                # the unbent arm's +z = world +x)

# --- numerics ----------------------------------------------------------------------------
substep_s: 0.05                 # s, longest internal integration substep
