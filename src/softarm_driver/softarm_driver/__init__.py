"""Valves, the simulated arm, data collection and recording for the softarm wearable arm."""
