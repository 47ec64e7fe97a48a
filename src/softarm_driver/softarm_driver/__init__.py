"""The real valve driver of the softarm wearable arm: registers, safety, link, bridge node."""
