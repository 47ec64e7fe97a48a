"""The valve side of softarm, without ROS: register map, safety, Modbus link.

``registers`` maps the six channels onto Modbus registers and converts kPa to
counts that never exceed the limit; ``safety`` decides what may be applied;
``link`` talks to a board (TCP or RTU) with timeouts and reconnection. The
in-process fake board for the simulator and tests is ``softarm_sim.valve_board``.
"""
