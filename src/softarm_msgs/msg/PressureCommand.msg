# Gauge pressure setpoints for the six McKibben actuators.
# Channel order: [s1_a, s1_b, s1_c, s2_a, s2_b, s2_c]; segment 1 is at the forearm.

std_msgs/Header header      # stamp: when the command was made; frame_id: softarm_base (or empty)
float64[6] pressure_kpa     # gauge pressure per channel, kPa (0 to 250)
