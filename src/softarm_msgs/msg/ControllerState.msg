# The inverse controller's state, published once per control step.

std_msgs/Header header          # stamp: when the step's command was published; frame_id: softarm_base
uint32 step                     # control step index, from 0
string trajectory               # trajectory name (circle, u_shape, figure8, star, file name) or "target"
geometry_msgs/Point target      # desired tip position, metres, softarm_base
geometry_msgs/Point predicted   # forward-model prediction for the command, metres, softarm_base
geometry_msgs/Point measured    # measured tip position, metres, softarm_base; NaN when no mocap
float64[6] pressure_kpa         # command published this step, gauge kPa
bool closed_loop                # true when the measured pose corrected this command
string mode                     # how the controller runs: "open" or "closed" (a closed run's
                                # step with closed_loop false fell back to open loop)
