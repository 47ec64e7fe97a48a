# The end effector (gripper) of the arm: what was asked of it and what its output does.
std_msgs/Header header
# What kind of effector it is (e.g. "vacuum", "pneumatic_gripper", "simulated").
string kind
# The last request on the effector service: true = grip.
bool commanded_on
# Whether the effector's output is on now (it may differ after a fault rule acted).
bool output_on
# The rule that acted on a fault ("" when none did), e.g. "release_on_vent".
string fault_rule
# Human-readable detail of the state or of the fault.
string detail
