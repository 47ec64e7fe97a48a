"""The valve side of softarm, without ROS: register map, safety, Modbus client and board.

``registers`` maps the six channels onto Modbus registers and converts kPa to
counts that never exceed the limit; ``safety`` decides what may be applied;
``client`` talks to a board (TCP or RTU) with timeouts and reconnection;
``board`` is an in-process Modbus TCP board for the simulator and tests.
"""
