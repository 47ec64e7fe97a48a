"""NOKOV XINGYING motion capture over VRPN for the softarm wearable arm."""
