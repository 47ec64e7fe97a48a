# The end effector at the arm's tip (a suction cup or a magnet on one digital output of the
# valve board), from the valve bridge (or the fake hardware), at the valve state's rate.

std_msgs/Header header      # stamp: when the state was read
string kind                 # none, suction or magnet (effector_kind)
bool commanded_on           # what the bridge asks of the output now (true: gripping)
bool output_on              # the output as read back from the board (false when not read)
string fault_rule           # release or hold: what a vent, fault, watchdog or shutdown does
string detail               # human-readable: the last transition and its reason
