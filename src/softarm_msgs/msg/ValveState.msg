# What the valve bridge (or the fake hardware) applies and measures, at a fixed rate.
# Channel order: [s1_a, s1_b, s1_c, s2_a, s2_b, s2_c]; segment 1 is at the forearm.

uint8 OK=0                  # valves enabled and following commands
uint8 VENTED_WATCHDOG=1     # no valid command within command_timeout_s: all channels vented
uint8 VENTED_COMMAND=2      # vented on request (vent service, disable, shutdown)
uint8 DEVICE_ERROR=3        # the valve board failed (timeout, exception, lost link): vented
uint8 ESTOP=4               # emergency stop: vented until re-enabled

std_msgs/Header header      # stamp: when the state was read
float64[6] commanded_kpa    # setpoint applied after limits and slew, gauge kPa
float64[6] measured_kpa     # pressure sensor feedback, gauge kPa; NaN where there is none
bool enabled                # valves enabled (false: vented)
uint8 status                # one of the constants above
string detail               # human-readable reason for the status
